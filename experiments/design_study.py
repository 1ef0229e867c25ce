"""The design of the sorter for two mixtures: the search, the window at the optimum against
the baseline's, the sensitivities there, and the zigzag chain at both designs.

The mixtures (configs/species/):
* ``mixture_design``: wheat (d 1, density 1) and chaff (d 0.8, density 0.5), 50/50;
* ``density4_design``: equal size, "heavy" (mass 1) and "light" (mass 1/4), the same
  stiffness, no attraction clamp, no lid.

Jobs (each skipped when its output exists, so the study resumes):
* ``--search``: ``jaxdem design`` of each mixture (the contrast R_net(light) - R_net(heavy)
  over A, theta, phi, U/L, mu_wall and the frequency) into results/design/<name>/;
* ``--window``: W = nu_c(heavy) - nu_c(light) at the baseline design (the scene file's
  chamber and drive) and at the best one, each by one critical search of the heavy
  species with the paired contrast (results/design/<name>/window_<which>/critical.json);
  with ``--fast-root`` also a search of the fast species there (window_<which>_fast/),
  for W as the difference of the two roots;
* ``--sensitivity``: d nu_c / dp per species and dW/dp at the best design for the drive
  amplitude and the incline (jaxdem.studies.design.sensitivity);
* ``--chain``: the tree chain of k = 4 and 10 of each design's chamber, fed at the centre,
  ``--time`` time units at each design's frequency: outlet purity and recovery
  (results/design/<name>/chain_<which>_k<k>/); ``--lid`` gives a lidless scene's chain a
  lid, ``--more`` runs ``--time`` more from each chain's final state (chain_<which>_more_k<k>/),
  ``--max-overlap`` sets the guard's limit;
* ``--report``: study.json and the tables of docs/results/design.md.

    python experiments/design_study.py --search --window --sensitivity --chain --report [--only NAME]
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import tomllib
from pathlib import Path
from statistics import NormalDist

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "results" / "design"
MIXTURES = {"mixture_design": ROOT / "configs" / "species" / "mixture_design.toml",
            "mixture_window": ROOT / "configs" / "species" / "mixture_window.toml",
            "density4_design": ROOT / "configs" / "species" / "density4_design.toml",
            "density4_window": ROOT / "configs" / "species" / "density4_window.toml",
            "mixture_chain_window": ROOT / "configs" / "species" / "mixture_chain_window.toml",
            "mixture_window_steep": ROOT / "configs" / "species" / "mixture_window_steep.toml",
            "density4_window_steep": ROOT / "configs" / "species" / "density4_window_steep.toml"}
#: searches of one scene share its baseline's window and chains
BASELINE_OF = {"mixture_window": "mixture_design", "density4_window": "density4_design",
               "mixture_chain_window": "mixture_design", "mixture_window_steep": "mixture_design",
               "density4_window_steep": "density4_design"}
ZIGZAG = ROOT / "configs" / "zigzag" / "tree_k10.toml"
#: the window searches: tolerance, budget, and the half width of the bracket about the design's frequency
WINDOW = {"tol_hz": 0.15, "max_time": 6000.0, "mode": "batch"}
HALF_BRACKET = 4.0
#: the bracket of a shouldered chamber's search where design +- HALF_BRACKET fails: the
#: lidless density-4 chamber throws a light grain out of the domain's top at 13 Hz
SHOULDER_BRACKET = {"density4_design": [6.0, 12.5]}


def slow_fast(name):
    """(slow, fast): the species whose nu_c is higher (it goes down where the other goes
    up) and the other one.  A contrast search maximises R_net(fast) - R_net(slow), a
    window search nu_c(slow) - nu_c(fast)."""
    cfg = scene(name)
    a, b = cfg["design"]["species"]
    return (a, b) if cfg["design"].get("objective") == "window" else (b, a)


def quiet(name):
    return lambda m: print(f"[{name}] {m}", file=sys.stderr, flush=True)


def scene(name):
    return tomllib.loads(MIXTURES[name].read_text())


def baseline_design(cfg):
    """The scene file's own values of the [design] variables (its chamber and drive)."""
    from jaxdem.scene.channel import resolve

    r = resolve({k: v for k, v in cfg.items() if k != "design"})
    ch = r["channel"]
    out = {"frequency_hz": float(ch["frequency_hz"])}
    for n in cfg["design"]["variables"]:
        if n == "U_over_L":
            out[n] = ch["U"] / ch["L"]
        elif n == "mu_wall":
            out[n] = float(r["species"][0].get("mu_wall", r["contact"]["mu"]))
        else:
            out[n] = float(ch[n])
    return out


