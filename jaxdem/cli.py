"""The ``jaxdem`` command line.

    jaxdem run [CONFIG] [--out DIR] [--set KEY=VALUE ...] [--no-progress] [--strict]
    jaxdem validate CONFIG [--set KEY=VALUE ...] [--strict]
    jaxdem keys

``run`` without CONFIG runs the default validation scene (a grain dropped on a base,
``configs/validation/drop_elastic.toml``).  A scene file with a ``[channel]`` section
(the vibrated micro-sorter and its channels) is handed to :mod:`jaxdem.sorter`.  Exit codes: 0 success, 1 the simulation
stopped (runtime guard), 2 invalid scene / time step, 130 interrupted (Ctrl-C); on 1
and 130 what was recorded so far is written.

Nothing heavy is imported at module level: jax and the engine are imported inside the
commands, jax-md only when a cell-list scene runs, so ``jaxdem --help`` is fast.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

DEFAULT_CONFIG_NAME = "drop_elastic.toml"

#: Copy of configs/validation/drop_elastic.toml, used when the repository's configs
#: directory is not next to the package (a non-editable install).  A test keeps the
#: two identical.
DEFAULT_CONFIG_TOML = """\
# A single grain dropped onto a flat base: Hertz contact, no dissipation, no friction.
# Energy is conserved and the grain bounces back to its release height.
[scene]
name = "drop_elastic"
dt = 2e-4
duration = 6.0
domain_lo = [-2.0, -2.0, 0.0]
domain_hi = [2.0, 2.0, 4.0]

[contact]
normal = "hertz"
damping = "none"
tangential = "none"
hertz_k = 1e5

[gravity]
g = [0.0, 0.0, -1.0]

[[walls]]
kind = "plane"
name = "base"
origin = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]

[particles]
pos = [[0.0, 0.0, 3.0]]
radius = 0.5

[output]
trajectory = "traj.npz"
interval = 0.01
observables = ["t", "pos", "vel", "energy"]

