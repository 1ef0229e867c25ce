"""A corpus of bad inputs for ``jaxdem run``, ``sweep`` and ``critical``: files, paths,
folders, --from, --resume, a sweep file given to run.  Each must end in exit 2 with one
message that names the field or the path, and no traceback; they are refused before
anything is compiled.  A few run as ``python -m jaxdem`` in a subprocess, the rest through
:func:`jaxdem.cli.main` (the same code, without a jax import each).  An internal error, and
only that, shows a traceback and the line asking for a report."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxdem import cli

ROOT = Path(__file__).resolve().parents[1]
DROP = str(ROOT / "configs" / "validation" / "drop_elastic.toml")

TINY = """[channel]
N = 12
frequency_hz = 8.0
[scene]
duration = 1.0
[run]
warmup = 0.5
chunk_time = 0.5
record_interval = 0.5
pour_max_time = 2.0
progress = false
"""
SWEEP = TINY + "[sweep]\nfrequency_hz = [4.0, 8.0]\n"
SWEEP_TYPO = TINY + "[sweep]\nfrequncy_hz = [4.0, 8.0]\n"
CRITICAL = TINY + "[critical]\nbracket_hz = [4.0, 12.0]\nmode = \"serial\"\n"


@pytest.fixture
def d(tmp_path, monkeypatch):
    """A folder with the files the corpus uses; the commands run there."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(TINY)
    (tmp_path / "sweep.toml").write_text(SWEEP)
    (tmp_path / "typo.toml").write_text(SWEEP_TYPO)
    (tmp_path / "crit.toml").write_text(CRITICAL)
    (tmp_path / "bin.toml").write_bytes(b"\x00\xff\xfe\x89PNG binary")
    (tmp_path / "garbage.toml").write_text("this is = = not toml [\n")
    (tmp_path / "adir.toml").mkdir()
    (tmp_path / "afile").write_text("a file\n")
    for name, marker in (("ran", "summary.json"), ("swept", "sweep.csv"), ("searched", "critical.json")):
        (tmp_path / name).mkdir()
        (tmp_path / name / marker).write_text("{}")
    (tmp_path / "empty").mkdir()
    return tmp_path


def _state(folder, cfg_text, fingerprint=True, sets=()):
    """A state.npz as a finished run of cfg_text (with --set sets) leaves it, without running it."""
    import tomllib

    from jaxdem import setup_jax
    from jaxdem.scene import apply_overrides
    from jaxdem.scene.build import build
    from jaxdem.scene.channel import resolve
    from jaxdem.studies.fingerprint import scene_fingerprint

    setup_jax()
    rc = resolve(apply_overrides(tomllib.loads(cfg_text), list(sets)))
    _, _, channel, N, _ = build(rc)
    folder.mkdir(exist_ok=True)
    z = np.zeros((N, 3))
    extra = {"scene": np.asarray(json.dumps(scene_fingerprint(rc, channel)))} if fingerprint else {}
    np.savez(folder / "state.npz", pos=z, vel=z, omega=z, active=np.zeros(N, bool), t=np.asarray(3.0), **extra)
    (folder / "summary.json").write_text("{}")


def _states(d):
    _state(d / "phi30", TINY)
    _state(d / "old", TINY, fingerprint=False)
    (d / "corrupt").mkdir()
    (d / "corrupt" / "state.npz").write_bytes(b"not a zip")