def designs(name):
    cfg = scene(name)
    res = {"baseline": baseline_design(cfg)}
    p = OUT / name / "design.json"
    if p.exists():
        res["best"] = json.loads(p.read_text())["best"]["design"]
    return res


def search(name):
    from jaxdem.studies.design.command import run_design

    out = OUT / name
    if (out / "design.json").exists():
        return
    run_design(scene(name), out, resume=(out / "design_state.json").exists(), progress=False, log=quiet(name))


def window(name, which, shoulders=False, fast=False):
    """One critical search of the slow species (design.species[1]) at a design, frequency
    solved for; its species_contrast is the window.  ``shoulders``: the chamber with the
    next chamber's shoulders across its wide end (channel.shoulders), bracketed about the
    design's frequency (results/design/<name>/window_<which>_shoulders).  ``fast``: the
    search of the fast species instead (window_<which>_fast), whose root against the slow
    species' gives the window by the two crossings, without the paired estimator's
    extrapolation from one root."""
    from jaxdem.studies.critical.search import find
    from jaxdem.studies.design.objective import design_config

    if which == "baseline" and name in BASELINE_OF:
        return None
    out = OUT / name / f"window_{which}{'_shoulders' if shoulders else ''}{'_fast' if fast else ''}"
    if (out / "critical.json").exists() or (out / "failed.json").exists():
        return json.loads((out / "critical.json").read_text())
    cfg = scene(name)
    d = designs(name)[which]
    f = d.pop("frequency_hz", None)
    base = design_config({k: v for k, v in cfg.items() if k != "design"}, d)
    if shoulders:
        base["channel"]["shoulders"] = True
    slow, fast_species = slow_fast(name)
    species = fast_species if fast else slow
    if f is None or ("bracket_hz" in (cfg.get("critical") or {}) and not shoulders):  # the scene's own bracket
        base["critical"] = {**(cfg.get("critical") or {}), **WINDOW, "species": species}
    else:  # about the design's frequency, where the contrast was largest
        bracket = [max(2.0, f - HALF_BRACKET), f + HALF_BRACKET]
        if shoulders:
            bracket = SHOULDER_BRACKET.get(name, bracket)
        base["critical"] = {**WINDOW, "species": species, "bracket_hz": bracket}
    from jaxdem.studies.critical.search import STATE, WALKERS, CriticalError

    again = (out / STATE).exists() and (out / WALKERS).exists()

    try:
        return find(base, out, resume=again, progress=False, log=quiet(f"{name} {which}"))
    except CriticalError as e:  # no nu_c of the slow species in the bracket: no window to measure there
        (out / "failed.json").write_text(json.dumps({"reason": str(e), "critical": base["critical"]}, indent=1))
        return None


def contrast_of(res):
    """The paired contrast (species_contrast) of a critical.json, recomputed from its
    samples with this version's estimator (each species' own slope)."""
    from jaxdem.studies.critical.outputs import species_contrast
    from jaxdem.studies.critical.search import reanalyse

    an = reanalyse(res)
    return species_contrast(res["samples"], res["critical"], an, an["fit"])


def recompute_contrasts():
    """Every stored search of a mixture species (results/species, results/shape,
    results/design): the paired window as stored and recomputed with each species' own
    slope (results/design/contrasts_recomputed.json)."""
    rows = {}
    for p in sorted(HERE.glob("results/**/critical.json")):
        res = json.loads(p.read_text())
        if not res.get("species_contrast") or res.get("root_estimate_hz") is None:
            continue
        new = contrast_of(res)
        for o, old in res["species_contrast"].items():
            n = new[o]
            rows[f"{p.parent.relative_to(HERE / 'results')}:{res['critical']['species']}-{o}"] = {
                "stored": [old["delta_nu_hz"], old["delta_nu_se_hz"]], "recomputed": [n["delta_nu_hz"], n["delta_nu_se_hz"]],
                "slope_ratio": n["slope"] / res["fit"]["b"]}
    (OUT / "contrasts_recomputed.json").write_text(json.dumps(rows, indent=1))
    for k, v in rows.items():
        print(f"{k}: stored {v['stored'][0]:+.3f} ± {v['stored'][1]:.3f}, recomputed {v['recomputed'][0]:+.3f} ± "
              f"{v['recomputed'][1]:.3f} (slope ratio {v['slope_ratio']:.2f})")


