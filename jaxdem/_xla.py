"""CPU compiler flags, set before the jax backend starts (jaxdem imports this first)."""

import os


def _cpu_xla_flags():
    """Turn off XLA:CPU's YNNPACK library fusion (jax 0.10) before the backend starts.

    jax 0.10's XLA:CPU hands reduce ops to YNNPACK (``__ynn_fusion``).  For the small,
    odd shapes of a DEM step (sums over 3 components, over a neighbour row of ~20
    slots) these are 20-60 us each, and they cost the N = 250 micro-sorter step 1.25x
    (float64) and 1.5x (float32) in particle-steps/s; with the flag the reductions are
    XLA's own loop fusions (experiments/bench/README.md, measured in separate processes,
    interleaved).  Results agree to round-off (the summation order differs).

    Only done when jaxdem is imported before any jax computation started the backend
    (XLA reads XLA_FLAGS once), when XLA_FLAGS does not already name the flag, for the
    jax minor version it was measured on (an unknown flag aborts XLA), and unless
    JAXDEM_NO_XLA_FLAGS is set.  Only CPU compilation reads it."""
    name = "xla_cpu_experimental_ynn_fusion_type"
    cur = os.environ.get("XLA_FLAGS", "")
    if os.environ.get("JAXDEM_NO_XLA_FLAGS") or name in cur:
        return False
    try:
        import jax
        from jax._src import xla_bridge

        if tuple(jax.__version_info__[:2]) != (0, 10) or xla_bridge.backends_are_initialized():
            return False
    except Exception:  # pragma: no cover - private API moved
        return False
    os.environ["XLA_FLAGS"] = (cur + f" --{name}=").strip()
    return True



CPU_XLA_FLAGS_SET = _cpu_xla_flags()
