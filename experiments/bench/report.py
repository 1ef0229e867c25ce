"""Writes docs/benchmarks.md from the benchmark JSON next to this script.

    python experiments/bench/report.py            # writes docs/benchmarks.md
    python experiments/bench/report.py --check    # exits 1 if the page is not up to date

Sources: side_by_side.json (side_by_side.py, compact), lammps_restitution.json
(lammps_restitution.py), startup.json (startup.py), fused_kernels.json (fused_kernels.py),
kernel_routes.json (kernel_routes.py), step_parts.json (step_parts.py), clump_scene.json
(clump_scene.py), process_profile.json (process_profile.py), the sweeps' JSON
(sweep_side_by_side.py) and measured.json (measurements whose scripts are not kept, each with
its command).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
PAGE = REPO / "docs" / "benchmarks.md"
CMD = "python experiments/bench/report.py"


def _load(name):
    return json.loads((HERE / name).read_text())


def _e(x):
    return f"{x:.3g}" if x < 1e3 else f"{x:.2e}".replace("e+0", "e")


def _table(cols, rows):
    out = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return out


def side_by_side(sbs):
    s = sbs["summary"]
    p, c, b = s["production"], s["closed"], s["bed"]
    cmd = sbs["meta"]["command"]
    L = ["## jaxdem against LAMMPS, one core each", "",
         f"`{cmd}` (experiments/bench/side_by_side.py; raw numbers in experiments/bench/side_by_side.json).  "
         f"Each code is pinned to its own core, both started together, {len(sbs['scenes']['closed']['pairs'])} "
         "repeats with the cores swapped; best of each code over the repeats.  Ratio = jaxdem particle-steps/s ÷ "
         "LAMMPS particle-steps/s (> 1: jaxdem faster).  The same contact law in both codes (experiments/bench/lammps.py); "
         f"jaxdem's contact passes and list rebuild: {sbs.get('jaxdem_kernel', 'xla')} (`contact.kernel`).  The "
         "time to solution is LAMMPS's process time over jaxdem's for the same 100 time units; jaxdem's command ran "
         "twice, untimed, before the timed runs (its compile cache and list capacities warm, as on a rerun).", ""]
    rows = [["production job (`jaxdem run configs/baseline.toml` at 10 Hz, 100 time units, exits and re-insertion "
             "in both): stepping", _e(p["jaxdem_steady"]), _e(p["lammps_loop"]), f"{p['ratio_steady_over_loop']:.2f}"],
            ["the same, whole process", f"{p['jaxdem_process_s']:.1f} s ({_e(p['jaxdem_process'])})",
             f"{p['lammps_process_s']:.1f} s ({_e(p['lammps_process'])})", f"{p['ratio_process']:.2f}"],
            ["closed chamber, N = 250, 5 Hz", _e(c["jaxdem"]), _e(c["lammps"]), f"{c['ratio']:.2f}"]]
    own = s.get("production_own_dt")
    if own:  # time to solution: each code at its own default dt, warm caches
        rec = sbs["scenes"]["production_own_dt"]
        rows.insert(2, [f"the same, each code at its own default dt (jaxdem {rec['jaxdem_dt']:g}, LAMMPS "
                        f"{rec['lammps_dt']:g}), whole process with warm caches: time to solution",
                        f"{own['jaxdem_process_s']:.2f} s", f"{own['lammps_process_s']:.2f} s",
                        f"{own['ratio_time_to_solution']:.2f}"])
    for n in sorted(b, key=int):
        rows.append([f"bed of {int(n):,} grains".replace(",", " "), _e(b[n]["jaxdem"]), _e(b[n]["lammps"]),
                     f"{b[n]['ratio']:.2f}"])
    L += _table(["scene", "jaxdem", "LAMMPS", "ratio"], rows)
    ex = p["exits"][0]
    L += ["", f"Exits over the production job's 100 time units: jaxdem {ex['jaxdem']['up']} up / {ex['jaxdem']['down']} "
          f"down, LAMMPS {ex['lammps']['up']} / {ex['lammps']['down']} (LAMMPS checks the exits every 100 steps, "
          "jaxdem every step).  jaxdem's stepping rate is its steady state (the first chunk, with the compile, left "
          "out); LAMMPS's is its `Loop time`.", ""]
    return L


def fused(fk):
    cmd = fk["meta"]["command"]
    L = ["## The fused kernels against the XLA path", "",
         f"`{cmd}` (experiments/bench/fused_kernels.py; experiments/bench/fused_kernels.json): whole steps with "
         "`contact.kernel = \"xla\"` and `\"fused\"` (the grain-grain pass, the walls' pass and the "
         "neighbour-list rebuild as C++ kernels, with every law of the pair kernel, the history spring included, at "
         "the grains and at the walls; everything else the same XLA program), jitted scans timed round-robin in one "
         f"process on one core (`taskset -c 1`), best of {fk['repeats']}.", ""]
    names = {"sorter_250": "micro-sorter, N = 250, 10 Hz, dt 8e-4", "bed_2000": "bed of 2 000 grains",
             "sorter_250_history": "micro-sorter, history friction",
             "bed_20000": "bed of 20 000 grains",
             "bed_2000_history": "bed of 2 000, history friction", "sorter_250_x8": "micro-sorter, 8 copies (a sweep's batch)"}
    rows = [[names.get(k, k), f"{v['xla']['us_per_step_best']:.1f}", f"{v['fused']['us_per_step_best']:.1f}",
             f"{v['speedup_best']:.2f}", f"{v['max_position_difference']:.1e} after {v['steps']}"]
            for k, v in fk["scenes"].items()]
    L += _table(["scene", "XLA µs/step", "fused µs/step", "speed-up", "positions apart"], rows)
    return L + [""]


def routes(kr):
    w = kr["meta"]["versions"].get("warp")
    L = ["## Routes to a fused pair pass", "",
         f"`{kr['meta']['command']}` (experiments/bench/kernel_routes.json): the micro-sorter's pair pass alone (Hertz, "
         "dashpot, viscous friction, onset \"touch\") as XLA ops, as the C++ XLA FFI kernel jaxdem ships, and as an "
         f"NVIDIA Warp {w} kernel through `warp.jax_kernel` (one thread per slot, atomic adds), on one core, best of "
         f"{kr['repeats']}; forces relative to the XLA pass's.", ""]
    names = {"xla": "XLA ops", "cpp_ffi": "C++ FFI kernel", "warp": "Warp kernel"}
    rows = []
    for k, v in kr["scenes"].items():
        for r in ("xla", "cpp_ffi", "warp"):
            if r in v:
                rows.append([f"{k} ({v['pairs']} pairs)", names[r], f"{v[r]['us_per_pass_best']:.1f}",
                             f"{v[r]['ns_per_pair']:.1f}", f"{v['force_difference_relative'][r]:.1e}"])
    L += _table(["scene", "route", "µs per pass", "ns per pair", "forces apart"], rows)
    return L + [""]


def parts(sp):
    L = ["## Where the micro-sorter's step goes", "",
         f"`{sp['meta']['command']}` (experiments/bench/step_parts.json): each part alone as a jitted scan of "
         f"{sp['steps']} calls, timed round-robin in one process on one core (each part alone also scales the positions "
         "by 1 + 1e-15 a call, so that XLA cannot hoist their share out of the loop).  A rebuild runs at every call "
         "here; in the step it runs once every ~40 steps at 10 Hz (52 of 2 000 steps measured), so the fused "
         "rebuild costs the step ~0.5 µs and jax-md's ~8 µs.  Alone, the XLA wall pass is faster than the wall "
         "kernel with the XLA ops that feed it (the walls' geometry table, the slots); in the step the kernel "
         "saves 1.5 µs (21.1 against 19.6 µs, and 660 against 512 µs on the bed of 20 000, measured with the "
         "pair kernel in both).  The rest of the step is the integration and the neighbour-list check.", ""]
    rows = [[k, f"{v['us_per_step_best']:.1f}", f"{v['us_per_step_median']:.1f}"] for k, v in sp["parts"].items()]
    L += _table(["part", "µs/step (best)", "µs/step (median)"], rows)
    return L + [""]


def clumps(cs):
    c, s = cs["clumps"], cs["spheres"]
    L = ["## Rigid clumps against spheres", "",
         f"`taskset -c 1 {cs['command']}` (experiments/bench/clump_scene.json): the production job's chamber with "
         f"{cs['bodies']} aspect-2 clumps ({cs['n_spheres']} component spheres) against the same chamber with "
         f"{cs['n_spheres']} free spheres of the component radius, each stepped by `run.simulate` (exits, re-insertion, "
         "the cell list), the two in turn; `contact.kernel = \"auto\"` (the fused contact passes and list rebuild in "
         "both, the fused body work in the clumps).", ""]
    rows = [["clumps", f"{c['us_per_step']:.0f}", f"{c['us_per_step_min']:.0f}", f"{c['K']}"],
            ["spheres", f"{s['us_per_step']:.0f}", f"{s['us_per_step_min']:.0f}", f"{s['K']}"],
            ["ratio per component-sphere-step", f"**{cs['cost_ratio']:.2f}x**", f"{cs['cost_ratio_fastest']:.2f}x", ""]]
    L += _table(["scene", "µs/step (median of turns)", "µs/step (fastest turn)", "list width K"], rows)
    return L + [""]


def production_300(p3):
    """The production job at the length the project defines it by (300 time units)."""
    if p3 is None:
        return []
    s, rec = p3["summary"], p3["scenes"]["production_own_dt"]
    p, own = s["production"], s["production_own_dt"]
    L = ["## The production job at its full length", "",
         f"`{p3['meta']['command']}` (experiments/bench/side_by_side.py; its JSON copied to "
         "experiments/bench/side_by_side_300.json): "
         f"as above, for {rec['time_units']:g} time units, the length of the production job (`configs/baseline.toml`'s "
         "`scene.duration`).  Both codes pinned to their own cores and started together, "
         f"{len(rec['pairs'])} repeats with the cores swapped, best of each.", ""]
    rows = [["stepping, the same dt (particle-steps/s)", _e(p["jaxdem_steady"]), _e(p["lammps_loop"]),
             f"{p['ratio_steady_over_loop']:.2f}"],
            ["whole process, the same dt", f"{p['jaxdem_process_s']:.2f} s", f"{p['lammps_process_s']:.2f} s",
             f"{p['ratio_process']:.2f}"],
            [f"whole process, each code at its own default dt (jaxdem {rec['jaxdem_dt']:g}, LAMMPS {rec['lammps_dt']:g}), "
             "warm caches: **time to solution**", f"{own['jaxdem_process_s']:.2f} s", f"{own['lammps_process_s']:.2f} s",
             f"**{own['ratio_time_to_solution']:.2f}**"]]
    return L + _table(["production job, 300 time units", "jaxdem", "LAMMPS", "ratio"], rows) + [""]


def process(pp):
    """Where the production job's process spends its time (process_profile.json)."""
    if pp is None:
        return []
    m, T = pp["median"], pp["time_units"]
    L = ["## Where the production job's process spends its time", "",
         f"`{pp['meta']['command']}` (experiments/bench/process_profile.py; experiments/bench/process_profile.json): "
         f"`{pp['command']}` at {T:g} time units on one core, warm caches; the phases from the command's own log "
         f"lines, stamped as they arrive, median of {len(pp['runs'])} runs.", ""]
    rows = [["start: the interpreter, `import jaxdem`, the scene file, the cached pour", f"{m['start_s']:.2f} s"],
            ["set-up: lists, first forces, first thermo line (their programs traced and loaded)", f"{m['set_up_s']:.2f} s"],
            [f"first chunk ({m['first_chunk_time']:g} time units, with its program's trace and load)",
             f"{m['first_chunk_s']:.2f} s"],
            [f"the other chunks ({m['stepping_time']:g} time units; {m['stepping_s_per_time_unit']:.4f} s a time unit)",
             f"{m['stepping_s']:.2f} s"],
            ["outputs: flow statistics, summary.json, flow.png, state.npz", f"{m['outputs_s']:.2f} s"],
            ["exit", f"{m['exit_s']:.2f} s"], ["**the whole process**", f"**{m['process_s']:.2f} s**"]]
    L += _table(["phase", "seconds"], rows)
    if pp.get("perf_parts"):
        parts, ker = pp["perf_parts"], pp["perf_kernels"] or {}
        L += ["", "Where the CPU goes, from one more run under `perf record -e cpu-clock` (the whole process's "
              "samples; the kernels', XLA's code's and XLA's runtime's are the stepping's):", ""]
        L += _table(["part of the program", "share of the samples"],
                    [[k, f"{v:.1%}"] for k, v in sorted(parts.items(), key=lambda kv: -kv[1]) if v >= 0.005])
        if ker:
            L += ["", "jaxdem's kernels: " + ", ".join(f"{k} {v:.1%}" for k, v in sorted(ker.items(), key=lambda kv: -kv[1])
                                                      if v >= 0.001) + "."]
    return L + [""]