def reanalyse_window_search(name="mixture_window"):
    """The window search's evaluations with each W recomputed from its critical.json by
    this version's estimator, and the surrogate's summary of them (best, region,
    relevance): results/design/<name>/reanalysed.json."""
    from jaxdem.studies.design.optimize import Variable, summarise

    dj = json.loads((OUT / name / "design.json").read_text())
    _, fast = slow_fast(name)
    hist = []
    for k, e in enumerate(dj["evaluations"]):
        h = {key: e[key] for key in ("design", "cost", "how")}
        p = OUT / name / "evaluations" / f"{k:03d}" / "critical.json"
        if e.get("failed") or not p.exists():
            h["failed"] = e.get("failed", "no critical.json")
        else:
            pair = contrast_of(json.loads(p.read_text()))[fast]
            h.update(value=pair["delta_nu_hz"], se=pair["delta_nu_se_hz"], searched=e["value"])
        hist.append(h)
    variables = [Variable(n, lo, hi) for n, (lo, hi) in dj["settings"]["variables"].items()]
    res = {"evaluations": hist, **summarise(variables, hist, level=dj["level"])}
    (OUT / name / "reanalysed.json").write_text(json.dumps(res, indent=1, default=float))
    return res


def window_row(name, which):
    """``which``: best, baseline, or either with _shoulders."""
    if which.startswith("baseline") and name in BASELINE_OF:
        return window_row(BASELINE_OF[name], which)
    p = OUT / name / f"window_{which}" / "critical.json"
    if not p.exists():
        f = p.with_name("failed.json")
        return {"failed": json.loads(f.read_text())["reason"], "window_hz": None, "window_se_hz": None} if f.exists() else None
    r = json.loads(p.read_text())
    _, fast = slow_fast(name)
    pair = contrast_of(r).get(fast) if r.get("species_contrast") else None  # with this version's estimator
    row = {"nu_c_slow_hz": r.get("nu_c_hz"), "nu_c_slow_interval_hz": r.get("interval_hz"),
           "window_hz": pair and pair["delta_nu_hz"], "window_se_hz": pair and pair["delta_nu_se_hz"],
           "simulated_time": r["simulated_time"], "converged": r.get("converged"), "crossing": r.get("crossing")}
    q = p.parent.with_name(p.parent.name + "_fast") / "critical.json"
    if q.exists():  # the fast species' own search: W by the two roots, each interval read as +-z se
        rf = json.loads(q.read_text())
        se = lambda c: (c["interval_hz"][1] - c["interval_hz"][0]) / (2 * NormalDist().inv_cdf(0.5 + c["level"] / 2))  # noqa: E731
        row.update(nu_c_fast_hz=rf["nu_c_hz"], nu_c_fast_interval_hz=rf["interval_hz"],
                   window_roots_hz=r["nu_c_hz"] - rf["nu_c_hz"], window_roots_se_hz=math.hypot(se(r), se(rf)),
                   simulated_time_fast=rf["simulated_time"])
    return row


def sensitivity(name):
    from jaxdem.studies.design.objective import design_config
    from jaxdem.studies.design.sensitivity import species_ift

    out = OUT / name / "sensitivity_best.json"
    if out.exists():
        return
    crit = json.loads((OUT / name / "window_best" / "critical.json").read_text())
    cfg = scene(name)
    d = designs(name)["best"]
    d.pop("frequency_hz", None)
    base = design_config({k: v for k, v in cfg.items() if k != "design"}, d)
    base["critical"] = dict(crit["critical"])
    r = species_ift(base, crit, rounds=6, log=quiet(f"{name} sensitivity"))
    out.write_text(json.dumps(r, indent=1, default=float))


