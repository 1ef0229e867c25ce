"""The zigzag ("Christmas tree") channel of Fig. 1.1: k micro-sorter chambers in a row.

The thesis conjectures (Sec. 1.1) that the industrial cleaner's zigzag profile is a
concatenation of trapezoidal micro-sorters (Fig. 5.1), and lists the "shifted Christmas
tree" among the future work (Sec. 6.2, item 4).  Coordinates as in
:mod:`jaxdem.scene.geometry`: x along the channel (the low end, outlet A, at x = 0; the high
end, outlet B, at x = k Hc), y across it, z normal to the base; every tooth narrows
towards -x, so gravity (-g sin(theta), 0, -g cos(theta)) pulls down each chamber's taper.

Both variants have one chamber length Hc = (U - L) / (2 tan(phi)) and, per side, a
sawtooth half width that grows from L/2 to U/2 along each tooth, then steps back to L/2
at a transverse "shoulder" (a vertical quad in a plane x = const):

* ``"tree"``: both sides in phase.  Chamber j spans x in [j Hc, (j+1) Hc] and
  |y| < L/2 + (x - j Hc) tan(phi); shoulders at x = j Hc, j = 1..k-1, on each side.
* ``"shifted"``: the left (-y) side as in the tree; the right (+y) side's teeth start at
  x = (j + 1/2) Hc: its half width is L/2 + ((x - Hc/2) mod Hc) tan(phi).  The right
  side so has two partial teeth, [0, Hc/2] (from (U + L)/4 up to U/2) and
  [(k - 1/2) Hc, k Hc] (from L/2 up to (U + L)/4), and k - 1 whole ones between, with
  shoulders at x = (j + 1/2) Hc, j = 0..k-1.  The channel still spans x in [0, k Hc],
  open at both ends, and its base area is still (U + L) k Hc / 2.

Wall names: ``base``, ``lid``; ``side+.j`` / ``side-.j`` is the j-th slanted piece of a
side counted from x = 0, and ``shoulder+.j`` / ``shoulder-.j`` the shoulder at the
narrow start of ``side+.j`` / ``side-.j`` (the tree: piece j is chamber j, its shoulder
at x = j Hc; the shifted right side: piece 0 is the partial tooth at x = 0, piece j >= 1
starts at (j - 1/2) Hc, piece k is the partial tooth at the far end).
"""

from __future__ import annotations

import math

import numpy as np

from jaxdem.engine import walls as wl
from jaxdem.engine.spec import ExitSpec
from jaxdem.scene import geometry as geo

VARIANTS = ("tree", "shifted")
_SHIFT = {"tree": 0.0, "shifted": 0.5}  # the right side's tooth offset, in chamber lengths


def _pieces(k, Hc, L, t, offset):
    """One side's slanted pieces [(xa, xb, wa, wb)] (half width from wa at xa to wb at xb)
    for teeth starting at x = offset + m Hc; each piece after the first starts at a
    shoulder (the width steps from U/2 back to L/2 there)."""
    starts = [offset + m * Hc for m in range(k + 1) if 0.0 < offset + m * Hc < k * Hc * (1 - 1e-12)]
    cuts = [0.0] + starts + [k * Hc]
    out = []
    for j, (xa, xb) in enumerate(zip(cuts[:-1], cuts[1:])):
        wa = 0.5 * L + ((Hc - offset) * t if j == 0 and offset > 0 else 0.0)
        out.append((xa, xb, wa, wa + (xb - xa) * t))
    return out


def _sides(variant, k, Hc, L, t):
    """{-1: the left side's pieces, +1: the right side's}."""
    return {-1: _pieces(k, Hc, L, t, 0.0), +1: _pieces(k, Hc, L, t, _SHIFT[variant] * Hc)}


def _min_half_width(pieces, a, b):
    """Smallest half width of one side over x in [a, b] (clipped to the channel); the
    width grows along each piece, so each piece's smallest is at its left end in [a, b]."""
    a, b = max(a, pieces[0][0]), min(b, pieces[-1][1])
    return min(wa + (max(xa, a) - xa) * (wb - wa) / (xb - xa) for xa, xb, wa, wb in pieces if xb >= a and xa <= b)


def _segments(sides):
    """Top-view wall segments [(name, (xa, ya), (xb, yb), sign)], each side in +x order
    (the right side first, as micro_sorter lists its walls)."""
    out = []
    for sgn in (+1, -1):
        s = "+" if sgn > 0 else "-"
        pieces = sides[sgn]
        for j, (xa, xb, wa, wb) in enumerate(pieces):
            if j > 0:
                out.append((f"shoulder{s}.{j}", (xa, sgn * pieces[j - 1][3]), (xa, sgn * wa), sgn))
            out.append((f"side{s}.{j}", (xa, sgn * wa), (xb, sgn * wb), sgn))
    return out


