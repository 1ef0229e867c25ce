"""What every command shares: errors, the default scene, cores, the compile cache,
versions, and reading a scene file with its warnings."""

from __future__ import annotations

import argparse
import os
import sys
from importlib import resources
from pathlib import Path

DEFAULT_CONFIG_NAME = "drop_elastic.toml"


def err(msg):
    print(f"jaxdem: error: {msg}", file=sys.stderr)


def warn(msg):
    from jaxdem.output import runlog

    print(f"jaxdem: warning: {msg}", file=sys.stderr)
    runlog.shown(msg)  # the run's log keeps it without showing it again


def default_config() -> Path:
    """The default scene (a grain dropped on a base), shipped with the package;
    ``configs/validation/drop_elastic.toml`` is a link to it."""
    return Path(str(resources.files("jaxdem") / "data" / DEFAULT_CONFIG_NAME))


def read_scene(path) -> dict:
    """The parsed TOML of a scene file, or a ConfigError that names the path and the fix
    (a folder, a binary file, a file that cannot be read, invalid TOML)."""
    from jaxdem.scene import ConfigError, read_toml

    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{p} is a folder, not a scene file: give a .toml file (e.g. configs/baseline.toml)")
    if not p.exists():
        raise ConfigError(f"scene file not found: {p}: check the path (`jaxdem run` with no CONFIG runs the default scene)")
    try:
        return read_toml(p)
    except UnicodeDecodeError:
        raise ConfigError(f"{p} is not a text file (not UTF-8; binary?): give a scene file in TOML (.toml)") from None
    except PermissionError:
        raise ConfigError(f"{p} cannot be read (permission denied): make it readable (chmod u+r) or copy it") from None
    except OSError as e:
        raise ConfigError(f"{p} cannot be read ({e.strerror or e}): give a readable scene file (.toml)") from None


def read_file(args):
    """(parsed TOML with the --set overrides applied, its path); the default scene when
    CONFIG is not given."""
    from jaxdem.scene import apply_overrides

    path = args.config
    if path is None:
        path = str(default_config())
        print(f"jaxdem: no CONFIG given: running the default scene {DEFAULT_CONFIG_NAME} (a grain dropped on a base)",
              file=sys.stderr)
    return apply_overrides(read_scene(path), args.set), path


#: files that mark a folder as holding the outputs of a run, a sweep or a search
RUN_FILES = ("summary.json", "checkpoint.npz", "flow.csv", "state.npz", "traj.npz", "sweep.csv", "sweep.json",
             "critical.json", "critical_state.json", "walkers.npz", "workers/plan.json", "design.json",
             "design_state.json")
#: what a run carries on from (--resume, --from): removed by --overwrite, so that no stale one is taken up later
CARRY_FILES = ("checkpoint.npz", "checkpoint.json", "state.npz", "critical_state.json", "design_state.json", "walkers.npz")


def output_dir(out_dir, *, resume=False, overwrite=False, start_from=False, checkpoints=("checkpoint.npz",)):
    """Check the output folder before anything is computed, and make it; a ConfigError
    names the path and the fix.  A folder that holds a run (:data:`RUN_FILES`) is
    refused unless ``resume`` (then it must hold one of ``checkpoints``) or ``overwrite``
    (then what a later run could carry on from, :data:`CARRY_FILES`, is removed first).
    ``start_from`` (``--from``: a new run asked for explicitly, from another run's state)
    may replace a run there too (its files are replaced as the new run writes its own)."""
    from jaxdem.scene import ConfigError

    out = Path(out_dir)
    if resume and overwrite:
        raise ConfigError("--resume carries on the run in --out, --overwrite replaces it: give one of them")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder: give a folder for the outputs (--out DIR)")
    held = [f for f in RUN_FILES if (out / f).exists()] if out.is_dir() else []
    if resume and not any((out / c).exists() for c in checkpoints):
        done = (f", which holds {', '.join(held)} (a run that completed, or stopped before its first checkpoint): add "
                "--overwrite instead of --resume to run it again, or give another --out") if held else \
            "; drop --resume to start afresh"
        raise ConfigError(f"--resume: no checkpoint ({' or '.join(checkpoints)}) in {out}/{done}")
    replace = overwrite or (start_from and not resume)
    if held and not resume and not replace:
        raise ConfigError(f"--out {out} already holds a run ({', '.join(held)}): add --overwrite to replace it, "
                          "--resume to carry on an interrupted one, or give another --out")
    if held and start_from and not overwrite:
        warn(f"--from into --out {out}, which holds a run ({', '.join(held)}): that run is replaced")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".jaxdem-write-test.{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"--out {out}: cannot write there ({e.strerror or e}): give a folder you can write "
                          "(--out DIR)") from None
    if overwrite and held:  # a --from start leaves them: its own checkpoint replaces them after its first chunk
        for f in CARRY_FILES:
            (out / f).unlink(missing_ok=True)
    return out