def _tag(which, mid, shoulders, at_hz=None, lid=False, more=False):
    end = f"{'_lid' if lid else ''}{'_more' if more else ''}"
    if at_hz is not None:
        return f"{which}_at{at_hz:g}{end}"
    return f"{which}{'_mid' if mid else ''}{'_shoulders' if shoulders else ''}{end}"


def chain_config(name, which, k, tau, mid=False, shoulders=False, at_hz=None, lid=False):
    """The tree chain of k chambers of a design, fed at the centre, N = k times the design
    chamber's N, the mixture's species, dt and the design's frequency (``mid``: the
    middle of the design's window instead; with ``shoulders``, of the window of the
    design's chamber with shoulders, window_<which>_shoulders; ``at_hz``: that frequency).
    ``lid``: a lid at the walls' top even where the chamber has none (a lidless chain
    loses the grains its drive throws over a side wall)."""
    from jaxdem.scene.channel import resolve
    from jaxdem.studies.design.objective import design_config

    cfg = scene(name)
    d = designs(name)[which]
    if mid or at_hz is not None:
        d.pop("frequency_hz", None)
    if at_hz is not None:
        d["frequency_hz"] = float(at_hz)
    if "frequency_hz" not in d:  # a window search's design: the middle of its window
        w = window_row(name, f"{which}_shoulders" if shoulders else which)
        d["frequency_hz"] = w["nu_c_slow_hz"] - 0.5 * w["window_hz"]
    cfg["channel"].pop("shoulders", None)  # the chain has its own
    one = design_config({k_: v for k_, v in cfg.items() if k_ != "design"}, d)
    r1 = resolve(one)
    z = tomllib.loads(ZIGZAG.read_text())
    ch = z["channel"]
    for key in ("U", "L", "phi_deg", "theta_deg", "A", "frequency_hz", "wall_height"):
        ch[key] = float(r1["channel"][key])
    from jaxdem.scene.build import build

    n_one = build(r1)[3]  # the design chamber's N (it follows the chamber's area at the scene's eta)
    ch.update(k=int(k), N=int(k) * int(n_one), lid=bool(r1["channel"]["lid"]) or lid)
    z["species"] = copy.deepcopy(one["species"])
    if one.get("contact"):
        z["contact"] = copy.deepcopy(one["contact"])
    tag = _tag(which, mid, shoulders, at_hz, lid)
    z["scene"].update(dt=float(r1["scene"]["dt"]), duration=float(tau), name=f"{name}_chain_{tag}_k{k}")
    z["run"].update(warmup=100.0, segregation_window=100.0, chunk_time=10.0, progress=False, pour_max_time=40.0)
    return z


def chain(name, which, k, tau, mid=False, shoulders=False, at_hz=None, lid=False, more=False, max_overlap=None):
    """One chain run (chain_config); ``more``: ``tau`` more time units from the final state
    of the same chain's run (its tag with _more), the counts from there, at the first
    run's dt without the dt check; ``max_overlap``:
    the guard's limit, where the hardest impacts of a chain pass the default's."""
    from jaxdem.studies.sorter import run_sorter

    if which == "baseline" and name in BASELINE_OF:
        return
    out = OUT / name / f"chain_{_tag(which, mid, shoulders, at_hz, lid, more)}_k{k}"
    if (out / "segregation.json").exists():
        return
    cfg = chain_config(name, which, k, tau, mid, shoulders, at_hz, lid)
    if max_overlap is not None:
        cfg.setdefault("guard", {})["max_overlap"] = float(max_overlap)
    start = OUT / name / f"chain_{_tag(which, mid, shoulders, at_hz, lid)}_k{k}" if more else None
    if more:  # the dt check reads the fastest grain of the state it starts from, a running chain's; the dt is the first run's
        cfg.setdefault("guard", {})["check_dt"] = False
    run_sorter(cfg, out, log=quiet(f"{name} chain {which} k{k}"), from_dir=start)


