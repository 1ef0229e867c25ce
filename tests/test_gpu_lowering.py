"""GPU readiness without a GPU: the step, the run chunk and the vmapped batch chunk of a
small micro-sorter lower for the CUDA platform on this CPU-only jax, with no CPU-only
custom call in them (jaxdem.engine.backend.lower_for_cuda; the critical-frequency objective can
be added the same way).  Nothing is compiled or run for CUDA; lowering is what fails
when an op has no GPU rule or a CPU-only kernel (LAPACK, a host callback) creeps in."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

import jaxdem as jd
from jaxdem.engine import run as rn
from jaxdem.engine import step as stp
from jaxdem.engine.backend import cpu_only_calls, lower_for_cuda
from jaxdem.engine.cadence import with_cadence
from jaxdem.engine.neighbors import uses_cell_list
from jaxdem.engine.state import replace
from jaxdem.scene import geometry as geo
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.studies.sorter import OBSERVABLES
from jaxdem.studies.sweep.batch import _batch_chunk_fn, stack_trees


@pytest.fixture(scope="module")
def scene():
    """A 20-grain micro-sorter with exits, friction, cell lists and the channel frame, on
    its pour lattice (lowering needs shapes, not a settled bed)."""
    cfg = resolve({"channel": {"kind": "micro_sorter", "N": 20, "frequency_hz": 8.0},
                   "scene": {"duration": 1.0, "neighbor": "cell"}, "run": {"warmup": 0.0, "progress": False}})
    spec, params, channel, N, _ = build(cfg)
    spec = spec.replace(kernel="xla")  # what kernel = "auto" resolves to off the CPU (the fused kernels are CPU's)
    st = jd.make_state(spec, pos=geo.pour_lattice(channel, N, z0=1.0, seed=0), seed=0)
    st = stp.allocate(spec, st, 0, params)  # prepare() without its forces: nothing compiled but the lists
    if spec.history:
        st = replace(st, history=jnp.zeros((st.pairs.i.shape[0], 3), st.pos.dtype))
    return spec, params, st


def _check(lowered):
    assert "stablehlo." in lowered.as_text()
    assert cpu_only_calls(lowered) == []


def test_the_checker_sees_a_cpu_only_call():
    """The check can fail: a CPU lowering of an eigensolver calls LAPACK; the CUDA one
    does not (cuSOLVER)."""
    f = lambda x: jnp.linalg.eigh(x)[0]  # noqa: E731
    assert any(c.startswith("lapack_") for c in cpu_only_calls(jax.jit(f).trace(jnp.eye(3)).lower()))
    assert cpu_only_calls(lower_for_cuda(f, jnp.eye(3))) == []


def test_step_and_run_chunk_lower_for_cuda(scene):
    spec, params, st = scene
    assert spec.exits is not None and uses_cell_list(spec) and spec.friction
    _check(lower_for_cuda(stp.step, spec, params, st, static_argnums=0))
    _check(lower_for_cuda(rn.run_chunk, spec, params, st, 2, 5, OBSERVABLES))


def test_batched_chunk_lowers_for_cuda(scene):
    spec, params, st = scene
    # two copies of the prepared scene: the lists already share their capacities
    params_b, st_b = stack_trees([params, params]), stack_trees([st, st])
    _check(lower_for_cuda(_batch_chunk_fn(), spec, params_b, st_b, 2, 5))


def test_critical_objective_and_its_derivatives_lower_for_cuda(scene):
    """The critical-frequency objective (window R̂), its forward-mode slope and its
    gradient through the checkpointed segments lower for CUDA too."""
    from jaxdem.studies.critical import window_rhat, with_values

    spec, params, st = scene

    def f(x):
        p = with_values(spec, params, {"frequency_hz": x}, 0.018)
        return window_rhat(spec, p, st, 19.05, 0, 12, 4)[0]

    x0 = jnp.asarray(8.0, st.pos.dtype)
    _check(lower_for_cuda(f, x0))
    _check(lower_for_cuda(lambda x: jax.jvp(f, (x,), (jnp.ones_like(x),)), x0))
    _check(lower_for_cuda(jax.grad(f), x0))


def test_checks_at_a_cadence_and_the_reorder_lower_for_cuda(scene):
    """The blocks of jaxdem.engine.step.cadence_rollout (one scene and a batch) and the cell-order
    permutation of jaxdem.engine.reorder lower for CUDA as well."""
    from jaxdem.engine import reorder as ro

    spec, params, st = scene
    k = spec.replace(check_every=5, reorder=True)
    sk = with_cadence(k, st)
    _check(lower_for_cuda(rn.run_chunk, k, params, sk, 2, 10, OBSERVABLES))
    params_b, st_b = stack_trees([params, params]), stack_trees([sk, sk])
    _check(lower_for_cuda(_batch_chunk_fn(), k, params_b, st_b, 2, 10))
    _check(lower_for_cuda(lambda p, s: ro.to_cell_order(k, p, s), params, sk))


@pytest.fixture
def on_a_gpu(monkeypatch):
    """The default backend reads "gpu" while a step is traced, and the CUDA library is not
    loaded (lowering needs no handler): what tracing sees on a GPU machine."""
    from jaxdem.engine.kernels import build as kb

    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    monkeypatch.setattr(kb, "load_for", lambda backend: None)
    jax.clear_caches()  # no trace made under the CPU's answer is reused
    yield
    jax.clear_caches()


def test_the_fused_step_on_a_gpu_calls_the_cuda_kernels_and_the_xla_rebuild(scene, on_a_gpu):
    """With kernel = "fused" on a GPU the pair and wall passes are the CUDA kernels' calls
    (registered under the CPU kernels' target names) and the list rebuild is the XLA
    pass: the step and the run chunk lower for CUDA with no CPU-only call."""
    from jaxdem.engine.backend import custom_calls
    from jaxdem.engine.kernels import build as kb

    spec, params, st = scene
    sf = spec.replace(kernel="fused")
    assert kb.as_kernel(sf, "pairs") and kb.as_kernel(sf, "walls")
    assert not kb.as_kernel(sf, "rebuild") and not kb.as_kernel(sf, "bodies")
    for low in (lower_for_cuda(stp.step, sf, params, st, static_argnums=0),
                lower_for_cuda(rn.run_chunk, sf, params, st, 2, 5, OBSERVABLES)):
        _check(low)
        calls = set(custom_calls(low))
        assert {"jaxdem_pair_pass_f64", "jaxdem_wall_pass_f64"} <= calls
        assert not any(c.startswith("jaxdem_rebuild") for c in calls)


def test_a_cpu_traced_fused_step_is_not_gpu_ready(scene):
    """The check can fail: traced on the CPU, the fused step calls the CPU-only rebuild
    kernel, which the checker names."""
    spec, params, st = scene
    calls = cpu_only_calls(lower_for_cuda(stp.step, spec.replace(kernel="fused"), params, st, static_argnums=0))
    assert calls and all(c.startswith("jaxdem_rebuild") for c in calls)


def test_auto_takes_the_xla_path_on_a_gpu_and_fused_is_taken_when_asked(scene, monkeypatch):
    from jaxdem.engine.kernels import build as kb

    spec = scene[0]
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    monkeypatch.setattr(kb, "cuda_available", lambda: None)
    assert kb.resolve("auto", spec) == "xla"
    assert kb.resolve("fused", spec) == "fused"
    monkeypatch.setattr(kb, "cuda_available", lambda: "no CUDA compiler: 'nvcc' is not on PATH")
    with pytest.raises(ValueError, match="nvcc"):
        kb.resolve("fused", spec)
