"""The newcomer's material runs: experiments/explore.ipynb top to bottom (nbclient, on a
tiny scene), the README's Python API snippet (with tiny settings), and the chamber
figure the README shows."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "experiments" / "explore.ipynb"


def _repo_files():
    return {p.relative_to(ROOT) for p in ROOT.rglob("*")
            if ".git" not in p.parts and "__pycache__" not in p.parts and not p.name.endswith(".egg-info")}


@pytest.fixture
def kernel_env(monkeypatch):
    """The kernel imports this tree's jaxdem and shares the test session's compiled
    programs (the scenes of the notebook and of the snippet are the same tiny one)."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    if jax.config.jax_compilation_cache_dir:
        monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(jax.config.jax_compilation_cache_dir))
        monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")


def _texts(nb):
    return ["".join(o.get("text", "") for o in c.get("outputs", []) if o.get("output_type") == "stream")
            for c in nb.cells]


@pytest.mark.slow  # 19-42 s: marked slow to keep the default run under ~10 min
def test_notebook_runs_top_to_bottom(tmp_path, monkeypatch, kernel_env):
    import nbclient
    import nbformat

    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    out = tmp_path / "out"
    monkeypatch.setenv("JAXDEM_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("JAXDEM_NOTEBOOK_OUT", str(out))
    before = _repo_files()
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()  # raises on a failed cell
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    text = "\n".join(_texts(nb))
    m = re.search(r"status (\w+); nu_c = (\S+) Hz, interval (.+?) Hz", text)
    assert m, text[-2000:]
    res = json.loads((out / "critical" / "critical.json").read_text())
    assert m.group(1) == res["status"] in ("converged", "budget")
    assert res["n_samples"] >= 4 and res["simulated_time"] > 0
    assert "R_net = " in text and "frame (" in text
    summary = json.loads((out / "run" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["N"] == 30
    assert len(summary["profiles"]["density_x"]) == 20 and sum(summary["profiles"]["density_x"]) > 0
    assert (out / "run" / "traj.xyz").stat().st_size > 0
    rows = (out / "sweep" / "sweep.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 4
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) >= 5  # chamber, flow and profiles, animation frame, sweep, critical.png
    assert _repo_files() == before, "the notebook wrote into the repository"


def _readme_snippet():
    text = (ROOT / "README.md").read_text()
    part = text.split("## The Python API in about 10 lines", 1)[1]
    return part.split("```python\n", 1)[1].split("```", 1)[0]


# the README's settings -> the notebook's tiny scene (shapes shared, so compiled programs are reused)
TINY = {
    '["channel.frequency_hz=8", "scene.duration=150", "run.warmup=50"]':
        '["channel.frequency_hz=8", "channel.N=30", "scene.duration=20", "scene.seed=0", "run.warmup=10", '
        '"run.chunk_time=5", "run.pour_max_time=8", "run.progress=false"]',
    "bracket_hz=[4, 12]": "bracket_hz=[1.5, 14]",  # the tiny scene's R changes sign lower
    "max_time=3000)": 'max_time=100, window=10, warm=5, mode="serial", progress=False)',
}


@pytest.mark.slow  # compile-bound; the default run stays within its time budget, CI runs it with the slow tests
def test_readme_api_snippet_runs(tmp_path, capsys):
    code = _readme_snippet()
    assert len(code.strip().splitlines()) <= 14  # "about 10 lines"
    for readme, tiny in TINY.items():
        assert readme in code, f"the README's API snippet changed: update TINY in {__file__}"
        code = code.replace(readme, tiny)
    (tmp_path / "configs").mkdir()
    shutil.copy(ROOT / "configs" / "baseline.toml", tmp_path / "configs" / "baseline.toml")
    exec(compile(code, "README snippet", "exec"), {})
    printed = capsys.readouterr().out
    assert "R_net" in printed
    summary = json.loads((tmp_path / "out" / "api" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["frequency_hz"] == 8.0
    assert len((tmp_path / "out" / "api_sweep" / "sweep.csv").read_text().strip().splitlines()) == 1 + 4
    res = json.loads((tmp_path / "out" / "api_critical" / "critical.json").read_text())
    assert res["status"] in ("converged", "budget") and res["status"] in printed


def test_chamber_figure_is_drawn(tmp_path):
    import matplotlib.image as mpimg

    from jaxdem.output.geometry_plot import draw_chamber
    from jaxdem.scene import geometry as geo

    for name, ch in (("sorter", None), ("parallel", geo.parallel_channel())):
        path = tmp_path / f"{name}.png"
        draw_chamber(path, channel=ch)
        img = mpimg.imread(path)[..., :3]
        assert img.shape[0] > 400 and img.shape[1] > 400
        ink = (img < 0.9).any(axis=-1).mean()  # not blank, not filled
        assert 0.02 < ink < 0.6, ink
        assert len(np.unique((img * 8).astype(int).reshape(-1, 3), axis=0)) >= 6  # walls, exits, block, drive
