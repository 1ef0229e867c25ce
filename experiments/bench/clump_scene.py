"""The cost of rigid clumps in the production job: the baseline micro-sorter (5 Hz,
exits and re-insertion, the cell list) with N = 240 aspect-2 clumps of 3 spheres, against
the same chamber with 3N = 720 spheres of the clump's component radius, per
component-sphere-step.

    python experiments/bench/clump_scene.py [--bodies 240] [--steps 8000] [--repeats 2]

Both scenes are poured by ``jaxdem.scene.pour`` (cached), then stepped by ``run.simulate``
(exits, re-insertion and neighbour-list checks included, as ``jaxdem run`` does) in equal
chunks; the first chunk is left out of the rate, and the two scenes take turns
``--repeats`` times.  Kept: the median of the turns and their fastest, and the ratio of
each (on a shared host the fastest turn is the one least slowed by other work; the two
ratios bracket what the clumps cost).  Also
recorded: each scene's neighbour-list width K and how many of the clump scene's list
entries are pairs inside one clump (computed, then masked).  Writes
experiments/bench/clump_scene.json.
"""

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import harness  # noqa: E402

HERE = Path(__file__).parent


def scene(over, log):
    harness.setup()
    from jaxdem.engine import step as stp
    from jaxdem.scene.build import build, channel_state
    from jaxdem.scene.channel import resolve
    from jaxdem.scene.pour import pour

    cfg = resolve({"channel": {"frequency_hz": 5.0, **over.get("channel", {})}, "species": over["species"],
                   "scene": {"dt": 5e-4}, "run": {"progress": False}})
    spec, params, ch, N, _ = build(cfg)
    g = pour(cfg, spec, params, ch, N, log=log)
    st = channel_state(cfg, spec, g["pos"], g["vel"], g["omega"], q=g.get("q"), seed=0)
    return spec, params, stp.prepare(spec, params, st, extra_capacity=2)


def widths(spec, st):
    """(K, mean live entries per sphere, mean live entries per sphere inside one clump)."""
    idx = np.asarray(st.nbrs.idx)
    n = idx.shape[0]
    live = idx < n
    out = [int(idx.shape[1]), float(live.sum() / n)]
    if st.bodies is not None:
        of = np.asarray(st.bodies.of)
        same = live & (of[np.minimum(idx, n - 1)] == of[:, None])
        out.append(float(same.sum() / n))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bodies", type=int, default=240)
    ap.add_argument("--steps", type=int, default=8000)
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args()
    harness.setup()
    from jaxdem.scene.clumps import line_template

    r = float(line_template(2.0, n=3).radii[0])
    B = a.bodies
    scenes = {"clumps": scene({"channel": {"N": B}, "species": [{"name": "rod", "aspect": 2.0}]}, print),
              "spheres": scene({"channel": {"N": 3 * B}, "species": [{"name": "ball", "diameter": 2 * r,
                                                                    "density": 1.0 / (2 * r) ** 3 / 3}]}, print)}
    chunk, steps = harness.chunking(a.steps, max_chunk=2000, min_chunks=4)
    per = {k: [] for k in scenes}
    info = {}
    for _ in range(a.repeats + 1):  # the first turn compiles and is left out
        for k, (spec, p, st) in scenes.items():
            _, _, out = harness.simulate_timed(spec, p, st, steps, chunk)
            per[k].append(out["us_per_step"])
            info[k] = {key: out[key] for key in ("neighbor", "steps", "chunk") if key in out}
    rec = {"bodies": B, "n_spheres": 3 * B, "component_radius": r}
    for k, (spec, _, st) in scenes.items():
        us = statistics.median(per[k][1:])
        w = widths(spec, st)
        rec[k] = {"us_per_step": us, "us_per_step_min": min(per[k][1:]), "us_per_step_turns": per[k][1:],
                  "first_turn_us_per_step": per[k][0],
                  "sphere_steps_per_s": 3 * B * 1e6 / us, "K": w[0], "neighbours_per_sphere": w[1], **info[k]}
        if len(w) > 2:
            rec[k]["same_clump_entries_per_sphere"] = w[2]
    rec["cost_ratio"] = rec["clumps"]["us_per_step"] / rec["spheres"]["us_per_step"]
    rec["cost_ratio_fastest"] = rec["clumps"]["us_per_step_min"] / rec["spheres"]["us_per_step_min"]
    print(f"clumps {rec['clumps']['us_per_step']:.0f} us/step (K {rec['clumps']['K']}), spheres "
          f"{rec['spheres']['us_per_step']:.0f} us/step (K {rec['spheres']['K']}): {rec['cost_ratio']:.2f}x "
          f"per component-sphere-step (fastest turns {rec['clumps']['us_per_step_min']:.0f} and "
          f"{rec['spheres']['us_per_step_min']:.0f}: {rec['cost_ratio_fastest']:.2f}x)", flush=True)
    print(harness.write_json(HERE / "clump_scene.json", {**rec, "command": " ".join(["python", *sys.argv])}))


if __name__ == "__main__":
    main()