def _quad(a, b, sgn, h, name):
    """The vertical quad over the top-view segment a -> b, vertices ordered as
    micro_sorter's side walls (so a k = 1 tree reproduces its walls exactly)."""
    (xa, ya), (xb, yb) = a, b
    if sgn > 0:
        pts = [(xa, ya, 0.0), (xb, yb, 0.0), (xb, yb, h), (xa, ya, h)]
    else:
        pts = [(xa, ya, 0.0), (xa, ya, h), (xb, yb, h), (xb, yb, 0.0)]
    return wl.polygon(pts, name=name)


def _segment_distance(x, y, a, b):
    """Distance from the points (x, y) to the segment a-b (top view), vectorised."""
    (xa, ya), (xb, yb) = a, b
    ex, ey = xb - xa, yb - ya
    s = np.clip(((x - xa) * ex + (y - ya) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
    return np.hypot(x - xa - s * ex, y - ya - s * ey)


def half_widths(channel, x):
    """(w_minus, w_plus): the distances from the axis y = 0 to the left (-y) and right (+y)
    side walls of a zigzag channel at axial positions x (vectorised; at a shoulder's own x
    either value)."""
    if channel.chamber_H is None or channel.name not in ("zigzag_tree", "zigzag_shifted"):
        raise ValueError(f"half_widths: channel {channel.name!r} is not a zigzag channel (jaxdem.scene.zigzag)")
    Hc, t = channel.chamber_H, math.tan(channel.phi)
    off = _SHIFT[channel.name[len("zigzag_"):]] * Hc
    return _half_width(x, 0.0, Hc, channel.L, t), _half_width(x, off, Hc, channel.L, t)


def _half_width(x, offset, Hc, L, t):
    """The sawtooth L/2 + ((x - offset) mod Hc) tan(phi)."""
    return 0.5 * L + np.mod(np.asarray(x, dtype=np.float64) - offset, Hc) * t


def chamber_edges(channel) -> np.ndarray:
    """The k + 1 x edges of the chambers, j Hc for j = 0..k (for a shifted channel, the
    left side's teeth); [0, H] for a one-chamber channel of :mod:`jaxdem.scene.geometry`."""
    if channel.chamber_H is None:
        return np.array([0.0, float(channel.H)])
    return np.arange(channel.k + 1) * float(channel.chamber_H)


def _feed_clearance(sides, lo, hi, phi, A, R):
    """How far (in y) the lab-fixed block lo..hi stays inside the room a grain of radius R
    has at the worst phase of the vibration +-A: min over both sides of
    (w_min - R / cos(phi)) - (|y| + A), w_min the side's smallest half width over the block's
    x range widened by R (so a shoulder within R of the block in x counts with its narrow
    side).  Negative: some grain centre of the block comes closer than R to a wall."""
    a, b = lo[0] - R, hi[0] + R
    c = R / max(math.cos(phi), 1e-9)
    right = _min_half_width(sides[+1], a, b) - c - (hi[1] + abs(A))
    left = _min_half_width(sides[-1], a, b) - c - (-lo[1] + abs(A))
    return min(right, left)


def _default_feed(sides, H, h, phi, A, R):
    """The default feed: x in [H/2 - 3.5, H/2 + 3.5] (clipped to [0, H]), y in
    [-w, w] with w = min(4, the clearance of _feed_clearance), z in [1.5, 4.5] (lowered
    to h - R under a low lid); as geometry.default_insertion for one chamber."""
    x_lo, x_hi = max(H / 2 - 3.5, 0.0), min(H / 2 + 3.5, H)
    z_hi = min(4.5, h - R)
    z_lo = min(max(1.5, R), z_hi)
    half = min(4.0, _feed_clearance(sides, (x_lo, 0.0, z_lo), (x_hi, 0.0, z_hi), phi, A, R) - 1e-6)
    if half <= 0:
        raise ValueError(
            f"channel: no feed block fits at the centre x = {H / 2:.4g}: the narrowest half width there minus "
            f"R/cos(phi) (R = {R}) and the amplitude A = {A} leaves no room; give channel.insert_lo/insert_hi, "
            "reduce A, or widen L"
        )
    return (x_lo, -half, z_lo), (x_hi, half, z_hi)


def _check_feed(sides, lo, hi, H, h, phi, A, R):
    """Raise if the lab-fixed block comes closer than R to a wall at some phase."""
    if any(b < a for a, b in zip(lo, hi)):
        raise ValueError(f"channel.insert_lo/insert_hi: need insert_lo <= insert_hi in each coordinate, got {lo}, {hi}")
    if lo[0] < 0 or hi[0] > H:
        raise ValueError(f"channel.insert_lo/insert_hi: x in [{lo[0]}, {hi[0]}] leaves the channel [0, {H:.4g}]")
    clear = _feed_clearance(sides, lo, hi, phi, A, R)
    if clear < -1e-9:
        raise ValueError(
            f"channel.insert_lo/insert_hi: with the amplitude A = {A} the block y in [{lo[1]}, {hi[1]}] reaches "
            f"{-clear:.3g} past the room a grain of radius R = {R} has between the side walls and shoulders over "
            f"x in [{lo[0]}, {hi[0]}] (a shoulder within R in x counts with its narrow side); narrow the block in y "
            "or move it into a chamber's wide end"
        )
    if lo[2] < R or hi[2] > h - R:
        raise ValueError(f"channel.insert_lo/insert_hi: z must stay within [{R}, {h - R}] (R = {R}, wall height {h})")


def zigzag_channel(
    k=10,
    U=30.0,
    L=8.0,
    phi_deg=30.0,
    theta_deg=1.0,
    H=None,
    variant="tree",
    wall_height=6.0,
    lid=True,
    insert_lo=None,
    insert_hi=None,
    n_candidates=16,
    max_insert=4,
    g=1.0,
    A=2.0,
    R=0.5,
) -> geo.Channel:
    """The zigzag channel of Fig. 1.1: k micro-sorter chambers (Fig. 5.1) in a row.

    ``H`` is one chamber's length (default (U - L)/(2 tan(phi)); if given, U follows, as in
    :func:`jaxdem.scene.geometry.micro_sorter`); the returned Channel's ``H`` is the whole
    length k Hc between the outlets and ``chamber_H`` = Hc.  ``variant``: "tree" or
    "shifted" (module docstring).  Walls: the base, the side pieces and shoulders
    (vertical, of height ``wall_height``) and, if ``lid``, a lid at z = wall_height.
    Exits at x < 0 (down, outlet A) and x > k Hc (up, outlet B).  The feed (re-insertion)
    block is fixed in the lab, by default over the channel centre x = k Hc / 2
    (:func:`_default_feed`); default or given, it must keep a grain of radius ``R`` (the
    largest in the mixture) clear of every wall at both extreme phases +-A.
    """
    if not (isinstance(k, (int, np.integer)) and k >= 1):
        raise ValueError(f"channel.k must be a whole number >= 1, got {k!r}")
    if variant not in VARIANTS:
        raise ValueError(f"channel.variant = {variant!r}: choose one of {VARIANTS}")
    phi = math.radians(phi_deg)
    theta = math.radians(theta_deg)
    if not 0 < phi < math.pi / 2:
        raise ValueError(f"channel.phi_deg must be in (0, 90) for a zigzag (its teeth are tapered), got {phi_deg}")
    if not R > 0:
        raise ValueError(f"channel: the grain radius R must be > 0, got {R}")
    if H is None:
        Hc = geo.sorter_length(U, L, phi)
    else:
        Hc = float(H)
        U = geo.upper_width_for_length(Hc, L, phi)
    if not (Hc > 0 and L > 0 and U > L):
        raise ValueError(f"channel: need H > 0, L > 0 and U > L, got H={Hc}, L={L}, U={U}")
    k = int(k)
    t = math.tan(phi)
    h = float(wall_height)
    Ht = k * Hc
    sides = _sides(variant, k, Hc, L, t)
    segs = _segments(sides)
    walls = [wl.plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), name="base")]
    walls += [_quad(a, b, sgn, h, name) for name, a, b, sgn in segs]
    if lid:
        walls.append(wl.plane((0.0, 0.0, h), (0.0, 0.0, -1.0), name="lid"))
    if insert_lo is None or insert_hi is None:
        d_lo, d_hi = _default_feed(sides, Ht, h, phi, A, R)
        insert_lo = insert_lo or d_lo
        insert_hi = insert_hi or d_hi
    insert_lo, insert_hi = tuple(map(float, insert_lo)), tuple(map(float, insert_hi))
    _check_feed(sides, insert_lo, insert_hi, Ht, h, phi, A, R)
    exits = ExitSpec(axis=0, lo=0.0, hi=float(Ht), insert_lo=insert_lo, insert_hi=insert_hi,
                     n_candidates=n_candidates, max_insert=max_insert)
    W = U / 2 + 1.0
    margin = 2.0
    domain_lo = (-margin, -W - 4.0, -1.0)
    # without a lid a thrown grain may rise above the walls: the domain's top leaves it one more wall height
    domain_hi = (Ht + margin, W + 4.0, (h if lid else 2 * h) + 1.0)
    gravity = (-g * math.sin(theta), 0.0, -g * math.cos(theta))
    off = _SHIFT[variant] * Hc

    def footprint(x, y, inset=0.0):
        """Inside the channel (0 < x < k Hc, between the side profiles) and farther than
        ``inset`` from the two open ends and from every side piece and shoulder."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        ok = (x > inset) & (x < Ht - inset)
        ok &= (y < _half_width(x, off, Hc, L, t)) & (-y < _half_width(x, 0.0, Hc, L, t))
        if inset > 0:
            for _, a, b, _ in segs:
                ok &= _segment_distance(x, y, a, b) > inset
        return ok

    ch = geo.Channel(
        name=f"zigzag_{variant}", walls=walls, exits=exits, domain_lo=domain_lo, domain_hi=domain_hi,
        gravity=gravity, vib_direction=(0.0, 1.0, 0.0), U=float(U), L=float(L), H=float(Ht), phi=phi,
        theta=theta, wall_height=h, footprint=footprint, k=k, chamber_H=float(Hc),
    )
    return ch