def _sweep_rows(sw, digits):
    """A sweep table's rows: each jaxdem mode's wall time, LAMMPS's and their ratio."""
    return [[f"`jaxdem sweep {'--workers 2' if k == 'workers 2' else '--batch'}`", f"{v['jaxdem_wall_s']:.{digits}f} s",
             f"{v['lammps_wall_s']:.{digits}f} s", f"{v['ratio_time_to_solution']:.2f}"] for k, v in sw["summary"].items()]


def sweep(sw):
    if sw is None:
        return []
    L = ["## A sweep of the production job, both cores", "",
         f"`{sw['meta']['command']}` (experiments/bench/sweep_side_by_side.py; experiments/bench/sweep_side_by_side.json): "
         f"{sw['points']} frequencies over 4..12 Hz, {sw['time_units']:g} time units each from the same poured state, "
         f"each code at its own default dt (jaxdem {sw['jaxdem_dt']:g}, LAMMPS {sw['lammps_dt']:g}); jaxdem's whole "
         "`jaxdem sweep` command (its caches warmed by two untimed runs of each mode), LAMMPS's runs as a queue of "
         "independent processes, one per core at a time.  Ratio = LAMMPS's wall time ÷ jaxdem's, best of "
         f"{len(sw['rounds'])} rounds.", ""]
    L += _table(["jaxdem mode", "jaxdem", "LAMMPS (2 ranks of runs)", "time to solution"], _sweep_rows(sw, 2))
    return L + [""]


