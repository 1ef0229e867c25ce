"""Where the step goes, kernel by kernel: the XLA:CPU kernels ("thunks") of one step, by scope.

    taskset -c 1 python experiments/bench/kernel_profile.py [--scene sorter|bed] [--n 250] [--steps 1000]

Runs ``run.rollout`` (no records) under ``jax.profiler`` with a Perfetto trace, maps each
kernel event to the ``jax.named_scope`` of the instruction it runs (from the compiled
program's metadata: forces/pairs, forces/walls, exits, guard, predict, ...), and writes
out/kernel_profile_<scene><N>.json: per scope the kernels per step and their traced
time per step, the unprofiled step time of the same program, and the 20 dearest kernels.

The profiler adds a fixed cost to every kernel (about 0.4-0.5 us here), so traced times
are inflated and only the kernel counts and the ranking mean much: on the N = 250
micro-sorter a step is ~200 kernels of ~0.2-1.5 us, so its cost is as much the number
of kernels as their work.  Kernels with no scope (XLA's split reductions, copies) are
listed under "?" and their own name.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import scenes  # noqa: E402


def _scopes(hlo_text):
    """instruction name -> its op_name metadata, for the compiled program's instructions."""
    out = {}
    for line in hlo_text.split("\n"):
        mm = re.match(r"\s*(?:ROOT )?%([\w.-]+) = \S+ .*?op_name=\"([^\"]+)\"", line)
        if mm:
            out.setdefault(mm.group(1), mm.group(2))
    return out


def _scope_key(op_name, depth=2):
    parts = [p for p in op_name.split("/")[1:] if p not in ("while", "body", "closed_call")]
    return "/".join(parts[:depth]) or "(top)"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", choices=("sorter", "bed"), default="sorter")
    ap.add_argument("--n", type=int, default=250)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--dt", type=float, default=8e-4)
    a = ap.parse_args()
    scenes.enable_x64()
    import jax

    from jaxdem.engine import run

    if a.scene == "sorter":
        spec, p, st = scenes.sorter(a.n, log=lambda *x: None, dt=a.dt)
    else:
        spec, p, st = scenes.bed(a.n, dt=a.dt)
    f = jax.jit(run.rollout, static_argnums=(0, 3))
    compiled = f.lower(spec, p, st, a.steps).compile()
    names = _scopes(compiled.as_text())
    jax.block_until_ready(f(spec, p, st, a.steps).pos)
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(f(spec, p, st, a.steps).pos)
        ts.append(time.perf_counter() - t0)
    us_step = 1e6 * min(ts) / a.steps
    tmp = tempfile.mkdtemp(prefix="jaxdem_prof_")
    jax.profiler.start_trace(tmp, create_perfetto_trace=True)
    jax.block_until_ready(f(spec, p, st, a.steps).pos)
    jax.profiler.stop_trace()
    trace = sorted(glob.glob(f"{tmp}/**/*perfetto_trace.json.gz", recursive=True))[-1]
    d = json.load(gzip.open(trace))
    shutil.rmtree(tmp, ignore_errors=True)
    events = d["traceEvents"] if isinstance(d, dict) else d
    count, traced = collections.Counter(), collections.Counter()
    per_kernel = collections.Counter()
    for e in events:
        nm = e.get("name", "")
        if e.get("ph") != "X" or nm.startswith(("$", "end: ")) or "Thunk" in nm or "PjRt" in nm or "Pjit" in nm \
                or "Threadpool" in nm or nm in ("ParseArguments", "Handle inputs"):
            continue
        key = _scope_key(names[nm]) if nm in names else "?" + re.sub(r"\.\d+$", "", nm)
        count[key] += 1 / a.steps
        traced[key] += e["dur"] / a.steps
        per_kernel[(nm, key)] += e["dur"] / a.steps
    rows = [{"scope": k, "kernels_per_step": round(count[k], 2), "traced_us_per_step": round(traced[k], 2)}
            for k, _ in count.most_common() if count[k] >= 0.5]
    rec = dict(scenes.device_info(), scene=a.scene, N=a.n, steps=a.steps, dt=a.dt, us_per_step_unprofiled=us_step,
               kernels_per_step=round(sum(count.values()), 1), traced_us_per_step=round(sum(traced.values()), 1),
               by_scope=rows,
               dearest=[{"kernel": k[0], "scope": k[1], "traced_us_per_step": round(v, 2)}
                        for k, v in per_kernel.most_common(20)])
    print(f"{a.scene} N={a.n}: {us_step:.1f} us/step unprofiled; {rec['kernels_per_step']} kernels/step, "
          f"{rec['traced_us_per_step']} us/step traced")
    for r in rows[:25]:
        print(f"  {r['kernels_per_step']:7.1f} kernels {r['traced_us_per_step']:8.1f} us  {r['scope']}")
    out = Path(__file__).parent / "out"
    out.mkdir(exist_ok=True)
    (out / f"kernel_profile_{a.scene}{a.n}.json").write_text(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
