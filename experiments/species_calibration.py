"""Are the per-species flow-rate errors calibrated?  The binary mixture of
experiments/species_study.py at one frequency, run with S seeds (their own insertion
streams and their own pours), each giving R_net per species with its error
(:func:`jaxdem.observe.flows.flow_rates`, as for the totals).  Calibrated errors have
mean(err) ~ std over the seeds of R_net; the ratio std / mean(err) and the coverage (the
fraction of seeds whose R_net +- err holds the seeds' mean) are written to
results/species/calibration.json.  Runs as ``jaxdem sweep --workers 2`` does.

    python experiments/species_calibration.py [--hz 9.0] [--seeds 8] [--time 300]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "species"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--hz", type=float, default=9.0)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--time", type=float, default=300.0)
    a = ap.parse_args(argv)
    sys.path.insert(0, str(HERE))
    from critical_study import config  # noqa: PLC0415
    from species_study import MIX  # noqa: PLC0415

    from jaxdem.studies import sweep

    cfg = config(MIX)
    cfg["channel"]["frequency_hz"] = a.hz
    cfg["scene"]["duration"] = a.time
    cfg["run"]["warmup"] = 100.0
    cfg["run"]["progress"] = False
    cfg["sweep"] = {"seed": list(range(a.seeds))}
    out = OUT / f"calibration_{a.hz:g}hz"
    if not (out / "sweep.csv").exists():
        sweep.run_workers(cfg, out, 2, progress=False)
    import csv

    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    res = {"frequency_hz": a.hz, "seeds": a.seeds, "time": a.time, "warmup": 100.0, "species": {}}
    for name in ("total", "wheat", "chaff"):
        k = "R_net" if name == "total" else f"R_net_{name}"
        ke = "R_net_err" if name == "total" else f"R_net_err_{name}"
        r = np.array([float(x[k]) for x in rows])
        e = np.array([float(x[ke]) for x in rows])
        m, sd = r.mean(), r.std(ddof=1)
        res["species"][name] = {"R_net": r.tolist(), "err": e.tolist(), "mean": m, "std_over_seeds": sd,
                                "mean_err": e.mean(), "ratio_std_to_err": sd / e.mean(),
                                "coverage": float(np.mean(np.abs(r - m) <= e)), "se_of_mean": sd / np.sqrt(len(r))}
        print(f"{name}: R_net = {m:.5f} +- {sd / np.sqrt(len(r)):.5f} (seeds); std/mean(err) = {sd / e.mean():.2f}, "
              f"coverage {res['species'][name]['coverage']:.2f}", flush=True)
    (OUT / f"calibration_{a.hz:g}hz.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    __import__("jaxdem").setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the first jax computation
    sys.exit(main())
