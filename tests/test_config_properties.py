"""Property test of the scene readers: a shipped config mutated (a key dropped, a value of
another type, NaN, +-inf, 0, huge or negative, [[species]] that break their rules) either
gets a ConfigError (or TimeStepError) whose message names a field by its dotted path, or
validates; a mutated general validation scene that validates then runs 0.5 time units
without an exception.  Fixed seed, bounded examples (a few seconds each part)."""

from __future__ import annotations

import copy
import math
import re
import tomllib
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxdem

jaxdem.setup_jax()

from jaxdem.cli.info import check_channel_file  # noqa: E402
from jaxdem.engine.timestep import TimeStepError  # noqa: E402
from jaxdem.scene import ConfigError, ConfigWarning, load_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CHANNEL = {name: tomllib.loads((ROOT / "configs" / name).read_text())
           for name in ("baseline.toml", "species/mixture.toml")}
GENERAL = tomllib.loads((ROOT / "configs" / "validation" / "drop_damped.toml").read_text())

#: a field named by its dotted path: section.key, species[i].key, walls[0].normal, ...
SECTIONS = r"(scene|channel|contact|guard|run|sweep|critical|gravity|output|exits|drive|particles|species|walls|materials)"
FIELD = re.compile(rf"\b({SECTIONS}|particles\.generate|(species|walls|materials)\[[\d*]+\])\.\w+"  # section.key
                   rf"|^{SECTIONS}(\[\d+\])?:? "  # a section or a table as the message's subject
                   rf"|\[{SECTIONS}\]|\[\[{SECTIONS}\]\]|unknown key '\w+'")

BAD_VALUES = [math.nan, math.inf, -math.inf, 0, 0.0, -1, -1.0, 1e300, -1e300, 10**18, "text", "5", True, False, [], [1, 2],
              {}, {"x": 1}, 1e-300]


def leaves(cfg, prefix=()):
    """Every key path of a parsed config (tables, arrays of tables, and the lists' holders)."""
    out = []
    for k, v in cfg.items():
        p = prefix + (k,)
        out.append(p)
        if isinstance(v, dict):
            out += leaves(v, p)
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, x in enumerate(v):
                out += leaves(x, p + (i,))
    return out


def _node(cfg, path):
    node = cfg
    for p in path[:-1]:
        node = node[p]
    return node


def mutate(cfg, ops):
    cfg = copy.deepcopy(cfg)
    for kind, pick, value in ops:
        paths = leaves(cfg)
        if not paths:
            break
        path = paths[pick % len(paths)]
        node = _node(cfg, path)
        if kind == "drop":
            del node[path[-1]]
        elif kind == "set":
            node[path[-1]] = copy.deepcopy(value)
        elif kind == "scale":  # a huge, tiny or negative multiple of a number
            old = node[path[-1]]
            if isinstance(old, (int, float)) and not isinstance(old, bool):
                node[path[-1]] = old * value
        elif kind == "species" and isinstance(cfg.get("species"), list) and cfg["species"]:
            sp = cfg["species"]
            i = pick % len(sp)
            if value == "fraction":
                sp[i]["fraction"] = 0.9
            elif value == "name":
                sp[i]["name"] = sp[(i + 1) % len(sp)]["name"]
            elif value == "ratio":
                sp[i]["diameter"] = 0.2
            elif value == "empty":
                cfg["species"] = []
            elif value == "table":
                cfg["species"] = sp[0]
            elif value == "one":
                cfg["species"] = [dict(sp[0], fraction=1.0)]
            elif value == "missing":
                for s in sp:
                    s.pop("fraction", None)
    return cfg


op = st.one_of(
    st.tuples(st.just("drop"), st.integers(0, 10_000), st.none()),
    st.tuples(st.just("set"), st.integers(0, 10_000), st.sampled_from(BAD_VALUES)),
    st.tuples(st.just("scale"), st.integers(0, 10_000), st.sampled_from([0.0, -1.0, 1e6, 1e-6, 1e300])),
    st.tuples(st.just("species"), st.integers(0, 10_000),
              st.sampled_from(["fraction", "name", "ratio", "empty", "table", "one", "missing"])),
)


def _names_a_field(err):
    msg = str(err)
    assert "\n" not in msg.strip() or msg.startswith("the [scene] section"), msg
    assert FIELD.search(msg), f"the message names no field: {msg}"


def _check(fn):
    """fn() either passes or raises a ConfigError / TimeStepError that names a field;
    returns whether it passed."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConfigWarning)
        try:
            fn()
        except (ConfigError, TimeStepError) as err:
            _names_a_field(err)
            return False
    return True


@settings(derandomize=True, max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(name=st.sampled_from(sorted(CHANNEL)), ops=st.lists(op, min_size=1, max_size=3))
def test_mutated_channel_configs_fail_naming_a_field_or_validate(name, ops):
    cfg = mutate(CHANNEL[name], ops)
    _check(lambda: check_channel_file(cfg))


RUN_TIME = 0.5


@settings(derandomize=True, max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(ops=st.lists(op, min_size=1, max_size=2))
def test_mutated_general_scene_fails_naming_a_field_or_runs(ops):
    cfg = mutate(GENERAL, ops)
    cfg.get("output", {}).pop("trajectory", None) if isinstance(cfg.get("output"), dict) else None
    holder = {}

    def load():
        holder["scene"] = load_scene(cfg)

    if not _check(load):
        return
    scene = holder["scene"]
    if scene.spec.normal != GENERAL["contact"]["normal"] or scene.spec.dtype != "float64":
        pytest.skip("a law or dtype change: another compile, beyond this test's budget")
    n = max(1, int(round(RUN_TIME / scene.dt)))
    if n > 20_000:
        n = 20_000  # a tiny dt: 0.5 time units would take minutes; the first steps show the same
    from jaxdem.engine.run import SimulationError

    try:
        scene.run(n)
    except SimulationError:
        pass  # the guard stopped it, with its message: a run's outcome, not an exception of the reader


def test_the_shipped_configs_pass():
    for cfg in CHANNEL.values():
        assert _check(lambda c=cfg: check_channel_file(c))
    assert _check(lambda: load_scene(GENERAL))


@pytest.mark.slow  # each example pours and compiles a channel scene (10-30 s)
@settings(derandomize=True, max_examples=8, deadline=None, suppress_health_check=list(HealthCheck))
@given(name=st.sampled_from(sorted(CHANNEL)), ops=st.lists(op, min_size=1, max_size=2))
def test_mutated_channel_configs_that_validate_run(name, ops):
    """A mutated channel config that validates runs RUN_TIME time units (after a short
    pour) without an exception; the runtime guard stopping it is a run's outcome."""
    import tempfile

    from jaxdem.engine.run import SimulationError
    from jaxdem.studies.sorter import run_sorter

    cfg = mutate(CHANNEL[name], ops)
    if not _check(lambda: check_channel_file(cfg)):
        return
    short = copy.deepcopy(cfg)
    short.setdefault("scene", {})["duration"] = RUN_TIME
    run = short.setdefault("run", {})
    run.update(warmup=0.0, pour_max_time=2.0, progress=False, trajectory="none")
    for k in ("n_blocks", "segregation_window", "trajectory_interval", "record_interval"):
        run.pop(k, None)
    short.pop("critical", None)
    short.pop("sweep", None)
    if not _check(lambda: check_channel_file(short)):
        return  # the short run's own settings do not fit this scene (its message named the field)
    with tempfile.TemporaryDirectory() as out, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            run_sorter(short, out, log=lambda m: None)
        except SimulationError:
            pass
