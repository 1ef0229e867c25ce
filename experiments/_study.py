"""Shared driver for the thesis-study scripts: run one sweep, write its figures.

Every study script defines the base channel config and the sweep axes, then calls
``main``.  The default is a coarse grid (2-10 Hz in steps of 2) and 100 time units with 30 of
warm-up: on 2 CPU cores, about half an hour per study of one sweep and an hour and a half
per taper study (five sweeps, N up to 540); ``--full`` is the thesis's grid (1-10 Hz, 300
time units, 100 of warm-up), meant for a GPU.  ``--resume`` carries on from a checkpoint,
reads back a sweep that is complete and starts one that has not begun.  ``--wall-model`` sets ``contact.wall_model``
(default: the channel scenes' ``virtual_grain``, the thesis's wall; the figures on the
docs' thesis page ran with ``flat``).
"""

import argparse
import copy
import csv
import json
from pathlib import Path

import jaxdem
from jaxdem.studies import sweep

FULL_FREQS = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
QUICK_FREQS = [2.0, 4.0, 6.0, 8.0, 10.0]


def main(name, base, axes, quick_axes=None, argv=None):
    ap = argparse.ArgumentParser(description=f"thesis study: {name}")
    ap.add_argument("--full", action="store_true", help="the thesis's grid and run length")
    ap.add_argument("--out", default=str(Path(__file__).parent / "out" / name))
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--wall-model", choices=("virtual_grain", "flat"), default="virtual_grain")
    a = ap.parse_args(argv)
    jaxdem.setup_jax()
    cfg = copy.deepcopy(base)
    cfg.setdefault("contact", {})["wall_model"] = a.wall_model
    if a.full:
        cfg.setdefault("scene", {}).update(duration=300.0)
        cfg.setdefault("run", {}).update(warmup=100.0)
        sw = dict(axes, frequency_hz=FULL_FREQS)
    else:
        cfg.setdefault("scene", {}).update(duration=100.0)
        cfg.setdefault("run", {}).update(warmup=30.0)
        sw = dict(quick_axes or axes, frequency_hz=QUICK_FREQS)
    cfg["sweep"] = sw
    done = finished_rows(cfg, a.out) if a.resume else None
    if done is not None:
        print(f"{a.out}: this sweep is complete (sweep.csv); its rows are read back")
        return done
    resume = a.resume and (Path(a.out) / "checkpoint.npz").exists()
    rows = sweep.run_sweep(cfg, a.out, resume=resume)
    print(json.dumps(rows, indent=1, default=str))
    return rows


def finished_rows(cfg, out):
    """The rows of a completed run of this very sweep in ``out`` (its sweep.json records the
    same base config and axes), else None.  With this, ``--resume`` carries on a study of
    several sweeps (the tapers) from the first one not yet complete, and starts afresh
    where no run has begun."""
    out = Path(out)
    if not (out / "sweep.csv").exists() or not (out / "sweep.json").exists():
        return None
    meta = json.loads((out / "sweep.json").read_text())
    base = {k: v for k, v in cfg.items() if k != "sweep"}
    same = json.dumps(meta.get("base_config"), sort_keys=True) == json.dumps(base, sort_keys=True) and \
        json.dumps(meta.get("axes"), sort_keys=True) == json.dumps(cfg["sweep"], sort_keys=True)
    if not same:
        return None
    with (out / "sweep.csv").open() as fh:
        return [{k: _num(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def _num(v):
    try:
        return float(v)
    except ValueError:
        return v


# The parallel channel at 10 Hz drives wall impacts past the default overlap guard (5.05 %
# of a diameter at t = 37 in a first Fig. 4.8 run), so the studies that include it allow
# 10 %; the contact law and stiffness are unchanged.
PARALLEL_GUARD = {"max_overlap": 0.1}

# Table 5.2: H and the area fraction fixed as the taper varies (U = L + 2 H tan(phi), N by eq. 5.4)
TABLE_5_2 = [(0.0, 105), (15.0, 168), (30.0, 250), (45.0, 360), (60.0, 540)]


def taper_study(name, theta_deg, argv=None):
    """Sec. 5.4: one sweep per (phi, N) of Table 5.2 (each changes static shapes: its own
    group), then one figure set across phi.  phi = 0 is the parallel channel."""
    from jaxdem.studies import sweep as sw

    jaxdem.setup_jax()
    rows = []
    for phi, N in TABLE_5_2:
        base = {"channel": {"theta_deg": theta_deg, "A": 2.0, "L": 8.0, "H": 19.0526, "phi_deg": phi, "N": N},
                "guard": dict(PARALLEL_GUARD)}
        if phi == 0.0:  # the parallel channel of width L (it has no phi_deg)
            base["channel"]["kind"] = "parallel"
            del base["channel"]["phi_deg"]
        for r in main(f"{name}/phi{phi:g}", base, {"seed": [0]}, argv=argv):
            rows.append(dict(r, phi_deg=phi))
    out = Path(__file__).parent / "out" / name
    sw.plot_sweep(rows, {"frequency_hz": None, "phi_deg": [p for p, _ in TABLE_5_2]}, out)
    return rows