def chain_row(name, which, k):
    """``which``: best, baseline, or baseline_mid (the baseline at the middle of its window)."""
    if which.startswith("baseline") and name in BASELINE_OF:
        return chain_row(BASELINE_OF[name], which, k)
    d = OUT / name / f"chain_{which}_k{k}"
    if not (d / "segregation.json").exists():
        return None
    seg = json.loads((d / "segregation.json").read_text())
    summ = json.loads((d / "summary.json").read_text())
    slow, fast = slow_fast(name)
    return {"frequency_hz": summ.get("frequency_hz"),
            "N": summ.get("N"), "time": summ.get("simulated_time"),
            "fast": fast, "slow": slow,
            "purity_up_fast": seg["purity_up_total"].get(fast), "purity_down_slow": seg["purity_down_total"].get(slow),
            "recovery_up_fast": seg["recovery_up"].get(fast), "recovery_down_slow": seg["recovery_down"].get(slow),
            "exits_up": summ["counts"]["up"], "exits_down": summ["counts"]["down"],
            "exits_by_species": {n: v["counts"] for n, v in summ.get("species", {}).items()},
            "chamber_counts": seg.get("profile_counts_mean"), "index_final": (seg.get("index") or [None])[-1],
            "R_net": {n: v["flow"].get("R_net") for n, v in summ.get("species", {}).items()},
            "R_net_err": {n: v["flow"].get("R_net_err") for n, v in summ.get("species", {}).items()},
            "wall_time_s": summ.get("wall_time_s"), "status": summ.get("status"), "error": summ.get("error")}


def shoulder_flows(name="mixture_design", k=4, seeds=3, tau=300.0):
    """The isolated baseline chamber with shoulders across its wide end at the chain's
    frequency: both species' R_net over ``seeds`` seeds, against the same chamber without
    them (occupancy.json's row at the chamber's own N) and the k-chamber chain
    (results/design/<name>/shoulder_flows.json)."""
    from jaxdem.studies.design.objective import design_config
    from jaxdem.studies.sweep.command import run_sweep

    out = OUT / name / "shoulder_flows.json"
    if out.exists():
        return
    c = chain_row(name, "baseline", k)
    base = design_config({k_: v for k_, v in scene(name).items() if k_ != "design"}, designs(name)["baseline"])
    base["channel"]["shoulders"] = True
    base["scene"]["duration"] = tau
    base["run"]["warmup"] = 100.0
    base["sweep"] = {"seed": list(range(seeds))}
    rows = run_sweep(base, OUT / name / "shoulder_flows", progress=False, log=quiet(f"{name} shoulder flows"))
    import numpy as np

    slow, fast = slow_fast(name)
    res = {"frequency_hz": c["frequency_hz"], "seeds": seeds, "time": tau, "chain_R_net": c["R_net"],
           "chain_R_net_err": c["R_net_err"],
           "shoulders": {sp: {"R_net": float(np.mean([r[f"R_net_{sp}"] for r in rows])),
                              "se": float(np.std([r[f"R_net_{sp}"] for r in rows], ddof=1) / math.sqrt(len(rows)))}
                         for sp in (slow, fast)}}
    occ = OUT / name / "occupancy.json"
    if occ.exists():
        o = json.loads(occ.read_text())
        res["no_shoulders"] = o["by_N"][str(o["N_own"])]
    out.write_text(json.dumps(res, indent=1))


#: feed blocks (lab frame, x in units of the chamber's length H) for --feed: grains re-inserted
#: near the narrow end, or near the wide end, instead of over the middle (the default)
FEEDS = {"narrow": (0.08, 0.24, 2.0), "wide": (0.76, 0.92, 4.0)}