#: (command line, what the message must name); paths are relative to the fixture's folder
CORPUS = [
    ("run bin.toml", "bin.toml is not a text file"),
    ("run adir.toml", "adir.toml is a folder"),
    ("run missing.toml", "missing.toml"),
    ("run garbage.toml", "garbage.toml: invalid TOML"),
    ("run tiny.toml --out /proc/x", "--out /proc/x"),
    ("run tiny.toml --out afile", "--out afile is a file"),
    ("run tiny.toml --out afile/sub", "--out afile/sub"),
    ("run sweep.toml --out o", "jaxdem sweep sweep.toml"),
    ("run typo.toml --out o --strict", "jaxdem sweep typo.toml"),
    ("run tiny.toml --out ran", "add --overwrite"),
    (f"run {DROP} --out ran", "--out ran already holds a run"),
    ("run tiny.toml --out empty --resume", "--resume: no checkpoint"),
    ("run tiny.toml --out ran --resume", "--overwrite instead of --resume"),
    ("run tiny.toml --out never --resume", "never/"),
    ("run tiny.toml --out o --resume --overwrite", "give one of them"),
    ("run tiny.toml --out o --from nowhere", "--from nowhere: not a folder"),
    ("run tiny.toml --out o --from empty", "no state.npz"),
    ("run tiny.toml --out phi30 --from phi30", "--from and --out both name phi30"),
    ("run tiny.toml --out o --from phi30 --set channel.phi_deg=20", "channel.phi_deg = 20.0 here, 30.0 there"),
    ("run tiny.toml --out o --from phi30 --set channel.N=13", "channel.N = 13 here, 12 there"),
    ("run tiny.toml --out o --from phi30 --set channel.L=6", "channel.L"),
    ("run tiny.toml --out o --from phi30 --set contact.mu=0.3", "--from-any-scene"),
    ("run tiny.toml --out o --from phi30 --set channel.theta_deg=3", "channel.theta_deg"),
    ("run tiny.toml --out o --from phi30 --set channel.phi_deg=20 --from-any-scene", "channel.phi_deg"),
    ("run tiny.toml --out o --from old", "records no scene"),
    ("run tiny.toml --out o --from corrupt", "--from corrupt: its state.npz cannot be read"),
    (f"run {DROP} --out o --from phi30", "--from are for channel scene files"),
    ("sweep bin.toml --out o", "bin.toml is not a text file"),
    ("sweep adir.toml --out o", "adir.toml is a folder"),
    ("sweep tiny.toml --out o", "tiny.toml has no [sweep] section"),
    ("sweep typo.toml --out o", "sweep.frequncy_hz"),
    ("sweep sweep.toml --out empty --resume", "--resume: no checkpoint"),
    ("sweep sweep.toml --out never --resume", "never/"),
    ("sweep sweep.toml --out swept", "--out swept already holds a run"),
    ("sweep sweep.toml --out afile", "--out afile is a file"),
    ("sweep sweep.toml --out /proc/x", "--out /proc/x"),
    ("sweep sweep.toml --out o --resume --overwrite", "give one of them"),
    ("critical bin.toml --out o", "bin.toml is not a text file"),
    ("critical adir.toml --out o", "adir.toml is a folder"),
    ("critical crit.toml --out empty --resume", "--resume: no checkpoint"),
    ("critical crit.toml --out searched", "--out searched already holds a run"),
    ("critical crit.toml --out afile", "--out afile is a file"),
    ("critical crit.toml --out /proc/x", "--out /proc/x"),
]

#: run as `python -m jaxdem` too: the crashes a user saw, through the real entry point
SUBPROCESS = {"run bin.toml", "run adir.toml", "run tiny.toml --out /proc/x", "run tiny.toml --out afile",
              "run sweep.toml --out o", "run tiny.toml --out o --from phi30 --set channel.phi_deg=20"}


def test_the_corpus_is_large():
    assert len(CORPUS) >= 30 and len({c for c, _ in CORPUS}) == len(CORPUS)


@pytest.mark.parametrize("line,needle", CORPUS, ids=[c for c, _ in CORPUS])
def test_a_bad_input_is_refused_with_one_line(d, capsys, line, needle):
    if "--from" in line:
        _states(d)
    before = {p.relative_to(d) for p in d.rglob("*") if p.is_file()}
    code = cli.main(line.split())
    cap = capsys.readouterr()
    text = cap.err + cap.out
    assert code == 2, text
    assert needle in text, text
    assert "Traceback" not in text
    assert "--resume` carries on" not in text  # never sends a refused start to --resume
    made = {p.relative_to(d) for p in d.rglob("*") if p.is_file()} - before
    assert not made, made  # nothing written (at most an empty output folder)
    assert (d / "ran" / "summary.json").read_text() == "{}"  # nothing lost