[guard]
impact_velocity = 2.3
"""


def repo_configs_dir() -> Path:
    """configs/validation next to the package (editable install / source checkout)."""
    return Path(__file__).resolve().parents[1] / "configs" / "validation"


def default_config():
    """Path of the default scene, or the embedded TOML text if the file is absent."""
    p = repo_configs_dir() / DEFAULT_CONFIG_NAME
    return p if p.is_file() else None


# ----------------------------------------------------------------------------------
# progress
# ----------------------------------------------------------------------------------


def _fmt_time(s):
    if s is None or s != s or s == float("inf"):
        return "?"
    s = int(round(s))
    h, r = divmod(s, 3600)
    m, s = divmod(r, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


class Progress:
    """A text progress bar on a stream (stderr), updated once per chunk.

    On a terminal it redraws one line; elsewhere it prints a line about every 10%.
    The ETA is measured from the end of the first chunk (which includes compiling)."""

    def __init__(self, total, stream=None, width=30, enabled=True):
        self.total = max(int(total), 1)
        self.stream = stream or sys.stderr
        self.width = width
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.first = None  # (time, steps) at the end of the first chunk
        self.last_decile = -1
        self.done = 0

    def line(self, done):
        now = time.perf_counter()
        frac = min(done / self.total, 1.0)
        if self.first is None:
            self.first = (now, done)
            eta = None
        else:
            t1, d1 = self.first
            rate = (done - d1) / max(now - t1, 1e-9)
            eta = (self.total - done) / rate if rate > 0 else None
        if done >= self.total:
            eta = 0.0
        n = int(round(frac * self.width))
        bar = "#" * n + "-" * (self.width - n)
        return f"[{bar}] {100 * frac:5.1f}% {done}/{self.total} steps  elapsed {_fmt_time(now - self.t0)}  ETA {_fmt_time(eta)}"

    def update(self, done):
        self.done = done
        if not self.enabled:
            return
        text = self.line(done)
        if self.tty:
            self.stream.write("\r" + text)
            if done >= self.total:
                self.stream.write("\n")
        else:
            dec = int(10 * done / self.total)
            if dec > self.last_decile or done >= self.total:
                self.last_decile = dec
                self.stream.write(text + "\n")
        self.stream.flush()

    def close(self):
        if self.enabled and self.tty and self.done < self.total:
            self.stream.write("\n")
            self.stream.flush()


# ----------------------------------------------------------------------------------
# commands
# ----------------------------------------------------------------------------------


def _versions():
    from importlib import metadata

    out = {}
    for name, dist in (("jaxdem", "jaxdem"), ("jax", "jax"), ("jaxlib", "jaxlib"), ("jax_md", "jax-md"), ("numpy", "numpy")):
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = None
    out["python"] = sys.version.split()[0]
    return out


def _err(msg):
    print(f"jaxdem: error: {msg}", file=sys.stderr)


def _load(args, strict_dt=True):
    """Load the scene named on the command line (or the default one)."""
    import warnings

    from .config import ConfigWarning, load_scene

    cfg = args.config
    if cfg is None:
        p = default_config()
        if p is not None:
            cfg = str(p)
        else:
            import tomllib

            src = tomllib.loads(DEFAULT_CONFIG_TOML)
            print("jaxdem: no CONFIG given: running the built-in default scene (drop_elastic)", file=sys.stderr)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConfigWarning)
                return load_scene(src, overrides=args.set, strict=args.strict), "<built-in drop_elastic>"
        print(f"jaxdem: no CONFIG given: running the default scene {cfg}", file=sys.stderr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConfigWarning)  # printed below instead
        scene = load_scene(cfg, overrides=args.set, strict=args.strict)
    for w in scene.warnings:
        print(f"jaxdem: warning: {w}", file=sys.stderr)
    return scene, cfg


# ----------------------------------------------------------------------------------
# channel (micro-sorter) scene files: a top-level [channel] section hands the file to
# jaxdem.sorter, which has its own sections ([channel], [scene], [contact], [run])
# ----------------------------------------------------------------------------------


def _channel_config(args):
    """The parsed file if it is a channel scene file (has [channel]), else None."""
    if args.config is None:
        return None
    from .config import apply_overrides, read_toml

    cfg = read_toml(args.config)
    if "channel" not in cfg:
        return None
    return apply_overrides(cfg, args.set)


def _sorter():
    from .config import ConfigError

    try:
        from . import sorter
    except ImportError as err:
        raise ConfigError(f"this file has a [channel] section but jaxdem.sorter is not available ({err})") from None
    return sorter


def _validate_channel(args, cfg) -> int:
    import numpy as np

    from .run import TimeStepError, check_dt

    sorter = _sorter()
    try:
        rcfg = sorter.resolve(cfg)
        spec, params, channel, N, nu = sorter.build(rcfg)
        from . import make_state

        msg = "dt check off (run.check_dt = false)"
        if rcfg["run"].get("check_dt", True):
            st = make_state(spec, np.zeros((N, 3)))  # the check needs masses and radii, not positions
            tc, steps = check_dt(spec, params, st)
            msg = f"t_c = {tc:.4g}: {steps:.1f} steps per contact"
    except (sorter.ConfigError, TimeStepError, ValueError) as err:
        _err(err)
        return 2
    print(f"{args.config}: OK (channel scene file, run by jaxdem.sorter)\n"
          f"  channel      {channel.name}: N = {N}, H = {channel.H:.4g}, U = {channel.U:.4g}, L = {channel.L:.4g}, "
          f"nu = {nu:.4g}, {len(spec.walls)} wall(s)\n  contact      {msg}")
    return 0


def _run_channel(args, cfg) -> int:
    from .run import SimulationError, TimeStepError

    _cores(args, cfg.get("channel", {}).get("N"))
    sorter = _sorter()
    if args.no_progress:
        cfg.setdefault("run", {})["progress"] = False
    name = cfg.get("scene", {}).get("name") or Path(args.config).stem
    out_dir = Path(args.out) if args.out else Path("runs") / str(name)
    try:
        sorter.run_sorter(cfg, out_dir)
    except (sorter.ConfigError, TimeStepError) as err:
        _err(err)
        return 2
    except SimulationError as err:
        _err(err)
        print(f"jaxdem: failed; partial outputs in {out_dir}/", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        _err("interrupted by the user (Ctrl-C)")
        print(f"jaxdem: interrupted; partial outputs in {out_dir}/", file=sys.stderr)
        return 130
    print(f"jaxdem: completed: {name}; outputs in {out_dir}/")
    return 0


def cmd_validate(args) -> int:
    from .config import ConfigError
    from .run import TimeStepError

    try:
        ch = _channel_config(args)
        if ch is not None:
            return _validate_channel(args, ch)
        scene, src = _load(args)
    except (ConfigError, TimeStepError) as err:
        _err(err)
        return 2
    spec = scene.spec
    tc, v = scene.contact_time()
    g = scene.config["guard"]
    lines = [
        f"{src}: OK",
        f"  scene        {scene.name}: {spec.n} grain(s), {len(spec.walls)} wall(s), {spec.n_materials} material(s), {spec.dtype}",
        f"  laws         normal={spec.normal} damping={spec.damping} tangential={spec.tangential}",
        f"  neighbours   {spec.resolved_neighbor}",
        f"  time         dt = {scene.dt:g}, {scene.n_steps} steps, duration {scene.duration:g} "
        f"({scene.duration * scene.time_unit_s:.4g} s at {scene.time_unit_s:g} s per time unit)",
        f"  contact      t_c = {tc:.4g} at v = {v:.3g}: {tc / scene.dt:.1f} steps per contact"
        + ("" if g["check_dt"] else " (dt check off: guard.check_dt = false)"),
        f"  output       every {scene.record_every} steps ({scene.n_steps // scene.record_every} records) "
        f"of {', '.join(scene.observables)}; trajectory: {scene.outputs['trajectory'] or 'none'}",
    ]
    print("\n".join(lines))
    return 0


def _energy(scene, state):
    try:
        from . import step as stp

        return {k: float(v) for k, v in stp.energy(scene.spec, scene.params, state).items()}
    except Exception as err:  # never lose a summary over an energy evaluation
        return {"error": str(err)}


def cmd_run(args) -> int:
    from .config import ConfigError
    from .run import SimulationError, TimeStepError

    t_start = time.perf_counter()
    try:
        ch = _channel_config(args)
        if ch is not None:
            return _run_channel(args, ch)
        scene, src = _load(args)
    except (ConfigError, TimeStepError) as err:
        _err(err)
        return 2
    import jax
    import numpy as np

    from .io import save_trajectory, to_json

    out_dir = Path(args.out) if args.out else Path("runs") / scene.name
    out_dir.mkdir(parents=True, exist_ok=True)
    t_load = time.perf_counter() - t_start

    chunks = []
    last = {"state": scene.state, "steps": 0}
    prog = Progress(scene.n_steps, enabled=not args.no_progress)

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
    except SimulationError as err:
        status, error, code = "failed", str(err), 1
        final = err.state if err.state is not None else last["state"]
    except TimeStepError as err:
        prog.close()
        _err(err)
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
        "n_particles": scene.n, "config": scene.config, "versions": _versions(),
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
        "versions": _versions(),
        "warnings": scene.warnings,
        "outputs": outputs,
        "config": scene.config,
    }
    with open(out_dir / "summary.json", "w") as f:
        f.write(to_json(summary, indent=2))

    if error:
        _err(error)
    where = ", ".join(outputs.values())
    print(
        f"jaxdem: {status}: {scene.name}, {steps_done}/{scene.n_steps} steps (t = {steps_done * scene.dt:g}) in "
        f"{wall:.2f} s; outputs in {out_dir}/ ({where})",
        file=sys.stderr if code else sys.stdout,
    )
    return code


def cmd_keys(args) -> int:
    from .config import key_reference

    print(key_reference())
    return 0


# ----------------------------------------------------------------------------------
# parser
# ----------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="jaxdem",
        description="jaxdem: a JAX discrete element (DEM) simulator for granular matter.",
        epilog="Scene file keys: configs/README.md (or `jaxdem keys`).  Example: jaxdem run configs/validation/drop_damped.toml --out runs/drop",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def common(q):
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a key before validation, e.g. --set scene.dt=1e-4 --set walls.0.origin=[0,0,1] (repeatable; VALUE is TOML)")
        q.add_argument("--strict", action="store_true", help="treat warnings (keys with no effect) as errors")

    r = sub.add_parser("run", help="run a scene file", description="Load a scene file, run it, write DIR/summary.json and the trajectory.")
    r.add_argument("config", nargs="?", default=None, metavar="CONFIG",
                   help=f"scene file (.toml); default: configs/validation/{DEFAULT_CONFIG_NAME}")
    r.add_argument("--out", "-o", default=None, metavar="DIR", help="output directory (default: runs/<scene name>)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    r.add_argument("--cores", type=_cores_arg, default="auto", metavar="auto|all|K",
                   help="CPU cores to run on (default auto: one for a channel scene of fewer than 5000 grains, "
                   "which runs faster on one core than on two; all otherwise)")
    common(r)
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("validate", help="check a scene file without running it",
                       description="Parse and check a scene file, including the time-step check.")
    v.add_argument("config", metavar="CONFIG", help="scene file (.toml)")
    common(v)
    v.set_defaults(func=cmd_validate)

    k = sub.add_parser("keys", help="print the reference of every scene-file key")
    k.set_defaults(func=cmd_keys)

    w = sub.add_parser("sweep", help="run a parameter study as one vectorised computation",
                       description="Run every point of a sweep file's [sweep] grid as one jitted, vmapped computation "
                       "(grouped by static shape), sharded over all devices; writes DIR/sweep.csv, sweep.json and figures.")
    w.add_argument("config", metavar="CONFIG", help="sweep file (.toml): a channel scene file plus a [sweep] section")
    w.add_argument("--out", "-o", default=None, metavar="DIR", help="output directory (default: runs/<file name>)")
    w.add_argument("--resume", action="store_true", help="carry on from DIR/checkpoint.npz after a kill")
    w.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    w.add_argument("--cores", type=_cores_arg, default="all", metavar="all|K",
                   help="CPU cores to run on (default all; 1 runs a small batch faster on some CPUs)")
    w.add_argument("--workers", type=_workers_arg, default=None, metavar="K",
                   help="split the grid over K processes, one CPU core each, every point run alone (on a CPU, "
                   "the fast way to use several cores below a few thousand grains); the results do not depend on K")
    w.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key, e.g. --set scene.duration=100 --set sweep.frequency_hz=[2,5]")
    w.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args) -> int:
    from .config import ConfigError, apply_overrides, read_toml
    from .run import SimulationError, TimeStepError

    try:
        from . import sorter, sweep

        cfg = apply_overrides(read_toml(args.config), args.set)
    except (ConfigError, OSError) as err:
        _err(err)
        return 2
    out_dir = Path(args.out) if args.out else Path("runs") / Path(args.config).stem
    workers = getattr(args, "workers", None)
    if workers is not None and args.cores != "all":
        _err("--cores and --workers do not combine: each worker runs on one core of its own; drop --cores")
        return 2
    if args.cores != "all":
        _cores(args, None)
    if workers is None and args.cores == "all":
        _sweep_hint(cfg)
    resume_cmd = f"jaxdem sweep {args.config} --out {out_dir}" + (f" --workers {workers}" if workers else "") + " --resume"
    try:
        if workers is not None:
            rows = sweep.run_workers(cfg, out_dir, workers, resume=args.resume, progress=not args.no_progress)
        else:
            rows = sweep.run_sweep(cfg, out_dir, resume=args.resume, progress=not args.no_progress)
    except (sweep.SweepError, sorter.ConfigError, TimeStepError, ConfigError) as err:
        _err(err)
        return 2
    except sweep.WorkerError as err:
        _err(err)
        if err.returncode != 2:
            print(f"jaxdem: `{resume_cmd}` carries on", file=sys.stderr)
        return err.returncode
    except SimulationError as err:
        _err(err)
        print(f"jaxdem: failed; rerun with --resume to carry on from the last checkpoint in {out_dir}/", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        _err("interrupted by the user (Ctrl-C)")
        print(f"jaxdem: interrupted; `{resume_cmd}` carries on", file=sys.stderr)
        return 130
    print(f"jaxdem: sweep completed: {len(rows)} points; outputs in {out_dir}/")
    return 0


def _cores(args, n_grains):
    """Apply --cores before the jax backend starts: a number, 'all', or 'auto' (one core
    for a scene of fewer than jaxdem._xla.SMALL_SCENE grains on a CPU-only machine)."""
    from . import _xla

    c = getattr(args, "cores", "auto")
    if c == "all":
        return
    if c == "auto":
        if isinstance(n_grains, int) and not isinstance(n_grains, bool):
            _xla.auto_cores(n_grains)
        return
    _xla.use_cores(int(c))


def _sweep_hint(cfg):
    """On a CPU-only machine with several cores, a sweep of small scenes runs faster as one
    process per core (``--workers``) than as one vmapped batch: say so."""
    from . import _xla, sweep

    try:
        _, _, pts, cfgs = sweep._checked_points(cfg)
        ns = [c["channel"].get("N") for c in cfgs]
    except Exception:  # the run reports it
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if len(pts) < 2 or cores < 2 or None in ns or max(ns) >= _xla.SMALL_SCENE or _xla._has_accelerator_plugin():
        return
    print(f"jaxdem: note: on this CPU a sweep of scenes under {_xla.SMALL_SCENE} grains runs faster as one process "
          f"per core: add --workers {min(cores, len(pts))} (see the README, Sweeps)", file=sys.stderr)


def _count_arg(value, option, words=()):
    """A whole number >= 1 (or one of ``words``) for ``option``, else a usage error naming it."""
    if value in words:
        return value
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{option} must be {''.join(w + ', ' for w in words[:-1])}"
                                         f"{words[-1] + ' or ' if words else ''}a whole number >= 1, got {value!r}")
    return n


def _workers_arg(value):
    return _count_arg(value, "--workers")


def _cores_arg(value):
    v = _count_arg(value, "--cores", ("auto", "all"))
    return v if isinstance(v, str) else str(v)


def _use_compile_cache():
    """Keep XLA's compiled programs between runs, in JAXDEM_CACHE_DIR/xla (default
    ~/.cache/jaxdem/xla): a rerun of a scene of the same shapes loads its chunk instead
    of compiling it again (seconds per function).  A JAX_COMPILATION_CACHE_DIR set by
    the user wins; JAXDEM_COMPILE_CACHE=0 turns it off."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.environ.get("JAXDEM_COMPILE_CACHE", "1") == "0":
        return
    import jax

    from .sorter import cache_dir

    if jax.config.jax_compilation_cache_dir:
        return
    jax.config.update("jax_compilation_cache_dir", str(cache_dir() / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    _use_compile_cache()
    try:
        return args.func(args)
    except KeyboardInterrupt:
        _err("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
