"""What every command shares: errors, the default scene, cores, the compile cache,
versions, and reading a scene file with its warnings."""

from __future__ import annotations

import argparse
import sys
from importlib import resources
from pathlib import Path

DEFAULT_CONFIG_NAME = "drop_elastic.toml"


def err(msg):
    print(f"jaxdem: error: {msg}", file=sys.stderr)


def warn(msg):
    print(f"jaxdem: warning: {msg}", file=sys.stderr)


def default_config() -> Path:
    """The default scene (a grain dropped on a base), shipped with the package;
    ``configs/validation/drop_elastic.toml`` is a link to it."""
    return Path(str(resources.files("jaxdem") / "data" / DEFAULT_CONFIG_NAME))


def read_file(args):
    """(parsed TOML with the --set overrides applied, its path); the default scene when
    CONFIG is not given."""
    from jaxdem.scene import apply_overrides, read_toml

    path = args.config
    if path is None:
        path = str(default_config())
        print(f"jaxdem: no CONFIG given: running the default scene {DEFAULT_CONFIG_NAME} (a grain dropped on a base)",
              file=sys.stderr)
    return apply_overrides(read_toml(path), args.set), path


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


def guarded(job, out_dir, again) -> int:
    """Run ``job()`` and turn what it raises into the exit code: 2 invalid input, 1 the
    simulation stopped, 130 Ctrl-C; the message says where the partial outputs are and
    the command (``again``) that carries on."""
    from jaxdem.engine.run import SimulationError, TimeStepError
    from jaxdem.scene import ConfigError

    try:
        job()
    except (ConfigError, TimeStepError) as e:
        err(e)
        return 2
    except SimulationError as e:
        err(e)
        print(f"jaxdem: failed; partial outputs in {out_dir}/; `{again}` carries on from the last checkpoint", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        err("interrupted by the user (Ctrl-C)")
        print(f"jaxdem: interrupted; partial outputs in {out_dir}/; `{again}` carries on", file=sys.stderr)
        return 130
    return 0
