"""How jaxdem wants jax set up, and the checks that it is.

Importing jaxdem changes no global state.  :func:`setup_jax` is the one call that sets
what a jaxdem run needs: 64-bit arrays (``jax_enable_x64``; the engine's physics runs in
float64 unless a scene asks for float32) and, on jax 0.10, one XLA:CPU flag set before
the backend starts.  The command line calls it first; a script or a notebook calls it
once, before building a scene::

    import jaxdem
    jaxdem.setup_jax()

This is the convention of jax-md and diffrax, which leave ``jax_enable_x64`` to the
user.  A float64 scene built with x64 off fails with :class:`X64Error`, which names this
call (:func:`require_x64`).
"""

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
    import jax

    if tuple(jax.__version_info__[:2]) != (0, 10) or backend_started() is not False:
        return False
    os.environ["XLA_FLAGS"] = (cur + f" --{name}=").strip()
    return True


def backend_started() -> bool | None:
    """Whether a jax backend has started (its thread pool and XLA_FLAGS are then fixed), or
    None where jax no longer has the private ``jax._src.xla_bridge.backends_are_initialized``
    this reads (it is not public API).  Callers treat None as "unknown": the XLA flag is then
    not set, and ``use_cores`` pins anyway (pinning after start-up only costs speed)."""
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except Exception:
        return None


class X64Error(RuntimeError):
    """A float64 scene was built or run while jax runs in 32-bit mode."""


def setup_jax(x64: bool = True, cpu_flags: bool = True) -> dict:
    """Set what a jaxdem run needs: ``jax_enable_x64`` (``x64``) and, on jax 0.10, the
    XLA:CPU flag of :func:`_cpu_xla_flags` (``cpu_flags``; it takes effect only before the
    first jax computation).  Safe to call more than once.  Returns what was set:
    ``{"x64": bool, "cpu_xla_flags": bool}``."""
    import jax

    flags = _cpu_xla_flags() if cpu_flags else False
    if x64:
        jax.config.update("jax_enable_x64", True)
    return {"x64": bool(jax.config.jax_enable_x64), "cpu_xla_flags": flags}  # pyright: ignore[reportAttributeAccessIssue]  # jax.config's flags are dynamic attributes


def require_x64(dtype, what: str = "this scene") -> None:
    """Raise :class:`X64Error` if ``dtype`` is float64 and jax runs in 32-bit mode (jax
    would silently make every array float32)."""
    import jax
    import numpy as np

    if np.dtype(dtype) == np.float64 and not jax.config.jax_enable_x64:  # pyright: ignore[reportAttributeAccessIssue]  # jax.config's flags are dynamic attributes
        raise X64Error(f"{what} is float64, but jax runs in 32-bit mode (jax_enable_x64 is off), so every array "
                       "would silently be float32: call jaxdem.setup_jax() once before building the scene "
                       "(or jax.config.update('jax_enable_x64', True)), or build the scene with dtype='float32'")


SMALL_SCENE = 5000
"""Below this many grains one core runs a scene faster than two (measured on the 2-core
development CPU: N = 250 micro-sorter 74 against 136 us/step, N = 2000 bed 711 against
954; at N = 20 000 two cores win, 6.9 against 10.6 ms/step; experiments/bench/README.md)."""


def has_accelerator_plugin() -> bool:
    import importlib.util

    plat = os.environ.get("JAX_PLATFORMS", "")
    if plat and "cpu" in plat.split(",")[0]:
        return False
    return any(importlib.util.find_spec(m) is not None
               for m in ("jax_cuda13_plugin", "jax_cuda12_plugin", "jax_rocm7_plugin", "jax_rocm60_plugin"))


def use_cores(n: int) -> bool:
    """Run this process, and the XLA:CPU thread pool, on ``n`` of the cores it may use.

    XLA:CPU sizes its thread pool from the process's CPU affinity when the jax backend
    starts, and at N = 250 its two threads make the step 1.8x slower than one (they hand
    small kernels back and forth).  So this must be called before the first jax
    computation; after it, it raises.  Returns False (and does nothing) where the OS has
    no CPU affinity (macOS) or n is at least the cores available."""
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f"cores must be a whole number >= 1, got {n!r}")
    if not hasattr(os, "sched_setaffinity"):
        return False
    cores = sorted(os.sched_getaffinity(0))
    if n >= len(cores):
        return False
    if backend_started():
        raise RuntimeError("use_cores: the jax backend has already started, so its thread pool is sized; call "
                           "jaxdem.use_cores(n) before the first jax computation (in a notebook: restart the kernel "
                           "and call it first), or start Python under `taskset -c 0`")
    os.sched_setaffinity(0, set(cores[-n:]))
    return True


