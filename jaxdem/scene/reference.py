"""The key reference: the markdown tables of every key (``jaxdem keys``; ``configs/README.md``
carries them), generated from :data:`~jaxdem.scene.schema.SCHEMA`, each default shown as the
loaders read it (:data:`~jaxdem.scene.schema.DEFAULTS`, :data:`~jaxdem.scene.schema.CHANNEL_DEFAULTS`)."""

from __future__ import annotations

from jaxdem.scene.schema import CHANNEL_DEFAULTS, DEFAULTS, SCHEMA


def _fmt(v):
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return f'"{v}"'
    return f"{v:g}" if isinstance(v, float) else str(v)


def shown_default(section, key):
    """The default as the reference shows it: from DEFAULTS / CHANNEL_DEFAULTS where the
    loaders read it there, else the Key's text."""
    text = SCHEMA[section][key].default
    gen = DEFAULTS.get(section, {})
    ch = CHANNEL_DEFAULTS.get(section, {})
    if key in gen:
        text = _fmt(gen[key])
    if key in ch:  # [channel] and [run] exist only in channel scenes: their default is the channel one
        text = _fmt(ch[key]) if section in ("channel", "run") else f"{text}; channel scene: {_fmt(ch[key])}"
    return text


_TITLES = {
    "": "Top-level sections of a general scene file",
    "materials": "`[[materials]]` (array of tables; n_materials = its length)",
    "walls": "`[[walls]]` (array of tables)",
    "walls.motion": "`walls.motion` (inline table: `motion = {A = .., nu = .., direction = [..]}`)",
    "drive": "`[drive]` (needed when `scene.frame = \"drive\"`)",
    "particles.generate": "`particles.generate` (inline table or `[particles.generate]`)",
    "channel file": "Top-level sections of a channel scene file (one with `[channel]`)",
    "channel": "`[channel]` (channel scene files: the builder)",
    "run": "`[run]` (channel scene files: the flow measurement)",
    "species": "`[[species]]` (channel scene files: the grains of a mixture; array of tables, one per species)",
    "sweep": "`[sweep]` (sweep files: a channel scene file plus the axes; each a list of values)",
    "critical": "`[critical]` (channel scene files: the critical-frequency search, `jaxdem critical`)",
    "design": "`[design]` (channel scene files of a mixture: the design search, `jaxdem design`)",
}


def key_reference() -> str:
    """The key reference (markdown tables) generated from :data:`SCHEMA`."""
    out = []
    for sec, keys in SCHEMA.items():
        out.append(f"### {_TITLES.get(sec, f'`[{sec}]`')}\n")
        out.append("| key | type | default | units | meaning |")
        out.append("|---|---|---|---|---|")
        for k, v in keys.items():
            kp = f"{sec}.{k}" if sec and sec != "channel file" else k
            cells = [f"`{kp}`", v.type, shown_default(sec, k), v.units or "-", v.doc]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append("")
    return "\n".join(out)