def study_output(args, command, checkpoints):
    """(output folder, the command line that carries on) of a study command (``jaxdem
    critical``, ``jaxdem design``): ``--out`` or ``runs/<file name>_<command>``, checked by
    :func:`output_dir`; raises ConfigError."""
    out = Path(args.out) if args.out else Path("runs") / (Path(args.config).stem + f"_{command}")
    output_dir(out, resume=args.resume, overwrite=args.overwrite, checkpoints=checkpoints)
    again = f"jaxdem {command} {args.config} --out {out}" + "".join(f" --set {s}" for s in args.set) + " --resume"
    return out, again


def resolve_channel(cfg, strict):
    """Resolve a channel scene file; its warnings are printed (errors with --strict)."""
    import warnings

    from jaxdem.scene import ConfigWarning, resolve_channel

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConfigWarning)  # printed below instead
        rcfg = resolve_channel(cfg, strict=strict)
    for w in rcfg["warnings"]:
        warn(w)
    return rcfg


def load_general(path, overrides, strict):
    """Load a general scene file; its warnings are printed."""
    import warnings

    from jaxdem.scene import ConfigWarning, load_scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConfigWarning)  # printed below instead
        scene = load_scene(path, overrides=overrides, strict=strict)
    for w in scene.warnings:
        warn(w)
    return scene


def apply_cores(args, n_grains):
    """Apply --cores before the jax backend starts: a number, 'all', or 'auto' (one core
    for a scene of fewer than jaxdem.engine.backend.SMALL_SCENE grains on a CPU-only machine)."""
    from jaxdem.engine import backend

    c = getattr(args, "cores", "auto")
    if c == "all":
        return
    if c == "auto":
        if isinstance(n_grains, int) and not isinstance(n_grains, bool):
            backend.auto_cores(n_grains)
        return
    backend.use_cores(int(c))


def count_arg(value, option, words=()):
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


def workers_arg(value):
    return count_arg(value, "--workers")


def cores_arg(value):
    v = count_arg(value, "--cores", ("auto", "all"))
    return v if isinstance(v, str) else str(v)


def guarded(job, out_dir, again, from_dir=None, checkpoints=("checkpoint.npz",)) -> int:
    """Run ``job()`` and turn what it raises into the exit code: 2 invalid input, 1 the
    simulation stopped, 130 Ctrl-C; the message says where the partial outputs are and
    the command (``again``) that carries on, when there is a checkpoint to carry on from.
    A run started ``--from`` another run's state that stops is not sent to --resume: the
    same start would stop again."""
    from jaxdem.engine.run import SimulationError
    from jaxdem.engine.timestep import TimeStepError
    from jaxdem.scene import ConfigError

    try:
        job()
    except (ConfigError, TimeStepError) as e:
        err(e)
        return 2
    except SimulationError as e:
        err(e)
        if from_dir is not None:
            print(f"jaxdem: failed; partial outputs in {out_dir}/; it started from the final state of {from_dir} "
                  "(--from), which may not suit this scene: drop --from to pour it afresh, or start from a run closer "
                  "to it", file=sys.stderr)
        elif any((Path(out_dir) / c).exists() for c in checkpoints):
            print(f"jaxdem: failed; partial outputs in {out_dir}/; `{again}` carries on from the last checkpoint",
                  file=sys.stderr)
        else:
            print(f"jaxdem: failed before its first checkpoint; partial outputs in {out_dir}/ (add --overwrite to run "
                  "there again)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        err("interrupted by the user (Ctrl-C)")
        if any((Path(out_dir) / c).exists() for c in checkpoints):
            print(f"jaxdem: interrupted; partial outputs in {out_dir}/; `{again}` carries on", file=sys.stderr)
        else:
            print(f"jaxdem: interrupted before the first checkpoint; partial outputs in {out_dir}/ (add --overwrite to "
                  "start there again)", file=sys.stderr)
        return 130
    return 0
