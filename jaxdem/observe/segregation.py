"""Measures of a species separation in a channel, from host-side records (numpy only).

The cleaner of Fig. 1.1 sends heavy grains to the low end (outlet A, "down", x < 0) and
light ones to the high end (outlet B, "up", x > H) (thesis Sec. 1.1); Sec. 6.2 (item 5)
plans binary runs in one chamber and in the whole channel.  These functions measure how
well a run separates S species:

* at the outlets: :func:`outlet_purity` (what comes out of each outlet) and
  :func:`recovery` (where each species goes);
* inside the channel: :func:`segregation_profile` (composition per chamber) and
  :func:`segregation_index` / :func:`segregation_matrix` (the shift of the species' mean
  axial positions).

Records: ``t`` (T,) record times; ``flow_species`` (T, S, 3) integer cumulative
per-species counts [exits up, exits down, inserted] (as the run's ``Flow``, split by
species); ``pos`` (T, N, 3), ``active`` (T, N) bool, ``species`` (N,) int in [0, S).
Counts at the outlets are taken since the first record, t[0].
"""

from __future__ import annotations

import numpy as np

OUTLETS = {"up": 0, "down": 1}  # column of flow_species


def _positive_scalar(v) -> bool:
    """Whether ``v`` is a scalar (np.isscalar) greater than 0.  The ``bool()`` keeps numpy's
    TypeGuard from narrowing ``v`` to its union of scalar types, which has no ``>``."""
    return bool(np.isscalar(v)) and bool(v > 0)


def _check_flow(t, flow_species):
    t = np.asarray(t, dtype=np.float64)
    f = np.asarray(flow_species)
    if t.ndim != 1:
        raise ValueError(f"t must have shape (T,), got {t.shape}")
    if f.ndim != 3 or f.shape[2] != 3:
        raise ValueError(f"flow_species must have shape (T, S, 3) [up, down, inserted], got {f.shape}")
    if f.shape[0] != t.shape[0]:
        raise ValueError(f"flow_species has {f.shape[0]} records but t has {t.shape[0]}; they must match")
    if t.shape[0] < 1:
        raise ValueError("t: need at least one record")
    if np.any(np.diff(t) < 0):
        raise ValueError("t must be non-decreasing")
    return t, f.astype(np.int64)


def _fractions(counts, axis):
    """counts / counts.sum(axis), NaN where the sum is 0."""
    tot = counts.sum(axis=axis, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, counts / np.where(tot > 0, tot, 1), np.nan)


def outlet_purity(t, flow_species, window):
    """Purity of each outlet: the fraction of species s among the grains that left through
    it, P_o,s = n_o,s / sum_s' n_o,s' (o = "down", "up"); NaN where none left.

    Windowed: for each record i with t[i] - t[0] >= ``window`` (time units), the window
    runs from the latest record j with t[j] <= t[i] - window to i, and n counts the exits
    between records j and i; the window's centre is (t[i] + t[j]) / 2.  Cumulative: n counts
    the exits between t[0] and t[i] (NaN at i = 0).

    Returns a dict: "centres" (M,), "down" and "up" (M, S) windowed purities, "t" (T,),
    "down_cum" and "up_cum" (T, S) cumulative purities, and "down_n", "up_n" (M,) the
    number of exits in each window."""
    t, f = _check_flow(t, flow_species)
    if not _positive_scalar(window):
        raise ValueError(f"window must be a positive time span, got {window!r}")
    end = np.flatnonzero(t - t[0] >= window * (1 - 1e-12))
    start = np.searchsorted(t, t[end] - window * (1 - 1e-12), side="right") - 1
    out = {"centres": 0.5 * (t[end] + t[start]), "t": t}
    for name, col in OUTLETS.items():
        n_win = f[end, :, col] - f[start, :, col]  # (M, S)
        n_cum = f[:, :, col] - f[0, :, col]  # (T, S)
        out[name] = _fractions(n_win, 1)
        out[name + "_n"] = n_win.sum(axis=1)
        out[name + "_cum"] = _fractions(n_cum, 1)
    return out


def recovery(t, flow_species):
    """Recovery of each species at each outlet, cumulative since t[0]: the fraction of
    species s's exits that went through outlet o, r_o,s = n_o,s / (n_up,s + n_down,s)
    (so r_up + r_down = 1); NaN before species s's first exit.

    Returns a dict: "t" (T,), "down" and "up" (T, S)."""
    t, f = _check_flow(t, flow_species)
    n = f[:, :, :2] - f[0, :, :2]  # (T, S, 2) exits since t[0]
    r = _fractions(n, 2)
    return {"t": t, "up": r[:, :, OUTLETS["up"]], "down": r[:, :, OUTLETS["down"]]}