def auto_cores(n_grains: int) -> bool:
    """One core for a small scene on a CPU-only machine (see :data:`SMALL_SCENE`)."""
    if n_grains >= SMALL_SCENE or has_accelerator_plugin():
        return False
    try:
        return use_cores(1)
    except RuntimeError:
        return False


# ----------------------------------------------------------------------------------
# GPU readiness without a GPU
# ----------------------------------------------------------------------------------

CPU_ONLY_CALLS = ("lapack_", "ducc_", "xla_python_cpu_callback", "xla_ffi_python_cpu_callback", "cpu_", "jaxdem_")
"""Prefixes of custom-call targets that exist only on XLA:CPU (LAPACK, DUCC FFTs, host
callbacks, jaxdem's fused kernels but those with a CUDA source): a program for the GPU
must contain none of them."""


def lower_for_cuda(fn, *args, static_argnums=(), platforms=("cuda",)):
    """Lower ``fn(*args)`` for the CUDA platform on any host, a CPU-only jax included:
    ``jax.jit(fn).trace(*args).lower(lowering_platforms=("cuda",))``.  ``fn`` may be
    jitted already (then its own static arguments apply).  Returns the
    ``jax.stages.Lowered`` (``.as_text()`` is its StableHLO); it raises if some op of the
    program has no CUDA lowering.  Check the text with :func:`cpu_only_calls`.

    ``Traced.lower(lowering_platforms=...)`` is public from jax 0.4.31 (tested on
    0.10.2); on an older jax this raises NotImplementedError instead of guessing."""
    import inspect

    import jax

    jitted = fn if hasattr(fn, "trace") and not static_argnums else jax.jit(fn, static_argnums=static_argnums)
    traced = jitted.trace(*args) if hasattr(jitted, "trace") else None
    if traced is None or "lowering_platforms" not in inspect.signature(traced.lower).parameters:
        raise NotImplementedError(f"lower_for_cuda needs jax >= 0.4.31 (jit(f).trace(...).lower(lowering_platforms=)); "
                                  f"this is jax {jax.__version__}")
    return traced.lower(lowering_platforms=tuple(platforms))


def cpu_only_calls(lowered) -> list:
    """The custom-call targets in a lowered program that exist only on XLA:CPU (a jaxdem
    kernel with a CUDA source, kernels.build.CUDA_TARGETS, is on both)."""
    from jaxdem.engine.kernels.build import CUDA_TARGETS

    on_cuda = set(CUDA_TARGETS.values())
    return sorted({t for t in custom_calls(lowered) if t.startswith(CPU_ONLY_CALLS) and t not in on_cuda})


def custom_calls(lowered) -> list:
    """The custom-call targets of a lowered program, in the order of the text."""
    import re

    return re.findall(r'(?:custom_call\s*@|call_target_name\s*=\s*")([A-Za-z0-9_.]+)', lowered.as_text())


def exit_process(code: int):
    """End a command-line process with ``code``, skipping the interpreter's teardown.

    At exit jax frees every backend and compiled program (its ``atexit`` clean-up), which
    took 0.5 s of a 4 s ``jaxdem run`` on the 2-core CPU of the benchmarks page.  A command
    has written and closed its files by the time it returns, so this flushes stdout and
    stderr and leaves with ``os._exit``.  It exits the usual way (``sys.exit``, every
    ``atexit`` hook run) in a ``jax.distributed`` run, whose shutdown must reach the
    coordinator; under a profiler, a tracer or coverage, which write their results at
    exit; and with ``JAXDEM_FAST_EXIT=0``."""
    import sys

    jax = sys.modules.get("jax")
    usual = (os.environ.get("JAXDEM_FAST_EXIT") == "0" or sys.getprofile() is not None or sys.gettrace() is not None
             or "coverage" in sys.modules or (jax is not None and jax.distributed.is_initialized()))
    if usual:
        sys.exit(code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (``| head``) or a closed stream
            pass
    os._exit(code)