def sweep_300(sw):
    """The same sweep with every point at the production job's length."""
    if sw is None:
        return []
    L = [f"The same sweep with every point {sw['time_units']:g} time units long, the production job's length: "
         f"`{sw['meta']['command']}` (experiments/bench/sweep_side_by_side_300.json), "
         + (f"best of {len(sw['rounds'])} rounds." if len(sw["rounds"]) > 1 else "one round."), ""]
    L += _table([f"jaxdem mode, {sw['time_units']:g} time units a point", "jaxdem", "LAMMPS (2 ranks of runs)",
                 "time to solution"], _sweep_rows(sw, 1))
    return L + [""]


def restitution(r, sbs):
    """The restitution error per steps per contact (lammps_restitution.json), priced at each
    code's per-step cost on the production job from side_by_side.json (the accuracy per
    step does not change with the speed; the price does)."""
    p = sbs["summary"]["production"]
    us_j, us_l = 250 * 1e6 / p["jaxdem_steady"], 250 * 1e6 / p["lammps_loop"]
    L = ["## Accuracy per cost against LAMMPS", "",
         "`python experiments/bench/lammps_restitution.py` (experiments/bench/lammps_restitution.json): the "
         "restitution error of head-on Hertz + dashpot impacts (clamped) against steps per contact, priced at each "
         "code's per-step cost on the production job in experiments/bench/side_by_side.json "
         f"(jaxdem {us_j:.1f} µs, LAMMPS {us_l:.1f} µs per step).  LAMMPS's error is first order, jaxdem's second "
         "order (contact onset \"touch\").", ""]
    rows = [[f"{x['target']:.0e}", f"{x['lammps_steps_per_contact']:.0f}", f"{x['jaxdem_steps_per_contact']:.0f}",
             f"{x['lammps_steps_per_contact'] * us_l / (x['jaxdem_steps_per_contact'] * us_j):.2f}"]
            for x in r["equal_error"] if x["ratio_lammps_over_jaxdem"]]
    L += _table(["restitution error", "LAMMPS steps/contact", "jaxdem steps/contact",
                 "LAMMPS wall time ÷ jaxdem's"], rows)
    return L + [""]


