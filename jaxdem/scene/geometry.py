"""Scene geometries: the vibrated micro-sorter chamber and the channels of Secs. 4.3-4.4.

Coordinates (the micro-sorter, thesis Fig. 5.1): the channel axis x runs from the
narrow end (width L, at x = 0) to the wide end (width U, at x = H); y runs across the
channel; z is normal to the flat base.  Side walls: y = +-(L/2 + x tan(phi)), so
H = (U - L) / (2 tan(phi)).  The channel is inclined by theta with the narrow end lower,
so in the channel frame gravity is (-g sin(theta), 0, -g cos(theta)).  A grain whose
centre crosses x < 0 exits "down", one that crosses x > H exits "up".

Every builder returns a :class:`Channel`: its walls, its exits, its insertion volume, its
domain and its gravity.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from jaxdem.engine import walls as wl
from jaxdem.engine.spec import ExitSpec


@dataclass
class Channel:
    """What a geometry builder returns (all lengths in grain diameters)."""

    name: str
    walls: list  # of (WallSpec, WallParams)
    exits: ExitSpec | None
    domain_lo: tuple
    domain_hi: tuple
    gravity: tuple
    vib_direction: tuple
    U: float
    L: float
    H: float
    phi: float  # radians
    theta: float  # radians
    wall_height: float
    footprint: Callable | None = field(repr=False, default=None)  # (x, y) -> inside, for pouring
    k: int = 1  # chambers in a row (jaxdem.scene.zigzag); H is then the whole length
    chamber_H: float | None = None  # length of one chamber (jaxdem.scene.zigzag)

    @property
    def area(self) -> float:
        """Area of the base between the side walls: (U + L) H / 2."""
        return 0.5 * (self.U + self.L) * self.H


def half_width(x, L, phi):
    """Half width of the chamber at axial position x: L/2 + x tan(phi)."""
    return 0.5 * L + x * math.tan(phi)


def sorter_length(U, L, phi):
    """H = (U - L) / (2 tan(phi)) (Fig. 5.1)."""
    if phi <= 0:
        raise ValueError("channel.phi_deg must be > 0 to derive H from U and L; give H for a parallel channel")
    return (U - L) / (2.0 * math.tan(phi))


def area_fraction(N, U, L, phi, sigma=1.0, H=None):
    """eta = N pi sigma^2 tan(phi) / (U^2 - L^2) (eq. 5.4); for phi = 0 (parallel channel of
    width L and length H) eta = N pi sigma^2 / (4 L H)."""
    if phi > 0:
        return N * math.pi * sigma**2 * math.tan(phi) / (U**2 - L**2)
    if H is None:
        raise ValueError("area_fraction: a parallel channel (phi = 0) needs its length H")
    return N * math.pi * sigma**2 / (4.0 * L * H)


def n_for_area_fraction(eta, U, L, phi, sigma=1.0, H=None):
    """Inverse of :func:`area_fraction`, rounded to the nearest whole grain."""
    one = area_fraction(1, U, L, phi, sigma, H)
    return int(round(eta / one))


def upper_width_for_length(H, L, phi):
    """U that keeps the chamber length H at taper phi: U = L + 2 H tan(phi) (Table 5.2)."""
    return L + 2.0 * H * math.tan(phi)


def default_insertion(H, L=8.0, phi=0.0, A=2.0, R=0.5):
    """The default lab-frame insertion block over the middle of the base:
    x in [H/2 - 3.5, H/2 + 3.5], y in [-4, 4], z in [1.5, 4.5].

    The block is fixed in the lab while the channel moves by +-A across it, so in a
    channel narrower than the block plus the amplitude (the parallel channel, L = 8 at
    A = 2) y is narrowed to keep a grain radius clear of the walls at every phase."""
    x_lo = max(H / 2 - 3.5, 0.0)
    clear = (half_width(x_lo, L, phi) - R / max(math.cos(phi), 1e-9)) - abs(A) - 1e-6
    half = min(4.0, clear)
    if half <= 0:
        raise ValueError(
            f"channel: no insertion block fits: at x = {x_lo:.3g} the half width {half_width(x_lo, L, phi):.3g} "
            f"minus the amplitude channel.A = {A} leaves no room; give channel.insert_lo/insert_hi or reduce channel.A"
        )
    return (H / 2 - 3.5, -half, 1.5), (H / 2 + 3.5, half, 4.5)


def check_insertion(lo, hi, L, phi, A, H, wall_height, R=0.5):
    """Raise if the lab-fixed block leaves the chamber at some phase of the vibration."""
    for x in (lo[0], hi[0]):
        if x < 0 or x > H:
            raise ValueError(f"channel.insert_lo/insert_hi: x = {x} lies outside the chamber [0, {H:.4g}]")
        room = half_width(x, L, phi) - R / max(math.cos(phi), 1e-9)
        ymax = max(abs(lo[1]), abs(hi[1])) + abs(A)
        if ymax > room + 1e-9:
            raise ValueError(
                f"channel.insert_lo/insert_hi: the block reaches |y| = {ymax:.3g} (with the amplitude A = {A}) at "
                f"x = {x:.3g}, but grains fit only up to |y| = {room:.3g}; narrow the block in y"
            )
    if lo[2] < R or hi[2] > wall_height - R:
        raise ValueError(f"channel.insert_lo/insert_hi: z must stay within [{R}, {wall_height - R}]")


def micro_sorter(
    U=30.0,
    L=8.0,
    phi_deg=30.0,
    theta_deg=1.0,
    H=None,
    wall_height=6.0,
    lid=True,
    insert_lo=None,
    insert_hi=None,
    n_candidates=16,
    max_insert=4,
    g=1.0,
    A=2.0,
    R=0.5,
    side_walls="finite",
    shoulders=False,
):
    """One trapezoidal chamber of the zigzag channel (Fig. 5.1).

    H defaults to (U - L)/(2 tan(phi)); if H is given, U follows from it (Table 5.2 keeps
    H fixed as phi varies) unless phi = 0, the parallel channel of width L.
    Walls: the base (plane z = 0), two slanted side walls (rectangles from x = 0 to H, of
    height ``wall_height``; with ``side_walls = "planes"`` the planes of those rectangles,
    which go on past both ends, as a LAMMPS deck's ``wall/gran/region plane``) and, if
    ``lid``, a lid plane at z = wall_height (the thesis does not say; a lid keeps grains
    thrown high at large amplitude inside; without one, the domain's top is a wall height
    above the walls, where a thrown grain stops the run by the domain guard).
    ``shoulders``: two transverse walls across the wide end, x = H, from |y| = L/2 to U/2
    (the next chamber's shoulders in a tree chain, :mod:`jaxdem.scene.zigzag`), so that a
    grain leaves upward only through a neck of width L.
    Exits at x < 0 (down) and x > H (up); re-insertion into the lab-frame block
    ``insert_lo..insert_hi`` (default: :func:`default_insertion`, which needs the
    vibration amplitude ``A`` the block must stay clear of, by the largest grain radius
    ``R``).
    """
    phi = math.radians(phi_deg)
    theta = math.radians(theta_deg)
    if H is None:
        H = sorter_length(U, L, phi)
    elif phi > 0:
        U = upper_width_for_length(H, L, phi)
    else:
        U = L
    if not (H > 0 and L > 0 and U >= L):
        raise ValueError(f"channel: need H > 0, L > 0 and U >= L, got H={H}, L={L}, U={U}")
    t = math.tan(phi)
    h = wall_height
    # side walls: y = +-(L/2 + x tan phi), from x = 0 to x = H, z from 0 to h
    pts_r = [(0.0, L / 2, 0.0), (H, L / 2 + H * t, 0.0), (H, L / 2 + H * t, h), (0.0, L / 2, h)]
    pts_l = [(0.0, -L / 2, 0.0), (0.0, -L / 2, h), (H, -L / 2 - H * t, h), (H, -L / 2 - H * t, 0.0)]
    if side_walls == "planes":  # inward normals (tan phi, -+1) / |.|: a grain inside sees d > 0
        c = math.cos(phi)
        sides = [wl.plane((0.0, L / 2, 0.0), (t * c, -c, 0.0), name="side+"),
                 wl.plane((0.0, -L / 2, 0.0), (t * c, c, 0.0), name="side-")]
    elif side_walls == "finite":
        sides = [wl.polygon(pts_r, name="side+"), wl.polygon(pts_l, name="side-")]
    else:
        raise ValueError(f"side_walls must be 'finite' or 'planes', got {side_walls!r}")
    walls = [wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), name="base"), *sides]
    if shoulders:
        if not U > L:
            raise ValueError(f"shoulders need a wide end: U = {U} must exceed L = {L}")
        # vertices ordered as the side walls' (and the zigzag's shoulders), facing -x into the chamber
        walls += [wl.polygon([(H, U / 2, 0.0), (H, L / 2, 0.0), (H, L / 2, h), (H, U / 2, h)], name="shoulder+"),
                  wl.polygon([(H, -U / 2, 0.0), (H, -U / 2, h), (H, -L / 2, h), (H, -L / 2, 0.0)], name="shoulder-")]
    if lid:
        walls.append(wl.plane((0.0, 0.0, h), (0.0, 0.0, -1.0), name="lid"))
    if insert_lo is None or insert_hi is None:
        d_lo, d_hi = default_insertion(H, L, phi, A, R)
        insert_lo = insert_lo or d_lo
        insert_hi = insert_hi or d_hi
    check_insertion(insert_lo, insert_hi, L, phi, A, H, h, R)
    exits = ExitSpec(axis=0, lo=0.0, hi=float(H), insert_lo=tuple(map(float, insert_lo)),
                     insert_hi=tuple(map(float, insert_hi)), n_candidates=n_candidates, max_insert=max_insert)
    W = U / 2 + 1.0
    margin = 2.0
    domain_lo = (-margin, -W - 4.0, -1.0)
    # without a lid a thrown grain may rise above the walls: the domain's top leaves it one more wall height
    domain_hi = (H + margin, W + 4.0, (h if lid else 2 * h) + 1.0)
    gravity = (-g * math.sin(theta), 0.0, -g * math.cos(theta))

    def footprint(x, y, inset=0.0):
        return (x > inset) & (x < H - inset) & (np.abs(y) < 0.5 * L + x * t - inset / max(math.cos(phi), 1e-9))

    return Channel(
        name="micro_sorter", walls=walls, exits=exits, domain_lo=domain_lo, domain_hi=domain_hi,
        gravity=gravity, vib_direction=(0.0, 1.0, 0.0), U=float(U), L=float(L), H=float(H), phi=phi,
        theta=theta, wall_height=h, footprint=footprint,
    )


def parallel_channel(L=8.0, H=19.05, theta_deg=0.0, **kw):
    """The parallel channel of Sec. 4.3: width L, length H, open at both ends; vibrated
    across (along y).  (phi = 0 micro-sorter.)"""
    ch = micro_sorter(U=L, L=L, phi_deg=0.0, theta_deg=theta_deg, H=H, **kw)
    ch.name = "parallel_channel"
    return ch


def inclined_channel(L=8.0, H=19.05, theta_deg=4.0, **kw):
    """The inclined parallel channel of Sec. 4.4 (Blair & Kudrolli 2003): vibrated along
    the incline (x), not across it."""
    ch = micro_sorter(U=L, L=L, phi_deg=0.0, theta_deg=theta_deg, H=H, **kw)
    ch.name = "inclined_channel"
    ch.vib_direction = (1.0, 0.0, 0.0)
    return ch


def pour_lattice(channel: Channel, n, spacing=1.1, z0=0.6, seed=0, jitter=0.05, R=0.5):
    """Lattice positions above the base, inside the footprint (Fig. 3.11): layers at
    z0, z0 + spacing, ... until n grains are placed.  ``R``: the largest grain radius (the
    sites keep R + 0.1 from the walls; give spacing >= 2.2 R)."""
    rng = np.random.default_rng(seed)
    c = R + 0.1
    xs = np.arange(c, channel.H - c + 1e-9, spacing)
    Wmax = channel.U / 2
    ys = np.arange(-Wmax + c, Wmax - c + 1e-9, spacing)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    assert channel.footprint is not None, f"channel {channel.name!r} has no footprint to pour into"
    ok = channel.footprint(X, Y, inset=c)
    layer = np.stack([X[ok], Y[ok]], axis=1)
    if len(layer) == 0:
        raise ValueError("pour_lattice: the channel footprint holds no lattice site")
    n_layers = -(-n // len(layer))
    top = z0 + (n_layers - 1) * spacing
    if top > channel.wall_height - c:
        raise ValueError(
            f"pour_lattice: {n} grains need {n_layers} layers up to z = {top:.2f}, above the walls "
            f"(height {channel.wall_height}); raise channel.wall_height or lower N"
        )
    pts = [np.column_stack([layer, np.full(len(layer), z0 + k * spacing)]) for k in range(n_layers)]
    pos = np.concatenate(pts)[:n]
    pos[:, :2] += rng.uniform(-jitter, jitter, (n, 2))
    return pos
