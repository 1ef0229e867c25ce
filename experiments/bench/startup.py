"""Start-up: how long a short ``jaxdem run`` takes before and after its first step.

    python experiments/bench/startup.py                        # this checkout, 3 warm runs
    python experiments/bench/startup.py --compare /path/to/other/checkout --repeats 3

Every measurement is a fresh Python process (``PYTHONPATH`` set to the checkout):

* ``import jax``, ``import jaxdem`` and the full ``import jax_md`` on their own;
* ``jaxdem run configs/baseline.toml --set scene.duration=1 --set run.warmup=0`` (N = 250,
  2000 steps), once with a **cold** compile cache (a fresh ``JAXDEM_CACHE_DIR`` holding
  only the poured state, so nothing is poured) and then ``--repeats`` times **warm** (the
  same directory again).

Times are from the parent's ``Popen`` (so the interpreter's own start is included) to:
``import`` (``import jaxdem.cli`` done), ``first step`` (the first jitted chunk has been
compiled or loaded and launched: the first call of ``jaxdem.engine.run.run_chunk`` returned)
and ``total`` (``jaxdem run`` returned; its outputs written).  No timing is asserted
anywhere: the machine is shared and noisy, so compare the ratios within one run of this
script, where both checkouts ran side by side in time.  Writes ``startup.json`` and
``startup.png`` next to this file (``--out`` to change).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE))

import harness  # noqa: E402

ARGS = ["--set", "scene.duration=1", "--set", "run.warmup=0", "--no-progress"]

CHILD = r"""
import json, sys, time
marks = {}
import jaxdem.cli as cli
marks["import"] = time.time()
import jaxdem.engine.run as rn
_orig = rn.run_chunk
def _first(*a, **k):
    out = _orig(*a, **k)
    marks.setdefault("first_step", time.time())
    return out
rn.run_chunk = _first
rc = cli.main(sys.argv[1:])
marks["total"] = time.time()
marks["rc"] = rc
print("STARTUP_MARKS " + json.dumps(marks))
"""


def _env(tree, cache):
    env = dict(os.environ, PYTHONPATH=str(tree), JAXDEM_CACHE_DIR=str(cache))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return env


def _timed(cmd, env, cwd):
    t0 = time.time()
    _, r = harness.time_command(cmd, env=env, cwd=cwd)
    return t0, time.time(), r.stdout


def import_times(tree, cache, full_jax_md=False):
    env = _env(tree, cache)
    out = {}
    light = (Path(tree) / "jaxdem" / "_jaxmd.py").exists()  # an older checkout imports all of jax-md
    cases = [("python", "pass"), ("jax", "import jax"), ("jaxdem", "import jaxdem"),
             ("jaxdem + jax-md as it imports it",
              "import jaxdem, jaxdem.engine.jaxmd_light as m; m.modules()" if light else "import jaxdem, jax_md")]
    if full_jax_md:
        cases.append(("jax + the full jax_md", "import jax, jax_md"))
    for name, code in cases:
        t0, t1, _ = _timed([sys.executable, "-c", code], env, tree)
        out[name] = t1 - t0
    return out


def one_run(tree, cache, config, out_dir):
    env = _env(tree, cache)
    t0, t1, stdout = _timed([sys.executable, "-c", CHILD, "run", str(config), "--out", str(out_dir), *ARGS], env, tree)
    line = next(l for l in stdout.splitlines() if l.startswith("STARTUP_MARKS "))
    m = json.loads(line.split(" ", 1)[1])
    return {"import": m["import"] - t0, "first_step": m["first_step"] - t0, "total": m["total"] - t0,
            "process": t1 - t0}


def find_pour(config, tree, seed_cache):
    """A cache directory holding the poured state of ``config`` (poured once if needed)."""
    if not any(seed_cache.glob("pour_*.npz")):
        print(f"pouring once into {seed_cache} (minutes) ...", flush=True)
        one_run(tree, seed_cache, config, Path(tempfile.mkdtemp(prefix="startup_pour_")))
    return sorted(seed_cache.glob("pour_*.npz"))


def bench_tree(label, tree, config, pours, repeats, work):
    cache = work / f"cache_{label}"
    cache.mkdir(parents=True)
    for p in pours:
        shutil.copy(p, cache / p.name)
    rec = {"tree": str(tree), "imports": import_times(tree, cache, full_jax_md=label == "this")}
    rec["cold"] = one_run(tree, cache, config, work / f"out_{label}_cold")
    rec["warm"] = [one_run(tree, cache, config, work / f"out_{label}_warm{i}") for i in range(repeats)]
    rec["warm_median"] = {k: statistics.median(r[k] for r in rec["warm"]) for k in rec["cold"]}
    return rec


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels, bars = [], {"import": [], "first_step": [], "total": []}
    for name, rec in res["trees"].items():
        for kind in ("cold", "warm_median"):
            labels.append(f"{name}\n{'cold' if kind == 'cold' else 'warm (median)'}")
            for k in bars:
                bars[k].append(rec[kind][k])
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(labels), 4))
    x = range(len(labels))
    w = 0.27
    for i, (k, v) in enumerate(bars.items()):
        b = ax.bar([xi + (i - 1) * w for xi in x], v, w, label={"first_step": "first step"}.get(k, k))
        ax.bar_label(b, fmt="%.1f", fontsize=7)
    ax.axhline(3.0, color="k", lw=0.8, ls="--", label="target: first step <= 3 s (warm)")
    ax.set_xticks(list(x), labels, fontsize=8)
    ax.set_ylabel("seconds from process start")
    ax.set_title("jaxdem run, baseline N = 250, 1 time unit", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(REPO / "configs" / "baseline.toml"))
    ap.add_argument("--compare", default=None, metavar="CHECKOUT", help="another checkout to measure side by side")
    ap.add_argument("--repeats", type=int, default=3, help="warm runs per checkout (default 3)")
    ap.add_argument("--pour-cache", default=os.environ.get("JAXDEM_CACHE_DIR", str(Path.home() / ".cache" / "jaxdem")),
                    help="where to find (or make) the poured state; default JAXDEM_CACHE_DIR")
    ap.add_argument("--out", default=str(HERE))
    a = ap.parse_args()
    if a.repeats < 1:
        ap.error("--repeats must be >= 1")
    config = Path(a.config).resolve()
    work = Path(tempfile.mkdtemp(prefix="jaxdem_startup_"))
    trees = {"this": REPO}
    if a.compare:
        trees = {"compare": Path(a.compare).resolve(), "this": REPO}
    pours = find_pour(config, REPO, Path(a.pour_cache))
    res = {"config": str(config), "args": ARGS, "load_avg_start": os.getloadavg(), "cpus": os.cpu_count(),
           "trees": {}}
    for name, tree in trees.items():
        print(f"measuring {name}: {tree}", flush=True)
        res["trees"][name] = bench_tree(name, tree, config, pours, a.repeats, work)
        print(json.dumps({k: res["trees"][name][k] for k in ("imports", "cold", "warm_median")}, indent=1), flush=True)
    res["load_avg_end"] = os.getloadavg()
    if a.compare:
        c, t = res["trees"]["compare"], res["trees"]["this"]
        res["ratios_compare_over_this"] = {kind: {k: c[kind][k] / t[kind][k] for k in ("import", "first_step", "total")}
                                          for kind in ("cold", "warm_median")}
        print("compare / this:", json.dumps(res["ratios_compare_over_this"], indent=1))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    harness.write_json(out / "startup.json", res)
    plot(res, out / "startup.png")
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {out / 'startup.json'} and {out / 'startup.png'}")


if __name__ == "__main__":
    main()