def startup(m, st):
    t = st["trees"]["this"]
    warm = [w["first_step"] for w in t["warm"]]
    L = ["## Start-up", "",
         f"`{st['meta']['command']}` (experiments/bench/startup.json): a 1-unit `jaxdem run configs/baseline.toml` "
         "in a fresh process, seconds to its first step with a warm compile cache (the fused kernels' library "
         "included) and with a cold one (the kernels compiled by g++ and every program by XLA).", "",
         f"- warm: first step after {', '.join(f'{x:.2f}' for x in warm)} s, **median {statistics.median(warm):.2f} s**; "
         f"`import jaxdem` {t['warm_median']['import']:.2f} s (jax and the engine load on first use, within the time to "
         f"the first step), the whole process {t['warm_median']['process']:.2f} s;",
         f"- cold: first step after {t['cold']['first_step']:.1f} s, the whole process {t['cold']['process']:.1f} s.", ""]
    return L


def facts(m):
    L = ["## Measured facts", "",
         "Settled measurements.  The probe scripts that made them ship with jaxdem 0.1.0 (its experiments/bench/); "
         "each command is the one that produced the figure.", ""]
    for f in m["facts"]:
        L += [f"### {f['topic']}", "", f"`{f['command']}` ({f['setup']}).", ""]
        L += _table(f["table"]["columns"], f["table"]["rows"])
        L += ["", f["conclusion"], ""]
    return L