def feed_flows(name="mixture_design", seeds=3, tau=300.0):
    """The shouldered baseline chamber at the chain's frequency with its re-insertion block
    near the narrow end or near the wide end (FEEDS: x from a H to b H, |y| < the half width
    given, clear of the walls by A): both species' R_net over ``seeds`` seeds, against
    the default block over the middle (shoulder_flows.json) and the chain
    (results/design/<name>/feed_flows.json).  In the chain a chamber is fed through its
    ends, by its neighbours; the isolated chamber at its middle."""
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve
    from jaxdem.studies.design.objective import design_config
    from jaxdem.studies.sweep.command import run_sweep

    out = OUT / name / "feed_flows.json"
    if out.exists():
        return
    ref = json.loads((OUT / name / "shoulder_flows.json").read_text())
    res = {"frequency_hz": ref["frequency_hz"], "seeds": seeds, "time": tau, "centre": ref["shoulders"],
           "chain_R_net": ref["chain_R_net"], "chain_R_net_err": ref["chain_R_net_err"], "blocks": {}}
    slow, fast = slow_fast(name)
    import numpy as np

    for where, (a, b, half) in FEEDS.items():
        base = design_config({k_: v for k_, v in scene(name).items() if k_ != "design"}, designs(name)["baseline"])
        base["channel"]["shoulders"] = True
        H = float(build(resolve(base))[2].H)
        base["channel"].update(insert_lo=[a * H, -half, 1.5], insert_hi=[b * H, half, 4.5])
        base["scene"]["duration"] = tau
        base["run"]["warmup"] = 100.0
        base["sweep"] = {"seed": list(range(seeds))}
        rows = run_sweep(base, OUT / name / f"feed_flows_{where}", progress=False, log=quiet(f"{name} feed {where}"))
        res["blocks"][where] = {"insert_lo": base["channel"]["insert_lo"], "insert_hi": base["channel"]["insert_hi"],
                                **{sp: {"R_net": float(np.mean([r[f"R_net_{sp}"] for r in rows])),
                                        "se": float(np.std([r[f"R_net_{sp}"] for r in rows], ddof=1) / math.sqrt(len(rows)))}
                                   for sp in (slow, fast)}}
    out.write_text(json.dumps(res, indent=1))


def occupancy(name="mixture_design", k=4, seeds=3, tau=300.0):
    """Does each chamber's own area fraction explain the chain?  The isolated chamber of the
    baseline design at the chain's frequency, with N set to each chamber's mean occupancy
    in the k-chamber chain (segregation.json's profile) and to the scene's own N, ``seeds``
    seeds each: both species' R_net against N (results/design/<name>/occupancy.json)."""
    from jaxdem.studies.design.objective import design_config
    from jaxdem.studies.sweep.command import run_sweep

    out = OUT / name / "occupancy.json"
    if out.exists():
        return
    c = chain_row(name, "baseline", k)
    counts = [int(round(sum(row))) for row in c["chamber_counts"]]
    cfg = scene(name)
    base = design_config({k_: v for k_, v in cfg.items() if k_ != "design"}, designs(name)["baseline"])
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve

    n_own = int(build(resolve(base))[3])
    base["channel"].pop("eta", None)
    base["scene"]["duration"] = tau
    base["run"]["warmup"] = 100.0
    Ns = sorted(set(counts + [n_own]))
    base["sweep"] = {"N": Ns, "seed": list(range(seeds))}
    rows = run_sweep(base, OUT / name / "occupancy", progress=False, log=quiet(f"{name} occupancy"))
    slow, fast = slow_fast(name)
    res = {"chain_chamber_counts": counts, "N_own": n_own, "frequency_hz": c["frequency_hz"], "seeds": seeds, "time": tau,
           "chain_R_net": c["R_net"], "chain_R_net_err": c["R_net_err"], "by_N": {}}
    import numpy as np

    for N in Ns:
        rs = [r for r in rows if int(r["N"]) == N]
        res["by_N"][str(N)] = {sp: {"R_net": float(np.mean([r[f"R_net_{sp}"] for r in rs])),
                                    "se": float(np.std([r[f"R_net_{sp}"] for r in rs], ddof=1) / math.sqrt(len(rs)))}
                               for sp in (slow, fast)}
    out.write_text(json.dumps(res, indent=1))


def chain_tags(name):
    """The chain runs stored for a search (chain_<tag>_k<k>: baseline, baseline_mid,
    best, ..._shoulders, baseline_at<nu>), its scene's baseline's included."""
    dirs = [OUT / name] + ([OUT / BASELINE_OF[name]] if name in BASELINE_OF else [])
    tags = {p.name[len("chain_"):p.name.rindex("_k")] for d in dirs for p in d.glob("chain_*_k*")}
    return sorted(t for t in tags if t.startswith("baseline") or (OUT / name / f"chain_{t}_k4").exists()
                  or (OUT / name / f"chain_{t}_k10").exists())


