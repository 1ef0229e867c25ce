"""Test configuration: float64 physics, nothing written to the repository.

Strict dtype promotion is not switched on: jax-md itself fails to import under it.
Dtype discipline is tested instead (tests/test_implementation.py: a float32 scene
stays float32 end to end)."""


import atexit
import gc
import os
import shutil
import tempfile

import jax
import pytest

import jaxdem

jaxdem.setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the backend starts
# one XLA compilation cache for the test run, set before the first compile (jax decides
# once whether to use it): a test that compiles what an earlier one did (the same scene
# and shapes, other parameter values) loads it instead.  Under pytest-xdist the workers
# share the controller's (named by its process id, their parent), and the controller
# removes it at the end.
_OWNER = os.getppid() if os.environ.get("PYTEST_XDIST_WORKER") else os.getpid()
_XLA_CACHE = os.path.join(tempfile.gettempdir(), f"jaxdem_test_xla_{_OWNER}")
os.makedirs(_XLA_CACHE, exist_ok=True)
if not os.environ.get("PYTEST_XDIST_WORKER"):
    atexit.register(shutil.rmtree, _XLA_CACHE, True)
jax.config.update("jax_compilation_cache_dir", _XLA_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
# start the backend now, so that no in-process CLI call pins the test session to one core
# (jaxdem.use_cores refuses once the backend is up)
jax.numpy.zeros(1).block_until_ready()


@pytest.fixture(autouse=True, scope="module")
def _drop_compiled_programs():
    """Drop the compiled programs held in memory after each test module.  With the whole
    suite (359 tests) in one process, XLA aborted inside a compile, or inside serialising
    an executable for the cache, in the sweep tests late in the session (on clean clones;
    each of those tests passes alone): the executables of
    every earlier module were still alive.  Later modules load what they share from the
    session's XLA cache instead."""
    yield
    jax.clear_caches()
    gc.collect()


def _fused_unavailable():
    from jaxdem.engine.kernels import build

    return build.available()


@pytest.fixture(params=["xla", pytest.param("fused", marks=pytest.mark.skipif(
    _fused_unavailable() is not None, reason="the fused kernels do not build or run here"))])
def kernel(request):
    """A known-answer test on both paths (``SceneSpec.kernel``): the XLA reference and the
    fused kernels."""
    return request.param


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
