"""What a warm rerun reuses: the list slack a scene ended with, and every compiled
program (no timing is asserted here: experiments/bench/startup.py measures them)."""

from __future__ import annotations

import copy
import os
import subprocess
import sys

from jaxdem.scene import read_toml
from jaxdem.scene.channel import resolve
from jaxdem.studies import sorter as job

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cfg(**over):
    raw = read_toml(os.path.join(REPO, "configs", "baseline.toml"))
    for k, v in over.items():
        sec, key = k.split("__")
        raw.setdefault(sec, {})[key] = v
    return resolve(raw)


def test_list_slack_is_remembered_by_physics_not_by_schedule():
    cfg = _cfg()
    assert job.known_slack(cfg) == 0  # a fresh cache (conftest: one per session; nothing stored this scene)
    job.remember_slack(cfg, 8)
    assert job.known_slack(cfg) == 8
    assert job.known_slack(_cfg(scene__duration=1.0, run__warmup=0.0, scene__name="x")) == 8  # same physics
    assert job.known_slack(_cfg(channel__frequency_hz=9.0)) == 0  # another scene
    c = copy.deepcopy(cfg)
    c["contact"]["mu"] = 0.3
    assert job.known_slack(c) == 0


def test_a_damaged_slack_file_is_ignored():
    cfg = _cfg(channel__A=1.5)
    job.remember_slack(cfg, 4)
    path = job._slack_path(cfg)
    for text in ("not json", '{"extra_capacity": -3}', '{"extra_capacity": true}', "{}", '{"extra_capacity": 2.5}'):
        path.write_text(text)
        assert job.known_slack(cfg) == 0, text


def test_the_compile_cache_keeps_every_program(tmp_path):
    """use_compile_cache keeps even the set-up's small programs (below jax's default
    1 s threshold), so a rerun loads them instead of compiling them."""
    env = dict(os.environ, JAXDEM_CACHE_DIR=str(tmp_path))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["PYTHONPATH"] = REPO + os.pathsep + env.get("PYTHONPATH", "")
    code = ("import jax, jaxdem; from jaxdem.engine.cache import use_compile_cache; use_compile_cache(); "
            "print(jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs); "
            "jax.jit(lambda x: x * 2.0)(1.0).block_until_ready()")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(tmp_path / "xla"), "0.0"]
    assert any(p.name.startswith("jit__lambda") for p in (tmp_path / "xla").iterdir())
