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
    job.remember_slack(cfg, 3)  # a run that needed less does not shrink it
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


class _Traces:
    """Counts the jaxprs jax traces while active (each eager op and each jit traces one)."""

    EVENT = "/jax/core/compile/jaxpr_trace_duration"

    def __init__(self):
        self.n, self.on = 0, False
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(self._hear)

    def _hear(self, event, duration_secs, **_):
        if self.on and event == self.EVENT:
            self.n += 1

    def __enter__(self):
        import jax

        jax.clear_caches()  # an op traced by an earlier test would otherwise not trace again
        self.n, self.on = 0, True
        return self

    def __exit__(self, *exc):
        self.on = False
        return False


def test_building_a_scene_and_checking_its_dt_runs_no_xla_program():
    """The parameters, the state and the time-step check are host work: numpy and
    transfers, not one small traced, lowered and loaded program per operation (a warm
    rerun paid ~7 ms for each of 30 of them)."""
    from jaxdem.scene.build import build, check_time_step

    cfg = _cfg(channel__frequency_hz=7.5)
    traces = _Traces()
    with traces:
        built = build(cfg)
        check_time_step(cfg, built)
    assert traces.n == 0
    with traces:  # the counter counts: an eager jnp op traces
        import jax.numpy as jnp

        jnp.asarray(0.25, jnp.float64) * 3.0
    assert traces.n >= 1


def test_put_is_jnp_asarray_and_prng_key_is_jax_random_key():
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxdem.engine.pytree import prng_key, put

    for x, dt in [(0.3, jnp.float64), (3, jnp.uint32), ([1.0, 2.0, 3.0], jnp.float32), (np.arange(4.0), None),
                  (np.zeros((2, 3), np.int32), jnp.int32), (True, None), (2.5, None)]:
        a, b = put(x, dt), jnp.asarray(x, dt)
        assert (a.dtype, a.shape, a.weak_type) == (b.dtype, b.shape, b.weak_type), x
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # traced values go through jnp: put works under jit and grad
    assert float(jax.grad(lambda v: put(v, jnp.float64) ** 2)(3.0)) == 6.0
    assert float(jax.jit(lambda v: put([v, 2.0], jnp.float64).sum())(1.0)) == 3.0
    for seed in (0, 1, 42, 12345, 2**31 - 1, np.int64(7)):
        np.testing.assert_array_equal(np.asarray(prng_key(seed)), np.asarray(jax.random.PRNGKey(seed)))
        assert prng_key(seed).dtype == jax.random.PRNGKey(seed).dtype
    for seed in (2**31, 2**40):  # outside the host shortcut: jax makes the key
        np.testing.assert_array_equal(np.asarray(prng_key(seed)), np.asarray(jax.random.PRNGKey(seed)))

