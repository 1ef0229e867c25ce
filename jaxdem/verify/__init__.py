"""``jaxdem verify``: the analytic validation cases of thesis chapter 4 (and a few more),
run from the shipped scene files of ``configs/validation/``, with their plots in the form
of Figs. 4.1-4.6 and a pass/fail table against each analytic answer.

:func:`verify` writes ``OUT/verify.json`` (every check: measured, expected, error,
tolerance, passed; the time each case took) and the figures ``fig4_1_incline.png``,
``fig4_2_height_elastic.png``, ``fig4_3_force_elastic.png``, ``fig4_4_height_damped.png``,
``fig4_5_force_elastic_damped.png`` and ``fig4_6_force_damping.png``.  The cases and their
tolerances are those of tests/test_validation_*.py (see :mod:`.cases`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from jaxdem.verify.cases import CASES
from jaxdem.verify.plots import plot_all


def validation_dir(configs=None) -> Path:
    """The shipped validation scene files: ``configs`` if given, else the repository's
    ``configs/validation`` beside the package (an editable install or a checkout)."""
    d = Path(configs) if configs else Path(__file__).resolve().parents[2] / "configs" / "validation"
    if not (d / "drop_elastic.toml").exists():
        raise FileNotFoundError(f"no validation scene files in {d}: give --configs DIR (the repository's "
                                "configs/validation)")
    return d


def verify(out_dir, cases=None, configs=None, log=print) -> dict:
    """Run ``cases`` (names of :data:`CASES`; default all), write the table and the
    figures to ``out_dir``; returns the verify.json content."""
    from jaxdem.scene import load_scene

    names = list(CASES) if not cases else list(cases)
    bad = [n for n in names if n not in CASES]
    if bad:
        raise ValueError(f"unknown case(s) {', '.join(bad)}: choose from {', '.join(CASES)}")
    src = validation_dir(configs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def run(name, overrides):
        scene = load_scene(src / f"{name}.toml", overrides=list(overrides))
        st, rec = scene.run()
        return scene, st, rec

    results, series, t_all = [], {}, time.perf_counter()
    for name in names:
        fn, figs, what = CASES[name]
        t0 = time.perf_counter()
        rows, s = fn(run)
        wall = time.perf_counter() - t0
        if s is not None:
            series[name] = s
        results.append({"case": name, "what": what, "figures": figs, "wall_time_s": wall, "checks": rows,
                        "passed": all(r["passed"] for r in rows)})
        log(f"verify: {name}: {'pass' if results[-1]['passed'] else 'FAIL'} ({wall:.1f} s)")
    figures = plot_all(series, out)
    body = {"passed": all(r["passed"] for r in results), "n_checks": sum(len(r["checks"]) for r in results),
            "n_failed": sum(not c["passed"] for r in results for c in r["checks"]),
            "wall_time_s": time.perf_counter() - t_all, "configs": str(src), "figures": figures, "cases": results}
    from jaxdem.output.io import versions

    body["versions"] = versions()
    (out / "verify.json").write_text(json.dumps(body, indent=2))
    return body


def table(body) -> str:
    """The pass/fail table as text."""
    lines = [f"{'case':<19} {'quantity':<34} {'measured':>12} {'expected':>12} {'error':>9} {'tol':>7}  result",
             "-" * 104]
    for r in body["cases"]:
        for c in r["checks"]:
            lines.append(f"{r['case']:<19} {c['quantity'][:34]:<34} {c['measured']:>12.6g} {c['expected']:>12.6g} "
                         f"{c['error']:>9.2e} {c['tolerance']:>7.0e}  {'pass' if c['passed'] else 'FAIL'}")
    lines.append("-" * 104)
    lines.append(f"{body['n_checks'] - body['n_failed']}/{body['n_checks']} checks passed in {body['wall_time_s']:.0f} s"
                 + ("" if body["passed"] else f"; {body['n_failed']} FAILED"))
    return "\n".join(lines)


__all__ = ["CASES", "table", "validation_dir", "verify"]