@pytest.mark.parametrize("line", sorted(SUBPROCESS))
def test_a_bad_input_through_python_m_jaxdem(d, line):
    if "--from" in line:
        _states(d)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "jaxdem", *line.split()], cwd=d, env=env, capture_output=True, text=True,
                       timeout=120)
    needle = dict(CORPUS)[line]
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len([m for m in r.stderr.splitlines() if m.startswith("jaxdem: error:")]) == 1


def test_unreadable_scene_file(d, capsys):
    if os.geteuid() == 0:
        pytest.skip("root reads every file")
    f = d / "locked.toml"
    f.write_text(TINY)
    f.chmod(0)
    try:
        assert cli.main(["run", str(f), "--out", "o"]) == 2
    finally:
        f.chmod(0o644)
    assert "locked.toml cannot be read" in capsys.readouterr().err


def test_overwrite_replaces_and_removes_what_a_run_carries_on_from(d, capsys):
    """--overwrite opens an occupied folder, and removes its state.npz and checkpoint first,
    so that no stale one is taken up later; the refusal itself names --overwrite."""
    from jaxdem.cli.common import output_dir
    from jaxdem.scene import ConfigError

    (d / "ran" / "state.npz").write_bytes(b"x")
    (d / "ran" / "checkpoint.npz").write_bytes(b"x")
    with pytest.raises(ConfigError, match="add --overwrite"):
        output_dir(d / "ran")
    output_dir(d / "ran", overwrite=True)
    assert not (d / "ran" / "state.npz").exists() and not (d / "ran" / "checkpoint.npz").exists()


def test_run_base_runs_the_base_scene_of_a_sweep_file(d, capsys):
    """`run FILE --base` on a sweep file runs its base scene (the general drop scene here)."""
    text = Path(DROP).read_text() + "\n[sweep]\nfrequency_hz = [1.0]\n"
    (d / "drop_sweep.toml").write_text(text)
    assert cli.main(["run", "drop_sweep.toml", "--out", "o", "--base", "--set", "scene.duration=0.2"]) == 0
    assert "--base" in capsys.readouterr().err and (d / "o" / "summary.json").exists()
    assert cli.main(["run", "drop_sweep.toml", "--out", "o", "--base", "--set", "scene.duration=0.2", "--overwrite"]) == 0


def test_an_internal_error_shows_its_traceback_and_asks_for_a_report(d, monkeypatch, capsys):
    import jaxdem.cli.run as run_cmd

    def broken(args):
        raise ZeroDivisionError("an internal mistake")

    monkeypatch.setattr(run_cmd, "read_file", broken)
    assert cli.main(["run", "tiny.toml", "--out", "o"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError" in err
    assert cli.BUG_LINE in err and "please report it" in err


def test_an_occupied_output_folder_takes_only_resume_overwrite_or_from(tmp_path):
    """A folder that holds a run is refused by default; --resume needs its checkpoint;
    --overwrite removes what a later run could carry on from; a --from start (a new run
    asked for explicitly) goes through and leaves them for its own files to replace."""
    from jaxdem.cli.common import CARRY_FILES, output_dir
    from jaxdem.scene import ConfigError

    d = tmp_path / "o"
    d.mkdir()
    for f in ("summary.json", "flow.csv", "checkpoint.npz", "state.npz"):
        (d / f).write_text("x")
    with pytest.raises(ConfigError, match="already holds a run"):
        output_dir(d)
    assert output_dir(d, resume=True) == d
    assert output_dir(d, start_from=True) == d and (d / "checkpoint.npz").exists() and (d / "state.npz").exists()
    with pytest.raises(ConfigError, match="give one of them"):
        output_dir(d, resume=True, overwrite=True)
    output_dir(d, overwrite=True)
    assert not any((d / f).exists() for f in CARRY_FILES) and (d / "summary.json").exists()
    with pytest.raises(ConfigError, match="no checkpoint"):
        output_dir(d, resume=True)