def report(names, ks):
    out = {}
    for name in names:
        p = OUT / name / "design.json"
        if not p.exists():
            continue
        dj = json.loads(p.read_text())
        row = {"objective": dj["objective"], "best": dj["best"], "region": dj["region"], "relevance": dj["relevance"],
               "slope_at_best": dj["slope_at_best"], "failed": len(dj.get("failed", [])),
               "designs": len(dj["evaluations"]), "simulated_time": dj["simulated_time"], "wall_time_s": dj["wall_time_s"],
               "baseline": designs(name)["baseline"],
               "window": {w: window_row(name, w) for w in ("baseline", "best", "baseline_shoulders")},
               # a shouldered scene's baseline is its baseline chamber with the shoulders
               "baseline_window": "baseline_shoulders" if scene(name)["channel"].get("shoulders") else "baseline",
               "chain": {w: {k: chain_row(name, w, k) for k in ks} for w in chain_tags(name)}}
        wb, wo = row["window"][row["baseline_window"]], row["window"]["best"]
        for est in ("window", "window_roots"):  # W by the paired contrast, and by the two roots
            if wb and wo and wb.get(f"{est}_hz") is not None and wo.get(f"{est}_hz") is not None:
                b, o = wb[f"{est}_hz"], wo[f"{est}_hz"]
                z, se = 1.959963984540054, math.hypot(wo[f"{est}_se_hz"], wb[f"{est}_se_hz"])
                row[f"{est}_ratio"] = o / b if b else None
                row[f"{est}_gain_hz"] = {"value": o - b, "interval_95": [o - b - z * se, o - b + z * se]}
        for key, f in (("sensitivity", "sensitivity_best.json"), ("occupancy", "occupancy.json"),
                       ("shoulder_flows", "shoulder_flows.json"), ("feed_flows", "feed_flows.json"),
                       ("reanalysed", "reanalysed.json")):
            if (OUT / name / f).exists():
                row[key] = json.loads((OUT / name / f).read_text())
        out[name] = row
    (OUT / "study.json").write_text(json.dumps(out, indent=1, default=float))
    print(tables(out))


def _f(v, fmt=".3g"):
    return "n/a" if v is None else format(v, fmt)


