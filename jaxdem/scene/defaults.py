"""The default values the scene readers use: :data:`DEFAULTS` for every scene and
:data:`CHANNEL_DEFAULTS`, what a channel scene uses instead (the thesis's constants).
:mod:`jaxdem.scene.schema` documents every key and shows these values in the key reference."""

from __future__ import annotations

from typing import cast

#: Default values read by the loaders, for every scene.
DEFAULTS = {
    "critical": {"bracket_hz": [4.0, 12.0], "tol_hz": 0.1, "level": 0.95, "strategy": "adaptive", "walkers": 2,
                 "grid_points": 9, "window": 50.0, "warm": 20.0, "trust_hz": 1.0, "observable": "rhat",
                 "max_time": 20000.0, "min_samples": 6, "mode": "auto", "workers": 0,
                 "species": None},
    "design": {"objective": "contrast", "seeds": 3, "budget": 3000.0, "min_throughput": 0.0, "level": 0.95},
    "guard": {"max_overlap": 0.05},
    "contact": {"normal": "hertz", "damping": "dashpot", "tangential": "viscous", "clamp_normal": True, "onset": "touch",
                "kernel": "auto", "wall_model": "flat", "wall_lever": "contact", "poisson": 0.3, "k_n": 1e5,
                "gamma_n": 0.0, "e": 1.0, "A_visc": 0.0, "epsilon": 1.0,
                "gamma_t": 0.0, "mu": 0.0, "k_t": 0.0},
}
#: What a channel scene uses instead: the thesis's set-up and constants for soft 3.2 mm grains
#: (Hertz K = 1e5, gamma_n = 15, gamma_t = 7.5, mu = 0.5; README, "Contact defaults").
CHANNEL_DEFAULTS = {
    # dt 8e-4: with the second-order contact onset the baseline's R_net at 8e-4 is
    # within 0.6 s.e. of 5e-4's over 5 seeds (experiments/dt_study.py)
    "scene": {"name": "micro_sorter", "dt": 8e-4, "duration": 300.0, "frame": "drive"},
    "contact": {"gamma_n": 15.0, "e": 0.7, "gamma_t": 7.5, "mu": 0.5, "k_t": 2e4, "wall_model": "virtual_grain"},
    "channel": {"kind": "micro_sorter", "U": 30.0, "L": 8.0, "phi_deg": 30.0, "theta_deg": 1.0, "A": 2.0,
                "wall_height": 6.0, "lid": True, "side_walls": "finite", "shoulders": False, "n_candidates": 16, "max_insert": 4},
    # the drive's ordinary hardest impacts overlap the thesis's soft grains by 5.0 to 5.1 % of d
    # (walls at 10 to 14 Hz, in chains, small and flat grains): 8 % stops only what is not ordinary
    "guard": {"max_overlap": 0.08},
    "run": {"warmup": 100.0, "record_interval": 0.5, "chunk_time": 10.0, "pour_ke": 1e-4,
            "pour_max_time": 80.0, "progress": True, "trajectory": "none", "trajectory_interval": 1.0},
}


#: Keys added after pours were cached and states saved: at these values they are left out of
#: the pour's cache key and the ``--from`` fingerprint, so that the older ones still match.
SILENT_DEFAULTS = {("channel", "side_walls"): "finite", ("channel", "shoulders"): False, ("contact", "wall_lever"): "contact"}


#: keys that choose how a result is computed, not what it is: never in cache keys or
#: fingerprints (the fused and the XLA pair passes agree to round-off, so a pour, a
#: checkpoint or a search made with one carries on with the other)
EXECUTION_KEYS = {("contact", "kernel")}


def silent(section, key, value) -> bool:
    """Whether ``section.key = value`` is left out of cache keys and fingerprints."""
    return (section, key) in EXECUTION_KEYS or SILENT_DEFAULTS.get((section, key), object()) == value


def without_execution_keys(cfg: dict) -> dict:
    """``cfg`` less its :data:`EXECUTION_KEYS` (what a resume fingerprint records)."""
    return {s: {k: v for k, v in sec.items() if (s, k) not in EXECUTION_KEYS} if isinstance(sec, dict) else sec
            for s, sec in cfg.items()}


def default(section, key, channel=False):
    """The default value of ``section.key`` (a channel scene's when ``channel``)."""
    if channel and key in CHANNEL_DEFAULTS.get(section, {}):
        return CHANNEL_DEFAULTS[section][key]
    return DEFAULTS[section][key]


def default_num(section, key, channel=False) -> float:
    """:func:`default` of a number key (its default in the tables is an int or a float)."""
    return cast(float, default(section, key, channel))
