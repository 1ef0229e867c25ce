"""Stability sweep: the largest stable dt against stiffness, on the box scene of
tests/test_stability.py (27 grains, shaken or not), and on a dense packing (125 grains).

    python experiments/bench/stability.py            # k in (1e4, 1e5, 1e6, 1e8), baseline
    python experiments/bench/stability.py --full     # + dense packing, + A = 3 at 20 Hz

For each case dt = t_c / ratio is swept from ratio 100 down to 0.25 (t_c: the engine's
contact time at the fastest expected impact, timestep.contact_time); each run either stays
stable (finite, every grain inside the walls) or stops with SimulationError - the
script asserts that nothing else happens.  Writes out/stability.json.
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

import jaxdem  # noqa: E402

jaxdem.setup_jax()
import test_stability as T  # noqa: E402  (scene builder and the outcome check)

from jaxdem.engine import timestep  # noqa: E402

RATIOS = (100, 50, 30, 20, 15, 10, 7, 5, 3, 2, 1.5, 1, 0.5, 0.25)


def sweep(case, steps, **kw):
    spec, p, st = T._box_scene(**kw)
    tc = timestep.contact_time(spec, p, st, timestep.expected_impact_speed(spec, p, st))
    rows, limit = [], None
    for r in RATIOS:
        res = T.outcome(spec, p.replace(dt=tc / r), st, steps)
        rows.append({"ratio_tc_over_dt": r, "dt": tc / r, "outcome": res})
        if res == "stable":
            limit = r
        else:
            break
    return {"case": case, **{k: v for k, v in kw.items()}, "t_c": tc, "smallest_stable_tc_over_dt": limit,
            "largest_stable_dt": tc / limit if limit else None, "rows": rows}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default=str(Path(__file__).parent / "out"))
    a = ap.parse_args()
    out = []
    t0 = time.time()
    for k in (1e4, 1e5, 1e6, 1e8):
        out.append(sweep("baseline", a.steps, hertz_k=k))
        print(out[-1]["case"], k, "stable down to t_c/dt =", out[-1]["smallest_stable_tc_over_dt"], flush=True)
    if a.full:
        for k in (1e5, 1e6):
            out.append(sweep("dense", a.steps, hertz_k=k, n_side=5, dense=True))
            print("dense", k, out[-1]["smallest_stable_tc_over_dt"], flush=True)
        out.append(sweep("A=3, 20 Hz", a.steps, A=3.0, nu=20 * 0.018))
        print("shaken", out[-1]["smallest_stable_tc_over_dt"], flush=True)
    d = Path(a.out)
    d.mkdir(parents=True, exist_ok=True)
    (d / "stability.json").write_text(json.dumps({"wall_s": time.time() - t0, "cases": out}, indent=2, default=float))
    print("| case | hertz_k | t_c | smallest stable t_c/dt | largest stable dt |")
    print("|---|---|---|---|---|")
    for c in out:
        lim = c["smallest_stable_tc_over_dt"]
        print(f"| {c['case']} | {c.get('hertz_k', 1e5):.0e} | {c['t_c']:.3g} | {lim} | "
              f"{(c['largest_stable_dt'] or float('nan')):.3g} |")


if __name__ == "__main__":
    main()
