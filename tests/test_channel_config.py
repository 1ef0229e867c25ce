"""Channel scene files go through the one schema: range checks, closest matches,
warnings for keys with no effect, one set of defaults."""

import math
import tomllib
import warnings
from pathlib import Path

import pytest

from jaxdem import scene as C
from jaxdem.scene import ConfigError, ConfigWarning, resolve_channel

REPO = Path(__file__).resolve().parents[1]
BASELINE = tomllib.loads((REPO / "configs" / "baseline.toml").read_text())


def _with(**sections):
    cfg = {k: dict(v) for k, v in BASELINE.items()}
    for sec, kv in sections.items():
        cfg.setdefault(sec, {}).update(kv)
    return cfg


@pytest.mark.parametrize("sec, key, value, words", [
    ("contact", "mu", -1, ["contact.mu", ">= 0", "-1"]),
    ("contact", "e", 1.5, ["contact.e", "<= 1", "1.5"]),
    ("channel", "frequency_hz", -3, ["channel.frequency_hz", ">= 0"]),
    ("channel", "N", 100000, ["channel.N = 100000", "at most N = ", "lower channel.N"]),
    ("channel", "phi_deg", 95, ["channel.phi_deg", "< 90"]),
    ("scene", "dt", 0, ["scene.dt", "> 0"]),
    ("run", "warmup", 400, ["run.warmup", "scene.duration"]),
    ("channel", "kind", "micro_sorte", ["channel.kind", "did you mean 'micro_sorter'"]),
])
def test_bad_values_name_the_field_and_the_fix(sec, key, value, words):
    with pytest.raises(ConfigError) as e:
        resolve_channel(_with(**{sec: {key: value}}))
    for w in words:
        assert w in str(e.value)


def test_the_chamber_capacity_is_the_densest_packing_of_its_base():
    # N_max = eta_max / eta(1) with eq. 5.4: eta(1) = pi tan(phi) / (U^2 - L^2) for the baseline
    one = math.pi * math.tan(math.radians(30.0)) / (30.0**2 - 8.0**2)
    nmax = int((math.pi / (2 * math.sqrt(3))) / one)
    resolve_channel(_with(channel={"N": nmax}))
    with pytest.raises(ConfigError, match=f"at most N = {nmax}"):
        resolve_channel(_with(channel={"N": nmax + 1}))


def test_unknown_keys_and_sections_get_their_closest_match():
    with pytest.raises(ConfigError, match=r"unknown key 'channel.frequenzy_hz'; did you mean 'channel.frequency_hz'"):
        resolve_channel(_with(channel={"frequenzy_hz": 5}))
    with pytest.raises(ConfigError, match=r"unknown key 'contct'; did you mean 'contact'"):
        resolve_channel(dict(BASELINE, contct={}))
    # a [guard] key in another section says where it belongs
    with pytest.raises(ConfigError, match=r"'max_overlap' is a key of \[guard\]"):
        resolve_channel(_with(scene={"max_overlap": 0.1}))
    # the builder sets the domain: a general scene's domain key is not a channel scene's
    with pytest.raises(ConfigError, match="unknown key 'scene.domain_lo'"):
        resolve_channel(_with(scene={"domain_lo": [0, 0, 0]}))


def test_keys_with_no_effect_warn_and_strict_refuses_them():
    for sec, kv, words in [
        ("contact", {"k_n": 3.0}, "contact.k_n has no effect"),
        ("channel", {"H": 19.0}, "channel.U has no effect when channel.H is given"),
    ]:
        with pytest.warns(ConfigWarning, match=words):
            r = resolve_channel(_with(**{sec: kv}))
        assert any(words in w for w in r["warnings"])
        with pytest.raises(ConfigError, match="strict mode"):
            resolve_channel(_with(**{sec: kv}), strict=True)
    with pytest.warns(ConfigWarning, match="channel.phi_deg has no effect with channel.kind = 'parallel'"):
        resolve_channel(_with(channel={"kind": "parallel", "N": 105}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_channel(BASELINE)["warnings"] == []  # the shipped baseline is clean


def test_one_table_of_defaults_with_the_thesis_constants_for_channel_scenes():
    r = resolve_channel({"channel": {"N": 250, "frequency_hz": 5}})
    for k, v in C.CHANNEL_DEFAULTS["contact"].items():
        assert r["contact"][k] == v
    for k, v in C.CHANNEL_DEFAULTS["channel"].items():
        assert r["channel"][k] == v
    assert (r["scene"]["dt"], r["scene"]["frame"]) == (8e-4, "drive")  # 22 steps per contact (configs/baseline.toml)
    # a general scene reads the same table without the channel entries
    g = C.load_scene({"scene": {"dt": 1e-4, "duration": 0.01}, "particles": {"pos": [[0, 0, 0]]}}, check_dt=False)
    for k, v in C.DEFAULTS["contact"].items():
        assert g.config["contact"][k] == v
    assert g.config["contact"]["gamma_n"] == 0.0 and r["contact"]["gamma_n"] == 15.0
    # and the reference shows both, from the same values
    ref = C.key_reference()
    assert "| `contact.gamma_n` | number, or (M, M) symmetric matrix for M materials, >= 0 | 0; channel scene: 15 |" in ref


def test_derived_channel_values():
    r = resolve_channel(_with(channel={"frequency_hz": 8.0}))
    ch = r["channel"]
    assert ch["nu_resolved"] == pytest.approx(8.0 * 0.018)
    assert ch["H_resolved"] == pytest.approx((30.0 - 8.0) / (2 * math.tan(math.radians(30.0))))
    r = resolve_channel({**BASELINE, "channel": {k: v for k, v in BASELINE["channel"].items() if k != "N"} | {"eta": 0.5}})
    assert r["channel"]["N_resolved"] == round(0.5 / (math.pi * math.tan(math.radians(30.0)) / (30.0**2 - 8.0**2)))
    # an override of one alternative replaces the file's other
    cfg = C.apply_overrides(BASELINE, ["channel.eta=0.4", "channel.nu=0.1"])
    r = resolve_channel(cfg)
    assert r["channel"]["N"] is None and r["channel"]["nu_resolved"] == 0.1 and r["channel"]["frequency_hz"] is None


def test_sweep_axes_are_in_the_schema():
    for axis, sec in C.SWEEP_AXES.items():
        assert axis in C.SCHEMA[sec] and axis in C.SCHEMA["sweep"]
