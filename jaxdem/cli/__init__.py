"""The ``jaxdem`` command line: a thin layer over the library.

    jaxdem run [CONFIG] [--out DIR] [--set KEY=VALUE ...] [--resume | --overwrite] [--from DIR [--from-any-scene]]
               [--base] [--trajectory xyz|vtk] [--no-progress] [--strict]
    jaxdem validate CONFIG [--set KEY=VALUE ...] [--strict]
    jaxdem sweep CONFIG [--out DIR] [--workers K] [--resume | --overwrite]
    jaxdem critical CONFIG [--out DIR] [--tol HZ] [--strategy adaptive|grid] [--resume | --overwrite]
    jaxdem design CONFIG [--out DIR] [--resume | --overwrite]
    jaxdem keys
    jaxdem animate DIR [--format auto|mp4|gif] [--color speed|species]
    jaxdem verify [--out DIR] [--cases A,B]

``run`` without CONFIG runs the default validation scene (a grain dropped on a base,
``jaxdem/data/drop_elastic.toml``).  A scene file with a ``[channel]`` section (the
vibrated micro-sorter and its channels) is run by :mod:`jaxdem.studies.sorter`.  A sweep file
(with ``[sweep]``) is refused by ``run``, which names ``jaxdem sweep``; ``run --base`` runs its
base scene alone.  An output folder that already holds a run (summary.json, checkpoint.npz,
flow.csv, state.npz, sweep.csv, critical.json ...) is refused unless ``--resume`` (carry on
from its checkpoint), ``--overwrite`` (replace it) or ``--from`` (a new run, asked for
explicitly, from another run's state: it replaces the one there, with a warning) is given.

Exit codes: 0 success; 1 the simulation stopped (runtime guard); 2 a mistake in the input
(the scene file, its keys, the time step, a path that cannot be read or written, an occupied
output folder, a --resume or --from that cannot work), said in one line that names the field
or the path and the fix; 3 a bug in jaxdem (an unexpected exception: its traceback, then a
line asking for a report); 130 interrupted (Ctrl-C).  On 1 and 130 what was recorded so far
is written.

Nothing heavy is imported at module level: jax and the engine are imported inside the
commands, jax-md only when a cell-list scene runs, so ``jaxdem --help`` is fast.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version

from jaxdem.cli import critical as _critical
from jaxdem.cli import design as _design
from jaxdem.cli.common import DEFAULT_CONFIG_NAME, cores_arg, default_config, err, workers_arg
from jaxdem.cli.info import cmd_keys, cmd_validate
from jaxdem.cli.run import cmd_run
from jaxdem.cli.see import add_parsers as add_see_parsers
from jaxdem.cli.sweep import auto_workers, cmd_sweep
from jaxdem.engine.backend import setup_jax
from jaxdem.engine.cache import use_compile_cache


def version_line() -> str:
    """``jaxdem X (jax Y, jax-md Z)``, read from the installed distributions (nothing is imported)."""
    from jaxdem.version import __version__

    def dist(name):
        try:
            return _dist_version(name)
        except PackageNotFoundError:
            return "not installed"

    return f"jaxdem {__version__} (jax {dist('jax')}, jaxlib {dist('jaxlib')}, jax-md {dist('jax-md')})"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="jaxdem",
        description="jaxdem: a JAX discrete element (DEM) simulator for granular matter.",
        epilog="Scene file keys: configs/README.md (or `jaxdem keys`).  "
               "Example: jaxdem run configs/baseline.toml --out runs/baseline",
    )
    p.add_argument("--version", action="version", version=version_line(),
                   help="print jaxdem's version and those of jax and jax-md, and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def overrides(q):
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a key before validation, e.g. --set scene.dt=1e-4 --set channel.frequency_hz=8 "
                            "(repeatable; VALUE is TOML)")

    r = sub.add_parser("run", help="run a scene file",
                       description="Load a scene file, run it, write DIR/summary.json and its outputs.")
    r.add_argument("config", nargs="?", default=None, metavar="CONFIG",
                   help=f"scene file (.toml); default: the built-in {DEFAULT_CONFIG_NAME}")
    r.add_argument("--out", "-o", default=None, metavar="DIR", help="output directory (default: runs/<scene name>)")
    r.add_argument("--resume", action="store_true",
                   help="channel scenes: carry on from DIR/checkpoint.npz after a kill (same file and --set options); "
                   "the numbers are those of a run that was never stopped")
    r.add_argument("--from", dest="from_dir", default=None, metavar="DIR",
                   help="channel scenes: start from the final state of the run in DIR (its state.npz) instead of pouring, "
                   "e.g. one pour and many frequencies")
    r.add_argument("--from-any-scene", dest="from_any_scene", action="store_true",
                   help="with --from: start even though the state came from another scene with the same geometry "
                   "(another tilt, species or contact law; the drive may always differ, the chamber, N and grain sizes never), "
                   "or from a state.npz of an older jaxdem that records no scene")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the run already in DIR (without it, a DIR that holds a run is refused)")
    r.add_argument("--base", action="store_true",
                   help="run the base scene of a sweep file (without it, `run` on a file with [sweep] is refused and names "
                   "`jaxdem sweep`)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    r.add_argument("--cores", type=cores_arg, default="auto", metavar="auto|all|K",
                   help="CPU cores to run on (default auto: one for a channel scene of fewer than 5000 grains, "
                   "which runs faster on one core than on two; all otherwise)")
    r.add_argument("--strict", action="store_true", help="treat warnings (keys with no effect) as errors")
    r.add_argument("--trajectory", choices=("xyz", "vtk"), default=None, metavar="xyz|vtk",
                   help="channel scenes: write frames every run.trajectory_interval (default 1 time unit) as the run goes: "
                   "extended XYZ traj.xyz (OVITO, ASE) or VTK traj.pvd (ParaView), walls in walls.pvd; lab frame")
    overrides(r)
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("validate", help="check a scene file without running it",
                       description="Parse and check a scene file, including the time-step check.")
    v.add_argument("config", metavar="CONFIG", help="scene file (.toml)")
    v.add_argument("--strict", action="store_true", help="treat warnings (keys with no effect) as errors")
    overrides(v)
    v.set_defaults(func=cmd_validate)

    k = sub.add_parser("keys", help="print the reference of every scene-file key")
    k.set_defaults(func=cmd_keys)

    w = sub.add_parser("sweep", help="run a parameter study as one vectorised computation",
                       description="Run every point of a sweep file's [sweep] grid as one jitted, vmapped computation "
                       "(grouped by static shape), sharded over all devices; writes DIR/sweep.csv, sweep.json and figures.")
    w.add_argument("config", metavar="CONFIG", help="sweep file (.toml): a channel scene file plus a [sweep] section")
    w.add_argument("--out", "-o", default=None, metavar="DIR", help="output directory (default: runs/<file name>)")
    w.add_argument("--resume", action="store_true", help="carry on from DIR/checkpoint.npz after a kill")
    w.add_argument("--overwrite", action="store_true",
                   help="replace the sweep already in DIR (without it, a DIR that holds a run is refused)")
    w.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    w.add_argument("--cores", type=cores_arg, default="all", metavar="all|K",
                   help="CPU cores to run on (default all; 1 runs a small batch faster on some CPUs)")
    w.add_argument("--workers", type=workers_arg, default=None, metavar="K",
                   help="split the grid over K processes, one CPU core each, every point run alone (on a CPU, "
                   "the fast way to use several cores below a few thousand grains); the results do not depend on K. "
                   "Default: chosen by itself (workers on a CPU-only host with several cores and small scenes, else "
                   "one vmapped batch), and said on stderr")
    w.add_argument("--batch", action="store_true", help="one vmapped batch in this process, whatever the host")
    overrides(w)
    w.set_defaults(func=cmd_sweep)
    _critical.add_parser(sub, overrides)
    _design.add_parser(sub, overrides)
    add_see_parsers(sub)
    return p


BUG_LINE = "jaxdem: this is a bug in jaxdem; please report it with the command line and the file"


def main(argv=None) -> int:
    """The command line; returns the exit code (the module docstring).  A user's mistake
    ends in one line and exit 2; only an unexpected exception, a bug in jaxdem, shows a
    traceback, followed by :data:`BUG_LINE`, and exits 3."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        setup_jax()  # float64 and jaxdem's XLA:CPU flag, before the backend starts
        if not getattr(args, "command", None):
            parser.print_help()
            return 2
        use_compile_cache()
        return args.func(args)
    except KeyboardInterrupt:
        err("interrupted")
        return 130
    except Exception as e:
        from jaxdem.scene import ConfigError

        if isinstance(e, ConfigError):  # a user's mistake that a command did not catch itself
            err(e)
            return 2
        if isinstance(e, OSError) and e.filename is not None:  # a path the system refused (disk full, permissions)
            err(f"{e.filename}: {e.strerror or e}: check that the path exists and can be written, or give another one")
            return 2
        import traceback

        traceback.print_exc()
        print(f"{BUG_LINE} ({version_line()})", file=sys.stderr)
        return 3


def entry() -> None:
    """The ``jaxdem`` console script and ``python -m jaxdem``: :func:`main`, then the exit
    without the interpreter's teardown (:func:`jaxdem.engine.backend.exit_process`)."""
    from jaxdem.engine.backend import exit_process

    exit_process(main())


__all__ = ["BUG_LINE", "build_parser", "entry", "cmd_keys", "cmd_run", "cmd_sweep", "cmd_validate", "default_config", "main",
           "auto_workers"]
