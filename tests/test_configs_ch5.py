"""Every shipped channel scene file (baseline and the Ch. 5 study points) resolves and
builds, with no warning (no key without effect)."""

import tomllib
from pathlib import Path

import pytest

from jaxdem.scene import geometry as geo
from jaxdem.scene.build import build
from jaxdem.scene.channel import resolve

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted((ROOT / "configs" / "ch5").glob("*.toml")) + [ROOT / "configs" / "baseline.toml"]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_channel_config_builds(path):
    import warnings

    from jaxdem.scene import ConfigWarning

    with warnings.catch_warnings():
        warnings.simplefilter("error", ConfigWarning)
        cfg = resolve(tomllib.loads(path.read_text()))
    spec, params, ch, N, nu = build(cfg)
    assert spec.n == N == cfg["channel"]["N"]
    assert ch.H == pytest.approx(19.05, abs=0.01)
    eta = geo.area_fraction(N, ch.U, ch.L, ch.phi, H=ch.H)
    assert 0.3 < eta < 0.56
