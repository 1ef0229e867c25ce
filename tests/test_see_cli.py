"""`jaxdem animate` (mp4 and gif from a trajectory), `jaxdem verify` (the analytic cases
and their table) and a run's name after its overrides."""

import json

import numpy as np
import pytest

from jaxdem.cli import main
from jaxdem.output import trajectory as tr
from jaxdem.output.animate import have_ffmpeg
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve
from jaxdem.scene.reader import dir_name, name_with_overrides

CH = {"channel": {"N": 12, "frequency_hz": 8.0}, "run": {"trajectory": "vtk"}}


def _trajectory(d, n_frames, fmt):
    spec, params, channel, N, nu = build(resolve(CH))
    rng = np.random.default_rng(0)
    w = tr.TrajectoryWriter(d, fmt, spec, params, {"radius": np.full(N, 0.5), "mass": np.ones(N),
                                                   "material": np.arange(N) % 2}, channel.domain_lo, channel.domain_hi)
    for k in range(n_frames):
        pos = np.column_stack([rng.uniform(1, 15, N), rng.uniform(-3, 3, N), rng.uniform(0.5, 3, N)])
        w.write(0.2 * k, pos, rng.normal(size=(N, 3)), np.zeros((N, 3)), np.arange(N) != k)


def _frames(path):
    import imageio.v2 as iio

    if path.suffix == ".gif":
        return list(iio.mimread(path))
    with iio.get_reader(path) as r:
        return [r.get_data(i) for i in range(r.count_frames())]


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_animate_writes_every_frame(tmp_path, fmt, capsys):
    if fmt == "mp4" and not have_ffmpeg():
        pytest.skip("no ffmpeg (pip install imageio-ffmpeg)")
    _trajectory(tmp_path, 4, "xyz" if fmt == "gif" else "vtk")
    assert main(["animate", str(tmp_path), "--format", fmt] + (["--color", "species"] if fmt == "gif" else [])) == 0
    path = tmp_path / f"animation.{fmt}"
    assert path.exists() and str(path) in capsys.readouterr().out
    frames = _frames(path)
    assert len(frames) == 4
    img = np.asarray(frames[2])[..., :3].astype(float)
    assert img.std() > 5 and len(np.unique(img.reshape(-1, 3), axis=0)) > 20  # not blank: grains, walls, text


def test_species_colours_have_a_legend_with_the_species_names(tmp_path):
    """--color species: a legend names each species from the run's summary.json (species
    k is material k), else the material index."""
    from jaxdem.output.animate import render_frames, species_labels

    _trajectory(tmp_path, 2, "xyz")
    assert species_labels(tmp_path, [0, 1]) == ["material 0", "material 1"]
    (tmp_path / "summary.json").write_text(json.dumps({"config": {"species": [{"name": "wheat"}, {"name": "chaff"}]}}))
    assert species_labels(tmp_path, [0, 1, 2]) == ["wheat", "chaff", "material 2"]
    speed = next(render_frames(tmp_path, color="speed", pick=[-1]))
    species = next(render_frames(tmp_path, color="species", pick=[-1]))
    assert species.shape == speed.shape and not np.array_equal(species, speed)


def test_animate_without_a_trajectory_says_how_to_get_one(tmp_path, capsys):
    assert main(["animate", str(tmp_path)]) == 2
    assert "--trajectory" in capsys.readouterr().err


def test_verify_runs_the_cases_and_writes_the_table(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["verify", "--out", str(out), "--cases", "incline_slide,hertz_impact_wall"]) == 0
    text = capsys.readouterr().out
    body = json.loads((out / "verify.json").read_text())
    assert [c["case"] for c in body["cases"]] == ["incline_slide", "hertz_impact_wall"]
    assert body["passed"] and body["n_checks"] == 3 and body["n_failed"] == 0
    for case in body["cases"]:
        for c in case["checks"]:
            assert c["error"] <= c["tolerance"] and c["measured"] != c["expected"]  # measured, not copied
    assert (out / "fig4_1_incline.png").exists() and "3/3 checks passed" in text
    assert main(["verify", "--out", str(out), "--cases", "no_such_case"]) == 2


def test_a_failing_check_fails_verify():
    from jaxdem.verify.cases import check

    assert not check("x", 1.01, 1.0, 1e-3)["passed"] and check("x", 1.0005, 1.0, 1e-3)["passed"]


def test_a_runs_name_follows_its_overrides(tmp_path, capsys):
    assert name_with_overrides("baseline_5hz", ["channel.frequency_hz=10"]) == "baseline_5hz[frequency_hz=10]"
    assert name_with_overrides("b", ["channel.A=1.5", "contact.mu = 0.3"]) == "b[A=1.5,mu=0.3]"
    assert name_with_overrides("b", []) == "b"
    assert name_with_overrides("b", ["scene.name=mine", "channel.A=1"]) == "b"  # an explicit name wins
    assert dir_name("baseline_5hz[frequency_hz=10]") == "baseline_5hz_frequency_hz=10"
    # a general scene through the CLI: the summary and the default directory
    assert main(["run", "--set", "scene.duration=0.5", "--no-progress"]) == 0
    s = json.loads((tmp_path / "runs" / "drop_elastic_duration=0.5" / "summary.json").read_text())
    assert s["scene"] == "drop_elastic[duration=0.5]"
    assert "drop_elastic[duration=0.5]" in capsys.readouterr().out
