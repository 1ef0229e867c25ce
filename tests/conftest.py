"""Test configuration: float64 physics, nothing written to the repository.

Strict dtype promotion is not switched on: jax-md itself fails to import under it.
Dtype discipline is tested instead (tests/test_implementation.py: a float32 scene
stays float32 end to end)."""


import jax
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def _pour_cache(tmp_path_factory):
    """One pour cache for the session (outside the repository): tests that pour the same
    channel reuse it, as a user's runs do (the cache is keyed by content;
    test_pouring_is_cached_by_content uses a fresh one)."""
    return tmp_path_factory.mktemp("pour_cache")


@pytest.fixture(autouse=True)
def _no_repo_writes(tmp_path, monkeypatch, _pour_cache):
    """Run every test from a temporary directory, so nothing lands in the repository."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("JAXDEM_CACHE_DIR", str(_pour_cache))
    yield
