"""``jaxdem run``: a general scene (trajectory + summary) or a channel scene (flow rates,
resumable)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from jaxdem.cli.common import apply_cores, err, guarded, load_general, output_dir, read_file, resolve_channel
from jaxdem.output.io import versions
from jaxdem.output.progress import Progress


def run_channel(args, cfg, src) -> int:
    from jaxdem.scene import ConfigError
    from jaxdem.scene.reader import dir_name, name_with_overrides
    from jaxdem.scene.schema import CHANNEL_DEFAULTS

    sc = cfg.setdefault("scene", {})
    if isinstance(sc, dict):  # the name follows the overrides (a bad [scene] is reported below)
        sc["name"] = name_with_overrides(str(sc.get("name", CHANNEL_DEFAULTS["scene"]["name"])), args.set)
    if getattr(args, "trajectory", None):
        cfg.setdefault("run", {})["trajectory"] = args.trajectory
    try:
        rcfg = resolve_channel(cfg, args.strict)
    except ConfigError as e:
        err(e)
        return 2
    apply_cores(args, rcfg["channel"]["N_resolved"])
    from jaxdem.studies.sorter import run_sorter

    if args.no_progress:
        cfg.setdefault("run", {})["progress"] = False
    name = rcfg["scene"]["name"]
    out_dir = Path(args.out) if args.out else Path("runs") / dir_name(name)
    try:
        if args.from_dir is not None:
            fd = Path(args.from_dir)
            if not fd.is_dir():
                raise ConfigError(f"--from {fd}: not a folder; give the --out folder of a finished channel run "
                                  "(it holds state.npz)")
            if fd.resolve() == out_dir.resolve():
                raise ConfigError(f"--from and --out both name {fd}: the new run would replace the state it starts "
                                  "from; give another --out")
        output_dir(out_dir, resume=args.resume, overwrite=args.overwrite, start_from=args.from_dir is not None)
    except ConfigError as e:
        err(e)
        return 2
    again = f"jaxdem run {src} --out {out_dir}" + "".join(f" --set {s}" for s in args.set) + " --resume"
    code = guarded(lambda: run_sorter(cfg, out_dir, resume=args.resume, from_dir=args.from_dir,
                                      from_any_scene=args.from_any_scene,
                                      log=lambda m: print(f"jaxdem: {m}", file=sys.stderr)), out_dir, again,
                   from_dir=None if args.resume else args.from_dir)
    if code:
        return code
    from jaxdem.studies.sorter_outputs import closing_line

    print(closing_line(name, out_dir))
    return 0


def _energy(scene, state):
    try:
        from jaxdem.engine.energy import energy

        return {k: float(v) for k, v in energy(scene.spec, scene.params, state).items()}
    except Exception as e:  # never lose a summary over an energy evaluation
        return {"error": str(e)}


def cmd_run(args) -> int:
    from jaxdem.engine.run import SimulationError
    from jaxdem.engine.timestep import TimeStepError
    from jaxdem.scene import ConfigError
    from jaxdem.scene.reader import dir_name, name_with_overrides

    t_start = time.perf_counter()
    try:
        cfg, src = read_file(args)
        stripped = "sweep" in cfg  # with --base: the scene without its [sweep] is run (as a dict, named below)
        if "sweep" in cfg and not args.base:
            raise ConfigError(f"{src} is a sweep file (it has a [sweep] section): run it with `jaxdem sweep {src}`; "
                              f"`jaxdem run {src} --base` runs its base scene alone")
        if "sweep" in cfg:
            print("jaxdem: --base: running the base scene; the [sweep] section is left to `jaxdem sweep`", file=sys.stderr)
            cfg = {k: v for k, v in cfg.items() if k != "sweep"}
        elif "critical" in cfg:
            print(f"jaxdem: note: the [critical] section is read by `jaxdem critical {src}`; run runs the scene",
                  file=sys.stderr)
        if "channel" in cfg:
            return run_channel(args, cfg, src)
        if args.resume or args.from_dir or args.from_any_scene:
            raise ConfigError("--resume and --from are for channel scene files (with [channel]); "
                              "a general scene runs in one go")
        if getattr(args, "trajectory", None):
            raise ConfigError("--trajectory is for channel scene files (with [channel]); a general scene writes "
                              "its records to output.trajectory (.npz, jaxdem.output.io.load_trajectory)")
        sc = cfg.get("scene")
        base = sc.get("name", Path(src).stem) if isinstance(sc, dict) else Path(src).stem
        named = name_with_overrides(str(base), args.set)
        extra = [f"scene.name={json.dumps(named)}"] if named != base else []
        if stripped and isinstance(cfg.setdefault("scene", {}), dict):
            cfg["scene"]["name"] = named
        scene = load_general(cfg if stripped else src, [] if stripped else list(args.set) + extra, args.strict)
    except (ConfigError, TimeStepError) as e:
        err(e)
        return 2
    import jax
    import numpy as np

    from jaxdem.engine.kernels.build import kernel_parts
    from jaxdem.output.io import save_trajectory, to_json

    out_dir = Path(args.out) if args.out else Path("runs") / dir_name(scene.name)
    try:
        output_dir(out_dir, overwrite=args.overwrite)
    except ConfigError as e:
        err(e)
        return 2
    t_load = time.perf_counter() - t_start

    chunks = []
    last = {"state": scene.state, "steps": 0}
    prog = Progress(scene.n_steps, desc=scene.name, enabled=not args.no_progress)

    first_chunk = {}

    def callback(state, recs, steps_done):
        if not chunks:
            first_chunk.update(time=time.perf_counter() - t0, steps=steps_done)
        chunks.append(recs)
        last["state"], last["steps"] = state, steps_done
        prog.update(steps_done)

    status, error, code = "completed", None, 0
    t0 = time.perf_counter()
    final = scene.state
    try:
        final, _ = scene.run(callback=callback)
    except SimulationError as e:
        status, error, code = "failed", str(e), 1
        final = e.state if e.state is not None else last["state"]
    except TimeStepError as e:
        prog.close()
        err(e)
        return 2
    except KeyboardInterrupt:
        status, error, code = "interrupted", "interrupted by the user (Ctrl-C)", 130
        final = last["state"]
    wall = time.perf_counter() - t0
    prog.close()

    steps_done = int(last["steps"])
    records = {}
    if chunks:
        records = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=0), *chunks)

    outputs = {"summary": str(out_dir / "summary.json")}
    traj_name = scene.outputs.get("trajectory")
    meta = {
        "scene": scene.name, "source": src, "status": status, "dt": scene.dt, "n_steps": scene.n_steps,
        "steps_done": steps_done, "record_every": scene.record_every, "time_unit_s": scene.time_unit_s,
        "n_particles": scene.n, "config": scene.config, "versions": versions(),
    }
    if traj_name:
        st0 = scene.state
        traj = save_trajectory(
            out_dir / traj_name, records, metadata=meta,
            static={"radius": np.asarray(st0.radius), "mass": np.asarray(st0.mass), "material": np.asarray(st0.material)},
        )
        outputs["trajectory"] = str(traj)

    summary = {
        "status": status,
        "error": error,
        "scene": scene.name,
        "source": src,
        "n_particles": scene.n,
        "n_steps": scene.n_steps,
        "steps_done": steps_done,
        "dt": scene.dt,
        "simulated_time": steps_done * scene.dt,
        "simulated_time_s": steps_done * scene.dt * scene.time_unit_s,
        "wall_time_s": wall,
        "load_time_s": t_load,
        "particle_steps_per_s": scene.n * steps_done / wall if wall > 0 else None,
        "steps_per_s": steps_done / wall if wall > 0 else None,
        "first_chunk_s": first_chunk.get("time"),
        "particle_steps_per_s_after_first_chunk": (
            scene.n * (steps_done - first_chunk["steps"]) / (wall - first_chunk["time"])
            if first_chunk and steps_done > first_chunk["steps"] and wall > first_chunk["time"] else None
        ),
        "n_records": int(len(records.get("t", ()))),
        "final_energy": _energy(scene, final),
        "device": str(jax.devices()[0]),
        "kernel": scene.spec.kernel,
        "kernel_parts": kernel_parts(scene.spec),
        "versions": versions(),
        "warnings": scene.warnings,
        "outputs": outputs,
        "config": scene.config,
    }
    with open(out_dir / "summary.json", "w") as f:
        f.write(to_json(summary, indent=2))

    if error:
        err(error)
    where = ", ".join(outputs.values())
    line = (f"jaxdem: {status}: {scene.name}, {steps_done}/{scene.n_steps} steps (t = {steps_done * scene.dt:g}) in "
            f"{wall:.2f} s; outputs in {out_dir}/ ({where})")
    print(line, file=sys.stderr if code else sys.stdout)
    from jaxdem.output import runlog

    runlog.write(out_dir, [f"jaxdem: warning: {w}" for w in scene.warnings] + [f"jaxdem: error: {error}"] * bool(error)
                 + [line], what=f"run of {scene.name} in {out_dir}/")
    return code