def _check_grains(pos, active, species, n_species=None):
    pos = np.asarray(pos, dtype=np.float64)
    active = np.asarray(active)
    species = np.asarray(species)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"pos must have shape (T, N, 3), got {pos.shape}")
    if active.shape != pos.shape[:2]:
        raise ValueError(f"active must have shape (T, N) = {pos.shape[:2]} like pos, got {active.shape}")
    if active.dtype != bool:
        raise ValueError(f"active must be boolean, got dtype {active.dtype}")
    if species.shape != (pos.shape[1],):
        raise ValueError(f"species must have shape (N,) = ({pos.shape[1]},) like pos, got {species.shape}")
    if not np.issubdtype(species.dtype, np.integer) or (species.size and species.min() < 0):
        raise ValueError("species must hold non-negative integers (the species index of each grain)")
    S = int(species.max()) + 1 if species.size else 1
    if n_species is not None:
        if n_species < S:
            raise ValueError(f"n_species = {n_species} but species holds index {S - 1}")
        S = int(n_species)
    return pos, active, species, S


def segregation_profile(pos, active, species, edges, n_species=None):
    """Composition of each chamber over time: counts[t, c, s] is the number of active
    grains of species s with edges[c] <= x < edges[c + 1] (x = pos[..., 0]; grains
    outside [edges[0], edges[-1]) are not counted), concentration[t, c, s] =
    counts[t, c, s] / sum_s counts[t, c, s] (NaN in an empty chamber).  ``edges``: (k + 1,)
    increasing, e.g. :func:`jaxdem.scene.zigzag.chamber_edges`.  S = ``n_species`` or
    species.max() + 1.

    Returns a dict: "counts" (T, k, S) int, "concentration" (T, k, S), "edges" (k + 1,)."""
    pos, active, species, S = _check_grains(pos, active, species, n_species)
    edges = np.asarray(edges, dtype=np.float64)
    if edges.ndim != 1 or edges.shape[0] < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"edges must be an increasing (k + 1,) array with k >= 1, got shape {edges.shape}")
    k = edges.shape[0] - 1
    c = np.searchsorted(edges, pos[:, :, 0], side="right") - 1  # chamber of each grain (T, N)
    inside = active & (c >= 0) & (c < k)
    T = pos.shape[0]
    counts = np.zeros((T, k, S), dtype=np.int64)
    ti, ni = np.nonzero(inside)
    np.add.at(counts, (ti, c[ti, ni], species[ni]), 1)
    return {"counts": counts, "concentration": _fractions(counts, 2), "edges": edges}


def segregation_matrix(pos, active, species, x_len, n_species=None):
    """M[t, a, b] = (<x>_b - <x>_a) / (x_len / 2): the shift of species b's mean axial
    position over the active grains from species a's, in units of half the channel length
    ``x_len``; NaN where species a or b has no active grain.  Antisymmetric, M[t, a, a] = 0.

    Returns (T, S, S)."""
    pos, active, species, S = _check_grains(pos, active, species, n_species)
    if not _positive_scalar(x_len):
        raise ValueError(f"x_len must be a positive length, got {x_len!r}")
    x = pos[:, :, 0]
    onehot = (species[None, :] == np.arange(S)[:, None])  # (S, N)
    w = active[:, None, :] & onehot[None]  # (T, S, N)
    n = w.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, np.sum(np.where(w, x[:, None, :], 0.0), axis=2) / np.where(n > 0, n, 1), np.nan)
    return (mean[:, None, :] - mean[:, :, None]) / (0.5 * x_len)


def segregation_index(pos, active, species, x_len, a=0, b=1):
    """The binary segregation index S(t) = (<x>_b - <x>_a) / (x_len / 2) over the active
    grains (default a = 0, b = 1: S = (<x>_1 - <x>_0) / (x_len / 2)).

    0 for a mixed arrangement (equal mean positions); +1 when the two species, in equal
    numbers, fill the channel [0, x_len] evenly, species a the low half and species b the
    high half (-1 the other way round); +-2 is the bound, every grain piled at the ends.
    NaN at times where species a or b has no active grain.  For S species,
    :func:`segregation_matrix` gives every pair.  Returns (T,)."""
    pos, active, species, S = _check_grains(pos, active, species)
    S = max(S, a + 1, b + 1)
    return segregation_matrix(pos, active, species, x_len, n_species=S)[:, a, b]
