"""What a final state (state.npz) records of the scene it came from, and the check that a
``--from`` start uses it for: the geometry (chamber, walls, N, grain sizes) must match,
the rest of the scene (tilt, insertion, species, contact law) only with
``--from-any-scene``, and the drive (frequency, amplitude) may differ."""

from __future__ import annotations

import json
from typing import Any

from jaxdem.scene.defaults import silent
from jaxdem.scene.reader import ConfigError

#: channel keys that drive the chamber, not shape it: a --from start may change them
DRIVE_KEYS = ("A", "frequency_hz", "frequency_hz_resolved", "nu", "nu_resolved")
#: channel keys whose resolved value is recorded instead (channel.H stands for H_resolved ...); eta follows from N
RESOLVED = {"H": "H_resolved", "U": "U_resolved", "N": "N_resolved", "eta": None}
#: the keys of a grain start that its positions depend on: never let through
GEOMETRY_KEYS = ("kind", "k", "variant", "L", "U", "H", "phi_deg", "wall_height", "lid", "side_walls", "shoulders", "N",
                 "N_species")


def _plain(v):
    """A JSON-ready copy of v (arrays as lists, floats rounded to 10 significant digits)."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if hasattr(v, "tolist"):  # a numpy or jax array or scalar
        v = v.tolist()
        if not isinstance(v, list):
            return _plain(v)
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, float):
        return float(f"{v:.10g}")
    return v


def scene_fingerprint(rcfg: dict, channel: Any) -> dict:
    """What a final state (state.npz) records of the scene it came from, for a later
    ``--from``: {"geometry": ..., "scene": ...}, flat dicts of dotted key -> value.
    geometry: the chamber (channel kind, L, U, H, phi, walls ...), N and the grain sizes;
    scene: the other channel keys (tilt, insertion), the species and the contact law.
    The drive (frequency, amplitude) is not recorded: a start may change it."""
    ch = rcfg["channel"]
    geo, other = {}, {}
    for k, v in ch.items():
        if k in DRIVE_KEYS or k in RESOLVED or k == "eta_resolved":
            continue
        if silent("channel", k, v):  # states saved before the key existed do not record it
            continue
        name = next((a for a, b in RESOLVED.items() if b == k), k)
        (geo if name in GEOMETRY_KEYS else other)[f"channel.{name}"] = _plain(v)
    for i, (w, wp) in enumerate(channel.walls):
        key = f"walls.{w.name}" if f"walls.{w.name}" not in geo else f"walls.{w.name}#{i}"
        geo[key] = _plain({"kind": w.kind, "origin": wp.origin, "normal": wp.normal, "vertices": wp.vertices})
    species: list[dict] = list(rcfg.get("species") or [])
    for i, sp in enumerate(species):
        tag = f"species.{sp.get('name', i)}"
        for k, v in sp.items():
            (geo if k == "diameter" else other)[f"{tag}.{k}"] = _plain(v)
    for k, v in rcfg["contact"].items():
        if silent("contact", k, v):
            continue
        other[f"contact.{k}"] = _plain(v)
    return {"version": 1, "geometry": geo, "scene": other}


def _differing(there: dict, here: dict) -> list:
    keys = sorted(set(there) | set(here))
    return [k for k in keys if _plain(there.get(k)) != _plain(here.get(k))]


def _say(key, there, here):
    if key.startswith("walls."):
        return key
    miss = "(none)"
    return f"{key} = {json.dumps(here.get(key, miss))} here, {json.dumps(there.get(key, miss))} there"


def check_from(saved, rcfg, channel, from_dir, any_scene=False, log=print):
    """Refuse a --from start whose state.npz came from another scene (before anything
    compiles): a different geometry, N or grain size always (the grains would sit in
    or across the walls); another tilt, species or contact law unless ``any_scene``
    (``--from-any-scene``).  The drive may differ.  A state.npz of an older jaxdem, with
    no record of its scene, is refused unless ``any_scene``."""
    here = scene_fingerprint(rcfg, channel)
    if saved is None:
        if not any_scene:
            raise ConfigError(f"--from {from_dir}: its state.npz records no scene (written by an older jaxdem), so it "
                              "cannot be checked against this one; rerun that run with this jaxdem, or add --from-any-scene "
                              "if it is the same chamber, N and grains")
        log(f"warning: --from {from_dir}: its state.npz records no scene; taken as it is (--from-any-scene)")
        return
    there = json.loads(saved)
    geo = _differing(there.get("geometry", {}), here["geometry"])
    walls = [k for k in geo if k.startswith("walls.")]
    named = [k for k in geo if not k.startswith("walls.")]
    if geo:
        what = "; ".join(_say(k, there["geometry"], here["geometry"]) for k in named)
        if walls:
            what += ("; and so " if named else "") + "the walls " + ", ".join(k[6:] for k in walls)
        raise ConfigError(f"--from {from_dir}: its state comes from another chamber or other grains: {what}; a start needs "
                          "the same geometry, N and grain sizes: drop --from to pour this scene afresh, or start from a run "
                          "of this geometry")
    rest = _differing(there.get("scene", {}), here["scene"])
    if rest and not any_scene:
        what = "; ".join(_say(k, there["scene"], here["scene"]) for k in rest)
        raise ConfigError(f"--from {from_dir}: its state comes from another scene: {what}; add --from-any-scene to start "
                          "from it anyway (the geometry is the same), or drop --from to pour afresh")
    if rest:
        log(f"warning: --from {from_dir}: started from another scene ({', '.join(rest)} differ; --from-any-scene)")
