"""Importing jaxdem changes no global state; jaxdem.setup_jax() is the one call that sets
what a run needs; a float64 scene under 32-bit jax fails with a message naming that call;
the version has one source and ``jaxdem --version`` prints it.

Each case runs in a fresh interpreter: x64 and XLA_FLAGS are process-wide, and this test
session has already called setup_jax (tests/conftest.py)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import tomllib
from importlib.metadata import version
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _python(code, env=None):
    e = dict(os.environ, **(env or {}))
    e.pop("XLA_FLAGS", None)
    e.pop("JAX_ENABLE_X64", None)
    e["PYTHONPATH"] = str(REPO) + os.pathsep + e.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=e,
                       timeout=120)
    return r


def test_import_changes_no_global_state():
    r = _python("""
        import os
        import jax
        import jaxdem, jaxdem.cli, jaxdem.studies.sorter, jaxdem.scene
        print(jax.config.jax_enable_x64, repr(os.environ.get("XLA_FLAGS")))
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "None"], r.stdout


def test_a_float64_scene_under_32_bit_jax_names_setup_jax():
    r = _python("""
        import jaxdem as jd
        spec = jd.SceneSpec(n=2)
        for build in (lambda: jd.make_params(spec), lambda: jd.make_state(spec, pos=[[0, 0, 0], [2, 0, 0]], radius=0.5)):
            try:
                build()
            except jd.X64Error as e:
                print("refused:", e)
            else:
                print("accepted")
        # float32 needs no x64
        s32 = jd.SceneSpec(n=2, dtype="float32")
        p = jd.make_params(s32)
        print("float32", p.dt.dtype)
    """)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len([ln for ln in lines if ln.startswith("refused:")]) == 2, r.stdout
    assert all("jaxdem.setup_jax()" in ln and "float32" in ln for ln in lines if ln.startswith("refused:"))
    assert lines[-1] == "float32 float32"


def test_setup_jax_turns_on_x64_and_a_float64_scene_is_float64():
    r = _python("""
        import jax, jaxdem as jd
        got = jd.setup_jax()
        p = jd.make_params(jd.SceneSpec(n=2))
        print(got["x64"], p.dt.dtype, jax.config.jax_enable_x64)
    """)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "float64", "True"]


def test_the_version_has_one_source_and_the_cli_prints_it():
    import jaxdem
    from jaxdem.cli import version_line

    py = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "version" not in py["project"] and "version" in py["project"]["dynamic"]
    assert py["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "jaxdem.version.__version__"}
    assert version("jaxdem") == jaxdem.__version__
    r = subprocess.run([sys.executable, "-m", "jaxdem", "--version"], capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert r.returncode == 0, r.stderr
    line = r.stdout.strip()
    assert line == version_line()
    assert line.startswith(f"jaxdem {jaxdem.__version__} (") and f"jax {version('jax')}" in line
    assert f"jax-md {version('jax-md')}" in line


def _exit_with(code: int, env: dict):
    prog = textwrap.dedent(f"""
        import atexit
        from jaxdem.engine.backend import exit_process
        atexit.register(lambda: print("teardown ran", flush=True))
        print("written", end="")  # no newline: only a flush puts it out
        exit_process({code})
    """)
    return subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, env={**os.environ, **env})


def test_a_command_exits_with_its_code_and_its_output_without_the_teardown():
    """exit_process flushes stdout and leaves with the code, skipping the atexit hooks
    (jax's teardown); JAXDEM_FAST_EXIT=0 exits the usual way, hooks included."""
    fast = _exit_with(3, {"JAXDEM_FAST_EXIT": "1"})
    assert fast.returncode == 3 and fast.stdout == "written", fast.stderr
    usual = _exit_with(3, {"JAXDEM_FAST_EXIT": "0"})
    assert usual.returncode == 3 and usual.stdout == "writtenteardown ran\n", usual.stderr