def render():
    sbs, rest, st, m, fk, kr, sp, cs = (_load(n) for n in ("side_by_side.json", "lammps_restitution.json",
                                                            "startup.json", "measured.json", "fused_kernels.json",
                                                            "kernel_routes.json", "step_parts.json", "clump_scene.json"))
    sw = _load("sweep_side_by_side.json") if (HERE / "sweep_side_by_side.json").exists() else None
    p3 = _load("side_by_side_300.json") if (HERE / "side_by_side_300.json").exists() else None
    sw3 = _load("sweep_side_by_side_300.json") if (HERE / "sweep_side_by_side_300.json").exists() else None
    pp = _load("process_profile.json") if (HERE / "process_profile.json").exists() else None
    L = [f"_Generated by `{CMD}` from the JSON in experiments/bench/; edit the JSON or the script, not this page._", "",
         "# Benchmarks", "",
         "Every figure below comes with the command that produced it; the scripts are in experiments/bench/ "
         "(README.md there says what each measures).  The machine is shared, so only ratios measured within one "
         f"run, with the variants interleaved, carry weight.  Machine: {m['machine']}.", ""]
    L += side_by_side(sbs) + production_300(p3) + process(pp) + fused(fk) + routes(kr) + parts(sp) + clumps(cs)
    L += sweep(sw) + sweep_300(sw3)
    L += restitution(rest, sbs) + startup(m, st) + facts(m)
    return "\n".join(L).rstrip() + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args()
    txt = render()
    if a.check:
        ok = PAGE.exists() and PAGE.read_text() == txt
        print("docs/benchmarks.md is up to date" if ok else f"docs/benchmarks.md is stale: run {CMD}")
        return 0 if ok else 1
    PAGE.write_text(txt)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