def tables(out):
    """The docs page's tables (markdown) from study.json's content."""
    lines = ["| search | designs (failed) | simulated time | best design | objective at best (surrogate) |",
             "|---|---|---|---|---|"]
    for name, r in out.items():
        d = ", ".join(f"{k} {v:.3g}" for k, v in r["best"]["design"].items())
        lines.append(f"| {name} | {r['designs']} ({r['failed']}) | {r['simulated_time']:.0f} | {d} | "
                     f"{r['best']['value']:.3g} ± {r['best']['sd']:.2g} |")
    lines += ["", "| search | W baseline (Hz) | W best (Hz) | ratio | W best − W baseline, 95 % | "
              "W by two roots: baseline, best (Hz) |", "|---|---|---|---|---|---|"]
    for name, r in out.items():
        wb, wo = r["window"][r["baseline_window"]], r["window"]["best"]
        g = r.get("window_gain_hz")
        roots = " , ".join(f"{_f(w['window_roots_hz'])} ± {_f(w['window_roots_se_hz'], '.2g')}" if w and "window_roots_hz" in w
                           else "n/a" for w in (wb, wo))
        lines.append(f"| {name} | {_f(wb and wb['window_hz'])} ± {_f(wb and wb['window_se_hz'], '.2g')} | "
                     f"{_f(wo and wo['window_hz'])} ± {_f(wo and wo['window_se_hz'], '.2g')} | {_f(r.get('window_ratio'))} | "
                     + (f"{g['value']:+.2f} [{g['interval_95'][0]:+.2f}, {g['interval_95'][1]:+.2f}]" if g else "n/a")
                     + f" | {roots} |")
    lines += ["", "| search | design | k | ν (Hz) | N | exits up / down | purity up (fast) | purity down (slow) | "
              "recovery up (fast) | recovery down (slow) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in out.items():
        for w, byk in r["chain"].items():
            for k, c in byk.items():
                if c:
                    label = w if c.get("status") in (None, "completed") else f"{w} (stopped at t = {c['time']:g})"
                    lines.append(f"| {name} | {label} | {k} | {c['frequency_hz']:.2f} | {c['N']} | {c['exits_up']} / "
                                 f"{c['exits_down']} | {_f(c['purity_up_fast'], '.2f')} | {_f(c['purity_down_slow'], '.2f')} | "
                                 f"{_f(c['recovery_up_fast'], '.2f')} | {_f(c['recovery_down_slow'], '.2f')} |")
    for name, r in out.items():
        sens = r.get("sensitivity")
        if not sens:
            continue
        sp = sens["species"]
        lines += ["", f"{name}, at nu = {sens['at']['frequency_hz']:.2f} Hz:", "",
                  "| p | delta | " + " | ".join(f"d nu_c({n})/dp" for n in sp) + " | dW/dp |",
                  "|---|---|" + "---|" * (len(sp) + 1)]
        for p, row in sens["params"].items():
            lines.append(f"| {p} | {row['delta']:.3g} | " + " | ".join(
                f"{row['species'][n]['dnu_c_dp']:+.2f} ± {row['species'][n]['se']:.2f}" for n in sp)
                + f" | {row['dW_dp']:+.2f} ± {row['dW_dp_se']:.2f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=list(MIXTURES), choices=list(MIXTURES))
    ap.add_argument("--search", action="store_true")
    ap.add_argument("--window", action="store_true")
    ap.add_argument("--sensitivity", action="store_true")
    ap.add_argument("--chain", action="store_true")
    ap.add_argument("--ks", type=int, nargs="*", default=[4, 10])
    ap.add_argument("--which", nargs="*", default=["best", "baseline"], choices=["best", "baseline"])
    ap.add_argument("--time", type=float, default=1000.0, help="the chain runs' simulated time")
    ap.add_argument("--mid", action="store_true", help="the chains at the middle of each design's window")
    ap.add_argument("--at-hz", type=float, nargs="*", default=None, help="the chains at these frequencies")
    ap.add_argument("--feed", action="store_true", help="the shouldered chamber fed near its narrow or its wide end")
    ap.add_argument("--occupancy", action="store_true", help="the chain's chamber occupancies in the isolated chamber")
    ap.add_argument("--shoulders", action="store_true",
                    help="the window of each --which design with the next chamber's shoulders across the wide end; "
                         "with --chain, the chains at the middle of that window")
    ap.add_argument("--recompute-contrasts", action="store_true",
                    help="every stored mixture search's paired window, with each species' own slope")
    ap.add_argument("--fast-root", action="store_true",
                    help="with --window, also the fast species' own search at each design (the window by two roots)")
    ap.add_argument("--lid", action="store_true", help="with --chain, the chains with a lid at the walls' top")
    ap.add_argument("--more", action="store_true", help="with --chain, --time more from each chain's final state")
    ap.add_argument("--max-overlap", type=float, default=None, help="with --chain, the guard's overlap limit")
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    for name in a.only:
        (OUT / name).mkdir(exist_ok=True)
        if a.search:
            search(name)
        if a.window or (a.shoulders and not a.chain):
            for w in a.which:
                window(name, w, shoulders=a.shoulders)
                if a.fast_root:
                    window(name, w, shoulders=a.shoulders, fast=True)
        if a.sensitivity:
            sensitivity(name)
        if a.chain:
            for k in a.ks:
                for w in a.which:
                    for f in a.at_hz or [None]:
                        chain(name, w, k, a.time, a.mid or a.shoulders, a.shoulders, f, a.lid, a.more, a.max_overlap)
    if a.occupancy:
        occupancy()
    if a.shoulders and not a.chain and "mixture_design" in a.only:
        shoulder_flows()
    if a.feed:
        feed_flows()
    if a.recompute_contrasts:
        recompute_contrasts()
        reanalyse_window_search()
    if a.report:
        report(a.only, a.ks)
    return 0


if __name__ == "__main__":
    __import__("jaxdem").setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the first jax computation
    sys.exit(main())
