"""Where jaxdem keeps what it can reuse between runs: poured states and XLA's compiled
programs, under $JAXDEM_CACHE_DIR (default ~/.cache/jaxdem)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """$JAXDEM_CACHE_DIR, default ~/.cache/jaxdem."""
    return Path(os.environ.get("JAXDEM_CACHE_DIR", Path.home() / ".cache" / "jaxdem"))


def use_compile_cache():
    """Keep XLA's compiled programs between runs, in JAXDEM_CACHE_DIR/xla (default
    ~/.cache/jaxdem/xla): a rerun of a scene of the same shapes loads its chunk instead
    of compiling it again (seconds per function).  Every program is kept, not only those
    that took jax's default 1 s to compile: the set-up of a run (allocation, half list,
    wall lists, eager ops) compiles ~50 small programs of 10-300 ms each, which load in
    ~10 ms (experiments/bench/startup.py).  A JAX_COMPILATION_CACHE_DIR set by the user
    wins; JAXDEM_COMPILE_CACHE=0 turns it off."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.environ.get("JAXDEM_COMPILE_CACHE", "1") == "0":
        return
    import jax

    if jax.config.jax_compilation_cache_dir:  # pyright: ignore[reportAttributeAccessIssue]  # jax.config's flags are dynamic attributes
        return
    jax.config.update("jax_compilation_cache_dir", str(cache_dir() / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
