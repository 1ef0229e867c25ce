"""The timing helper every benchmark in experiments/bench/ uses.

* ``setup()``: ``jaxdem.setup_jax()`` once (float64 on, jaxdem's XLA:CPU flag), before a
  scene is built.
* ``time_call(fn, repeats, warmup)``: warm-up calls (compile), then ``repeats`` timed calls;
  ``fn`` must block (``jax.block_until_ready``).  Returns a :func:`timing` dict.
* ``interleave(variants, repeats, warmup)``: the same for several variants, every variant
  warmed up first, then timed round-robin (A B C A B C ...), so that a change of the
  host's load falls on all of them alike.
* ``timing(times, first_s)``: best-of, median and all times.
* ``rate(n, steps, seconds)``: microseconds per step and particle-steps per second.
* ``simulate_timed(...)``: ``run.simulate`` in equal chunks with a time stamp per chunk;
  the steady rate is the median chunk after the first (compile, and a chunk rerun after a
  list reallocation, left out; the window mean is kept as ``us_per_step_window``).
* ``time_command(cmd, ...)``: a whole command, seconds from start to exit.
* ``write_json(path, data)``: the record with ``meta`` (command line, host, versions, time)
  added.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

_SET_UP = False


def setup():
    """``jaxdem.setup_jax()``, once per process."""
    global _SET_UP
    if not _SET_UP:
        import jaxdem

        jaxdem.setup_jax()
        _SET_UP = True


def timing(times, first_s=None):
    ts = [float(t) for t in times]
    out = dict(best_s=min(ts), median_s=statistics.median(ts), times_s=ts)
    if first_s is not None:
        out["first_s"] = float(first_s)
    return out


def time_call(fn, repeats=3, warmup=1):
    """Time ``fn()`` (which must block): ``warmup`` untimed calls, the first one's time
    kept as ``first_s`` (compile + one run), then ``repeats`` timed calls."""
    return interleave({"_": fn}, repeats, warmup)["_"]


def interleave(variants, repeats=3, warmup=1):
    """{name: timing} of every ``fn`` in ``variants`` ({name: fn}), warmed up in turn and
    then timed round-robin."""
    first = {}
    for name, fn in variants.items():
        for k in range(warmup):
            t0 = time.perf_counter()
            fn()
            if k == 0:
                first[name] = time.perf_counter() - t0
    times = {name: [] for name in variants}
    for _ in range(repeats):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: timing(times[name], first.get(name)) for name in variants}


def rate(n, steps, seconds):
    """{us_per_step, particle_steps_per_s} of ``steps`` steps of ``n`` particles."""
    return dict(us_per_step=1e6 * seconds / steps, particle_steps_per_s=n * steps / seconds)


def chunk_rates(stamps, n):
    """The rate from (time, steps done) stamps, one per chunk: the median chunk after the
    first, and the mean over the window from the first stamp to the last."""
    (t1, d1), (t2, d2) = stamps[0], stamps[-1]
    us_window = 1e6 * (t2 - t1) / max(d2 - d1, 1)
    per = [1e6 * (tb - ta) / (db - da) for (ta, da), (tb, db) in zip(stamps[:-1], stamps[1:]) if db > da]
    us = float(statistics.median(per)) if per else us_window
    return dict(us_per_step=us, us_per_step_window=us_window, particle_steps_per_s=n * 1e6 / us,
                timed_steps=d2 - d1, window=[t1, t2])


def simulate_timed(spec, params, state, steps, chunk, extra_capacity=0, clock=time.time, **kw):
    """``run.simulate`` from a prepared state in chunks of ``chunk`` steps; returns
    (final state, records, {rate of :func:`chunk_rates`, steps, chunk, simulate's info})."""
    import jax

    from jaxdem.engine import run

    stamps, info = [], {}
    user_cb = kw.pop("callback", None)

    def cb(s, r, done):
        stamps.append((clock(), done))
        if user_cb is not None:
            user_cb(s, r, done)

    kw.setdefault("record_every", chunk)
    s, rec = run.simulate(spec, params, state, steps, chunk_steps=chunk, check_dt_first=False, prepared=True,
                          callback=cb, info=info, extra_capacity=extra_capacity, **kw)
    jax.block_until_ready(s.pos)
    out = chunk_rates(stamps, spec.n)
    out.update(steps=steps, chunk=chunk, neighbor=spec.resolved_neighbor, **info)
    return s, rec, out


def chunking(steps, max_chunk=2000, min_chunks=4):
    """(chunk, steps') for :func:`simulate_timed`: at least ``min_chunks`` equal chunks
    (the first is left out of the rate), each at most ``max_chunk``; steps' >= steps."""
    n = max(min_chunks, -(-steps // max_chunk))
    c = -(-steps // n)
    return c, c * n


def time_command(cmd, env=None, cwd=None, timeout=None, check=True):
    """(seconds from start to exit, CompletedProcess) of ``cmd``."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    if check and p.returncode != 0:
        raise RuntimeError(f"{shlex.join(map(str, cmd))} failed (rc {p.returncode}):\n{p.stdout[-2000:]}\n"
                           f"{p.stderr[-3000:]}")
    return wall, p


def _cpu_model():
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                return ln.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def host_info():
    """The machine: CPU model and cores, the cores this process may use, load average,
    the jax device, XLA_FLAGS."""
    info = dict(cpu=_cpu_model(), cpu_count=os.cpu_count(), system=platform.platform())
    if hasattr(os, "sched_getaffinity"):
        info["affinity"] = sorted(os.sched_getaffinity(0))
    if hasattr(os, "getloadavg"):
        info["load"] = [round(x, 2) for x in os.getloadavg()]
    info["xla_flags"] = os.environ.get("XLA_FLAGS", "")
    if "jax" in sys.modules:
        import jax

        d = jax.devices()[0]
        info.update(device=str(d), platform=d.platform, device_kind=getattr(d, "device_kind", ""))
    return info


def versions(**extra):
    """python, numpy, jax, jaxlib, jaxdem (and ``extra``, e.g. lammps=...)."""
    from importlib import metadata

    v = dict(python=sys.version.split()[0])
    for pkg in ("numpy", "jax", "jaxlib", "jaxdem"):
        try:
            v[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            v[pkg] = None
    v.update(extra)
    return v


def meta(**extra_versions):
    return dict(command="python " + shlex.join(sys.argv), cwd=str(Path.cwd()),
                time=time.strftime("%Y-%m-%dT%H:%M:%S%z"), host=host_info(), versions=versions(**extra_versions))


def write_json(path, data, copy_to=None, **extra_versions):
    """Write ``data`` with ``meta`` added (kept if already there) to ``path`` (and to
    ``copy_to``); returns the path."""
    data = dict(data)
    data.setdefault("meta", meta(**extra_versions))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    txt = json.dumps(data, indent=1, default=float) + "\n"
    path.write_text(txt)
    if copy_to is not None:
        Path(copy_to).write_text(txt)
    return path
