"""The pair and wall kernels on each platform: the CPU kernels (pairs.cc, walls.cc) and the
CUDA ones (pairs.cu, walls.cu) share their slots (pair_slot.h, wall_slot.h), so the CPU
tests of the physics (tests/test_fused_kernel.py, tests/test_wall_kernel.py) cover the
CUDA kernels' contact laws too; what is CUDA's own (the launch, the atomics, the
worst-overlap reduction) runs only on a GPU, through ``jaxdem.engine.pairs.fused_agreement``
and ``jaxdem.engine.wall_pass.fused_agreement``, which experiments/bench/gpu_bench.py calls
first.  Here:

* the CUDA sources compile with nvcc against jaxlib's FFI headers and export every
  handler (where nvcc is installed; no GPU is needed to build);
* ``fused_agreement`` on the CPU: the kernel of the running backend equals the XLA pass on
  the micro-sorter to round-off (float64), and in float32 to what its resting overlaps keep."""

from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pytest
from kernel_checks import bench_scenes

from jaxdem.engine import pairs as pp
from jaxdem.engine.kernels import build as kb

# float32: a resting contact's overlap xi = sigma - r (about 4e-5 d in the poured sorter)
# keeps only ~2.5 of float32's digits, and the two passes round r differently: their
# Hertz forces (xi^1.5) then differ by ~1.5 eps / xi relative, 5e-4 of the largest force
RTOL = {"float64": 1e-12, "float32": 2e-3}


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("nvcc") is None, reason="no nvcc on PATH")
def test_the_cuda_kernels_compile_and_export_their_handlers(tmp_path):
    out = tmp_path / "jaxdem_kernels_cuda.so"
    kb.compile_cuda_library(out)
    lib = ctypes.cdll.LoadLibrary(str(out))  # building and loading need no GPU; a call would
    for symbol in kb.CUDA_TARGETS:
        assert hasattr(lib, symbol), symbol
    assert set(kb.CUDA_TARGETS.values()) <= set(kb.TARGETS.values())  # the CPU kernels' target names


@pytest.mark.skipif(kb.available() is not None, reason=f"fused kernels unavailable: {kb.available()}")
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_backend_s_kernel_agrees_with_the_xla_pass_on_the_sorter(dtype):
    """The poured sorter with random velocities and spins (every contact sliding)."""
    scenes = bench_scenes()

    spec, params, st = scenes.sorter(120, dt=8e-4, dtype=dtype, log=lambda *a: None)
    rng = np.random.default_rng(3)
    st = st.replace(vel=st.vel + 0.3 * rng.normal(size=st.vel.shape).astype(dtype),
                    omega=st.omega + 0.5 * rng.normal(size=st.vel.shape).astype(dtype))
    r = pp.fused_agreement(spec, params, st, repeats=2)
    assert r["backend"] == "cpu" and r["dtype"] == dtype and r["slots"] > 0
    assert r["force_rel_diff"] <= RTOL[dtype] and r["torque_rel_diff"] <= RTOL[dtype]
    assert r["worst_overlap_rel_diff"] <= RTOL[dtype]
    assert np.isfinite(r["fused_s"]) and r["fused_s"] > 0 and r["xla_s"] > 0
