"""``jaxdem validate`` and the commands agree: what validate says OK, every command's own
pre-run checks accept (every shipped config), and what validate refuses, they refuse
(a corpus of bad files, each: exit 2, a message naming the field, no traceback)."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import jaxdem

jaxdem.setup_jax()

from jaxdem.cli import main  # noqa: E402
from jaxdem.engine.timestep import TimeStepError  # noqa: E402
from jaxdem.scene import ConfigError, load_scene  # noqa: E402
from jaxdem.scene.build import check_time_step  # noqa: E402
from jaxdem.scene.channel import resolve  # noqa: E402
from jaxdem.studies.critical import settings  # noqa: E402
from jaxdem.studies.sweep.points import checked_points  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted(p for p in (ROOT / "configs").rglob("*.toml"))


def _val(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {_val(x)}' for k, x in v.items()) + "}"
    return str(v)


def to_toml(cfg: dict) -> str:
    """A parsed scene file back as TOML text (tables, arrays of tables, inline values)."""
    lines = [f'"{k}" = {_val(v)}' for k, v in cfg.items() if not isinstance(v, (dict, list)) or
             (isinstance(v, list) and not (v and all(isinstance(x, dict) for x in v)))]
    for k, v in cfg.items():
        if isinstance(v, dict):
            lines.append(f'\n["{k}"]')
            lines += [f'"{kk}" = {_val(x)}' for kk, x in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                lines.append(f'\n[["{k}"]]')
                lines += [f'"{kk}" = {_val(y)}' for kk, y in x.items()]
    return "\n".join(lines) + "\n"


def command_checks(cfg: dict):
    """What the commands check before they compute (their own functions): ``jaxdem run``
    resolves the scene and makes the time-step check on its grains; ``jaxdem sweep``
    checks every grid point; ``jaxdem critical`` reads [critical] and checks it against
    the scene.  A general scene: :func:`load_scene` (the time-step check included)."""
    if "channel" not in cfg:
        load_scene(cfg)
        return
    if "sweep" in cfg:
        _, _, _, cfgs = checked_points(cfg)
        rcfg = cfgs[0]
    else:
        rcfg = resolve(cfg)
        check_time_step(rcfg)
    if "critical" in cfg:
        settings.check_scene(settings.read(cfg), rcfg)


def validate(tmp_path, cfg, capsys, name="scene.toml"):
    path = tmp_path / name
    path.write_text(to_toml(cfg))
    code = main(["validate", str(path)])
    out = capsys.readouterr()
    return code, out.out + out.err


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: str(p.relative_to(ROOT / "configs")))
def test_shipped_configs_validate_and_every_command_accepts(path, capsys):
    code = main(["validate", str(path)])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "OK" in out.out
    cfg = tomllib.loads(path.read_text())
    if "channel" not in cfg:  # general scenes load as the run loads them
        load_scene(str(path))
        return
    command_checks(cfg)


def _baseline():
    return tomllib.loads((ROOT / "configs" / "baseline.toml").read_text())


def _mixture():
    return tomllib.loads((ROOT / "configs" / "species" / "mixture.toml").read_text())


def _general():
    return tomllib.loads((ROOT / "configs" / "validation" / "drop_damped.toml").read_text())


def _set(cfg, path, value):
    """cfg with the dotted ``path`` set (``species.1.name`` indexes the array); value
    ``DROP`` removes the key."""
    cfg = copy.deepcopy(cfg)
    parts = path.split(".")
    node = cfg
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
    last = parts[-1]
    if value is DROP:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return cfg


DROP = object()


def _with(base, *changes):
    cfg = base()
    for path, value in changes:
        cfg = _set(cfg, path, value)
    return cfg


#: (id, config, what the message must name)
BAD = [
    # [sweep]
    ("sweep-empty-list", _with(_baseline, ("sweep.frequency_hz", [])), "sweep.frequency_hz"),
    ("sweep-string-for-list", _with(_baseline, ("sweep.frequency_hz", "5, 6")), "sweep.frequency_hz"),
    ("sweep-misspelled-axis", _with(_baseline, ("sweep.frequncy_hz", [5.0, 6.0])), "sweep.frequncy_hz"),
    ("sweep-unknown-axis", _with(_baseline, ("sweep.duration", [5.0, 6.0])), "sweep.duration"),
    ("sweep-alternatives", _with(_baseline, ("sweep.frequency_hz", [5.0]), ("sweep.nu", [0.1])), "sweep.frequency_hz"),
    ("sweep-point-bad-N", _with(_baseline, ("sweep.N", [100, -3])), "channel.N"),
    ("sweep-point-string", _with(_baseline, ("sweep.A", [1.0, "two"])), "channel.A"),
    ("sweep-point-seed-float", _with(_baseline, ("sweep.seed", [1.5])), "scene.seed"),
    ("sweep-point-drive-too-fast", _with(_baseline, ("sweep.frequency_hz", [5.0, 1e6])), "channel.frequency_hz"),
    ("sweep-point-dt-check", _with(_baseline, ("sweep.hertz_k", [1e5, 1e7])), "scene.dt"),
    ("sweep-point-amplitude", _with(_baseline, ("sweep.A", [2.0, 40.0])), "channel.A"),
    ("sweep-not-a-table", _with(_baseline, ("sweep", [1, 2])), "sweep"),
    # [critical]
    ("critical-bracket-equal", _with(_baseline, ("critical.bracket_hz", [8, 8])), "critical.bracket_hz"),
    ("critical-bracket-reversed", _with(_baseline, ("critical.bracket_hz", [12.0, 4.0])), "critical.bracket_hz"),
    ("critical-bracket-string", _with(_baseline, ("critical.bracket_hz", "4-12")), "critical.bracket_hz"),
    ("critical-bracket-three", _with(_baseline, ("critical.bracket_hz", [4.0, 8.0, 12.0])), "critical.bracket_hz"),
    ("critical-misspelled-key", _with(_baseline, ("critical.tol", 0.1)), "critical.tol"),
    ("critical-species-unknown", _with(_mixture, ("critical.species", "rye")), "critical.species"),
    ("critical-species-no-mixture", _with(_baseline, ("critical.species", "wheat")), "critical.species"),
    ("critical-level", _with(_baseline, ("critical.level", 1.5)), "critical.level"),
    ("critical-walkers", _with(_baseline, ("critical.walkers", 1)), "critical.walkers"),
    ("critical-tol-vs-bracket", _with(_baseline, ("critical.tol_hz", 5.0)), "critical.tol_hz"),
    ("critical-budget", _with(_baseline, ("critical.max_time", 10.0)), "critical.max_time"),
    ("critical-bracket-drive-too-fast", _with(_baseline, ("critical.bracket_hz", [4.0, 1e6])), "critical.bracket_hz"),
    ("critical-strategy", _with(_baseline, ("critical.strategy", "bisect")), "critical.strategy"),
    # the time step, on every pair of grain kinds, and against the drive
    ("mixture-dt-check", _with(_mixture, ("scene.dt", 8e-4)), "scene.dt"),
    ("drive-period", _with(_baseline, ("channel.frequency_hz", 1e6), ("scene.dt", 9e-5)), "channel.frequency_hz"),
    ("drive-period-nu", _with(_baseline, ("channel.frequency_hz", DROP), ("channel.nu", 1e3)), "channel.nu"),
    ("dt-zero", _with(_baseline, ("scene.dt", 0.0)), "scene.dt"),
    ("dt-string", _with(_baseline, ("scene.dt", "8e-4")), "scene.dt"),
    ("duration-below-dt", _with(_baseline, ("scene.duration", 1e-4)), "scene.duration"),
    ("min-steps-zero", _with(_baseline, ("guard.min_steps_per_contact", 0)), "guard.min_steps_per_contact"),
    # the chamber
    ("phi-89.9", _with(_baseline, ("channel.phi_deg", 89.9)), "channel.phi_deg"),
    ("phi-90", _with(_baseline, ("channel.phi_deg", 90.0)), "channel.phi_deg"),
    ("H-tiny", _with(_baseline, ("channel.H", 0.5)), "channel.H"),
    ("N-zero", _with(_baseline, ("channel.N", 0)), "channel.N"),
    ("N-too-many", _with(_baseline, ("channel.N", 5000)), "channel.N"),
    ("N-and-eta", _with(_baseline, ("channel.eta", 0.5)), "channel.N"),
    ("A-nan", _with(_baseline, ("channel.A", math.nan)), "channel.A"),
    ("theta-inf", _with(_baseline, ("channel.theta_deg", math.inf)), "channel.theta_deg"),
    ("kind-misspelled", _with(_baseline, ("channel.kind", "microsorter")), "channel.kind"),
    ("channel-misspelled-key", _with(_baseline, ("channel.frequncy_hz", 5.0)), "channel.frequncy_hz"),
    ("no-frequency", _with(_baseline, ("channel.frequency_hz", DROP)), "channel.frequency_hz"),
    ("contact-mu-negative", _with(_baseline, ("contact.mu", -1.0)), "contact.mu"),
    # windows shorter than the run
    ("warmup-past-duration", _with(_baseline, ("run.warmup", 400.0)), "run.warmup"),
    ("record-interval-past-window", _with(_baseline, ("run.record_interval", 250.0)), "run.record_interval"),
    ("trajectory-interval-past-run", _with(_baseline, ("run.trajectory", "xyz"), ("run.trajectory_interval", 500.0)),
     "run.trajectory_interval"),
    ("segregation-window-past-run", _with(_mixture, ("run.segregation_window", 500.0)), "run.segregation_window"),
    ("n-blocks-past-records", _with(_baseline, ("run.n_blocks", 1000)), "run.n_blocks"),
    # [[species]]
    ("species-fractions", _with(_mixture, ("species.0.fraction", 0.7)), "species[*].fraction"),
    ("species-ratio", _with(_mixture, ("species.1.diameter", 0.3)), "species[*].diameter"),
    ("species-same-name", _with(_mixture, ("species.1.name", "wheat")), "species[1].name"),
    ("species-density-negative", _with(_mixture, ("species.0.density", -1.0)), "species[0].density"),
    ("species-density-overflows", _with(_mixture, ("species.0.density", 1e300)), "species[0].density"),
    ("species-no-name", _with(_mixture, ("species.1.name", DROP)), "species[1].name"),
    ("species-misspelled-key", _with(_mixture, ("species.0.diametr", 1.0)), "species[0].diametr"),
    # a general scene
    ("general-with-sweep", _with(_general, ("sweep.nu", [1.0, 2.0])), "sweep"),
    ("general-with-critical", _with(_general, ("critical.tol_hz", 0.1)), "critical"),
    ("general-density-overflows", _with(_general, ("particles.density", 1e300)), "particles.density"),
]


def test_the_corpus_is_large():
    assert len(BAD) >= 50


@pytest.mark.parametrize("cfg,field", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_configs_are_refused_by_validate_and_by_the_commands(cfg, field, tmp_path, capsys):
    code, text = validate(tmp_path, cfg, capsys)
    assert code == 2, text
    assert "Traceback" not in text
    lines = [ln for ln in text.splitlines() if ln.startswith("jaxdem: error:")]
    assert len(lines) == 1 and field in lines[0], text
    with pytest.raises((ConfigError, TimeStepError)) as e:
        command_checks(cfg)
    assert field in str(e.value)


def test_validate_from_the_shell(tmp_path):
    """``python -m jaxdem validate`` itself: exit 2, one line naming the field, no traceback."""
    path = tmp_path / "mixture_coarse.toml"
    path.write_text(to_toml(_with(_mixture, ("scene.dt", 8e-4))))
    r = subprocess.run([sys.executable, "-m", "jaxdem", "validate", str(path)], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "scene.dt" in r.stderr and "13.3 steps" in r.stderr


def test_mixture_dt_check_is_the_runs(capsys):
    """validate's steps per contact are those of the lightest pair (chaff-chaff), as in the run."""
    assert main(["validate", str(ROOT / "configs" / "species" / "mixture.toml")]) == 0
    out = capsys.readouterr().out
    assert "26.6 steps per contact" in out
