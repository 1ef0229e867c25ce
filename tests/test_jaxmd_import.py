"""jaxdem/engine/jaxmd_light.py: jax-md's partition and space without jax_md/__init__ (which imports
flax and e3nn-jax), the rest of jax-md on first use, and the full import as fallback.

Each case runs in a fresh interpreter (an import can be seen only once per process).
The light path is checked on the installed jax-md; the lazy completion, the clean-up
after a failed light import and the fallback on a stand-in package of the same layout
(the real full import takes seconds)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _python(code, path0=None, env=None, timeout=120):
    pre = f"import sys; sys.path.insert(0, {path0!r})\n" if path0 else ""
    e = dict(os.environ, **(env or {}))
    e["PYTHONPATH"] = REPO + os.pathsep + e.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", pre + textwrap.dedent(code)], capture_output=True, text=True,
                       timeout=timeout, env=e)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def test_light_path_imports_no_flax_and_builds_a_cell_list():
    out = _python("""
        import sys
        import numpy as np, jax.numpy as jnp
        import jaxdem as jd
        from jaxdem.engine import jaxmd_light as _jaxmd, neighbors as nb
        jd.setup_jax()
        spec = jd.SceneSpec(n=40, neighbor="cell", domain_lo=(0.0,) * 3, domain_hi=(6.0,) * 3)
        pos = jnp.asarray(np.random.default_rng(0).uniform(0.5, 5.5, (40, 3)))
        lst = nb.allocate(nb.layout(spec), pos, jnp.ones(40, bool))
        assert lst.idx.shape[0] == 40
        heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("flax", "e3nn_jax", "optax")
                       or m in ("jax_md.energy", "jax_md.nn", "jax_md.rigid_body", "jax_md.simulate"))
        print(_jaxmd.PATH["used"], heavy)
        import jax_md
        assert jax_md.partition is _jaxmd.modules()[0]
        assert callable(jax_md.units.metal_unit_system)  # another submodule, imported on first use
        print("ok")
    """)
    assert "light []" in out and "ok" in out, out


def _fake_jax_md(tmp_path, partition_fails=False):
    """A stand-in jax_md: its __init__ marks that it ran and defines a name of its own."""
    pkg = tmp_path / "jax_md"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "import sys\nsys.FULL_INIT_RAN = True\nfrom jax_md import partition, space, extra\nVERSION_NAME = 'fake'\n")
    (pkg / "space.py").write_text("def free():\n    return None, None\n")
    body = ("if not getattr(sys, 'FULL_INIT_RAN', False):\n"
            "    raise ImportError('needs the package __init__')\n") if partition_fails else ""
    (pkg / "partition.py").write_text("import sys\n" + body + "from jax_md import space\nLIGHT = True\n")
    (pkg / "extra.py").write_text("X = 1\n")
    return str(tmp_path)


def test_light_path_then_the_rest_of_the_package_on_first_use(tmp_path):
    out = _python("""
        import sys
        from jaxdem.engine import jaxmd_light as _jaxmd
        partition, space = _jaxmd.modules()
        assert _jaxmd.PATH["used"] == "light" and partition.LIGHT
        assert not hasattr(sys, "FULL_INIT_RAN")
        import jax_md
        assert jax_md.extra.X == 1 and not hasattr(sys, "FULL_INIT_RAN")  # a submodule: imported alone
        assert jax_md.VERSION_NAME == "fake" and sys.FULL_INIT_RAN  # any other name: the real __init__
        assert jax_md.partition is partition
        print("ok")
    """, path0=_fake_jax_md(tmp_path))
    assert "ok" in out


def test_fallback_to_the_full_import(tmp_path):
    """A light import that fails (here: a partition module that needs the package's
    __init__ to have run) leaves no half-made jax_md behind, and the full import runs;
    JAXDEM_FULL_JAX_MD=1 asks for it directly."""
    code = """
        import sys
        from jaxdem.engine import jaxmd_light as _jaxmd
        try:
            _jaxmd._light()
            print("light worked")
        except ImportError:
            assert not any(m == "jax_md" or m.startswith("jax_md.") for m in sys.modules), sorted(sys.modules)
            print("light failed cleanly")
        for m in [m for m in sys.modules if m == "jax_md" or m.startswith("jax_md.")]:
            del sys.modules[m]
        partition, space = _jaxmd.modules()
        print(_jaxmd.PATH["used"], getattr(sys, "FULL_INIT_RAN", False), partition.LIGHT)
    """
    bad = tmp_path / "bad"
    bad.mkdir()
    out = _python(code, path0=_fake_jax_md(bad, partition_fails=True))
    assert "light failed cleanly" in out and "full True True" in out, out
    good = tmp_path / "good"
    good.mkdir()
    out = _python(code, path0=_fake_jax_md(good), env={"JAXDEM_FULL_JAX_MD": "1"})
    assert "light worked" in out and "full True True" in out, out


def test_versions_outside_the_tested_set_take_the_full_import(tmp_path):
    from jaxdem.engine import jaxmd_light as _jaxmd

    assert _jaxmd._version() in _jaxmd.TESTED  # the installed jax-md is one the light path was tested on
    out = _python("""
        import sys
        from jaxdem.engine import jaxmd_light as _jaxmd
        _jaxmd._version = lambda: (9, 9)
        _jaxmd.modules()
        print(_jaxmd.PATH["used"], getattr(sys, "FULL_INIT_RAN", False))
    """, path0=_fake_jax_md(tmp_path))
    assert "full True" in out, out
