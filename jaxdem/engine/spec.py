"""The static scene spec and the dynamic parameters.

The rule for which is which (see DESIGN.md):

* :class:`SceneSpec` holds everything that changes the *shape* or the *code* of the
  computation: which laws, friction and rotation on or off, the walls' kinds, the
  particle capacity, the neighbour mode, the dtype.  It is frozen and hashable and is
  the static argument of every jitted function.  Changing it recompiles.
* :class:`Params` holds every number a sweep may vary or differentiate: dt, gravity,
  material constants, the walls' geometry and motion, the drive (frequency ``nu``,
  amplitude ``A``) and the seed.  It is a pytree of arrays; changing a value never
  recompiles (tested in ``tests/test_implementation.py``).

Units are dimensionless: grain diameter d = 1, grain mass m = 1, g = 1, so one time
unit is sqrt(d/g) (about 0.018 s for the thesis's 3.2 mm grains; see
:mod:`jaxdem.scene` for ``time_unit_s``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

import jax.numpy as jnp
import numpy as np

from jaxdem.engine.arraytypes import Array, Float, PairConstant, PairIn, PerMaterialIn, Sequence, UInt32, Vec3In
from jaxdem.engine.backend import require_x64
from jaxdem.engine.kernels.laws import unsupported
from jaxdem.engine.pytree import PyTreeNode, on_host, put, pytree_dataclass

NORMAL_LAWS = ("hertz", "linear", "wca")
DAMPING_LAWS = ("none", "dashpot", "dashpot_e", "tsuji", "brilliantov")
TANGENTIAL_LAWS = ("none", "viscous", "history")
NEIGHBOR_MODES = ("auto", "cell", "all_pairs")
FRAMES = ("lab", "drive")
ONSETS = ("touch", "step")
WALL_MODELS = ("flat", "virtual_grain")
WALL_LEVERS = ("contact", "radius")
WALL_KINDS = ("plane", "polygon")
DTYPES = ("float32", "float64")
KERNELS = ("xla", "fused")

AUTO_ALL_PAIRS_MAX_N = 48  # below it `neighbor="auto"` takes all pairs (the cell list wins from N ~ 64)


@dataclass(frozen=True)
class WallSpec:
    """Static description of one wall.

    kind: ``"plane"`` (infinite, one-sided: its normal points into the domain) or
      ``"polygon"`` (a finite, planar, convex polygon; two-sided).
    n_vertices: number of polygon vertices (0 for a plane).
    moving: whether the wall follows its own prescribed motion (Params.walls[k]).
    material: material index of the wall (default: the grains' material 0).
    rectangle: a 4-vertex polygon whose edges meet at right angles (set by
      :func:`jaxdem.engine.walls.polygon`): its closest point is a clamp in the rectangle's own
      axes, not a search over edges.  Params that change its vertices must keep it one.
    """

    kind: str = "plane"
    n_vertices: int = 0
    moving: bool = False
    material: int = 0
    name: str = ""
    rectangle: bool = False


@dataclass(frozen=True)
class ExitSpec:
    """Open ends along one axis, with masked re-insertion (static).

    A grain whose centre crosses coordinate ``axis`` below ``lo`` exits "down", above
    ``hi`` "up".  It is counted, masked out, and re-inserted at a random free spot in the
    lab-frame block ``insert_lo..insert_hi`` (at rest in the lab frame), drawing
    ``n_candidates`` candidate points; at most ``max_insert`` grains are placed per step
    (the rest wait, masked out, and try again next step).  ``feed_rate`` (grains per
    time unit, None: no limit) caps the insertions: by time t at most floor(feed_rate t)
    grains have been inserted in all (the feed of the zigzag channel).
    """

    axis: int = 0
    lo: float = 0.0
    hi: float = 1.0
    insert_lo: tuple = (0.0, 0.0, 0.0)
    insert_hi: tuple = (1.0, 1.0, 1.0)
    n_candidates: int = 16
    max_insert: int = 4
    feed_rate: float | None = None

    def __post_init__(self):
        if self.feed_rate is not None and not self.feed_rate > 0:
            raise ValueError(f"exits.feed_rate must be > 0 grains per time unit (or None: no limit), got {self.feed_rate}")
        if self.axis not in (0, 1, 2):
            raise ValueError(f"exits.axis must be 0, 1 or 2, got {self.axis}")
        if not self.hi > self.lo:
            raise ValueError(f"exits.hi ({self.hi}) must exceed exits.lo ({self.lo})")
        if any(h <= l for l, h in zip(self.insert_lo, self.insert_hi)):
            raise ValueError(f"exits.insert_hi {self.insert_hi} must exceed exits.insert_lo {self.insert_lo}")
        if self.n_candidates < 1 or self.max_insert < 1:
            raise ValueError("exits.n_candidates and exits.max_insert must be >= 1")


@dataclass(frozen=True)
class SceneSpec:
    """Static, hashable description of a scene: the jit static argument.

    n: particle capacity (arrays are never resized; see State.active).
    normal / damping / tangential: names from :mod:`jaxdem.engine.contact.table`.
    clamp_normal: clamp the total normal force at >= 0 (the thesis's choice, Sec. 3.4);
      LAMMPS's ``limit_damping`` is off by default, so compare with LAMMPS with this off.
    onset: ``"touch"``: the jump at first touch weighted by the step's share in contact (second
      order; contact.table.onset_weights); ``"step"``: over whole steps, as LAMMPS (first order).
    wall_model: ``"flat"`` (R_eff = R, m_eff = m; LAMMPS ``wall/gran``) or ``"virtual_grain"``
      (the thesis's Fig. 3.7: R_eff = R/2, m_eff = m/2); :mod:`jaxdem.engine.wall_pass`.
    wall_lever: a wall friction's lever arm: ``"contact"`` (to the contact point) or
      ``"radius"`` (R, as LAMMPS's wall/gran takes it); :mod:`jaxdem.engine.wall_pass`.
    walls: tuple of :class:`WallSpec`.
    frame: ``"lab"``, or ``"drive"``: solve in the frame that translates with ``Params.drive`` (the
      channel's); every grain feels -m x_drive''(t), walls attached to the channel are static.
    neighbor: ``"auto"``, ``"cell"`` (jax-md cell list + Verlet list) or ``"all_pairs"``.
    domain_lo / domain_hi: the box the cell list covers (required for ``"cell"``).
    max_radius: the largest grain radius the scene will hold (sets the cutoff).
    skin: Verlet skin; the list is rebuilt when a grain moved more than skin/2.
    check_every: k: the rebuild decision and the re-insertion once per k steps, with a bound
      and a rerun if it broke (jaxdem.engine.cadence); ``"auto"``: k from the skin.
    reorder: the grains in cell order through each chunk (jaxdem.engine.reorder).
    n_materials: number of materials (pair constants may be (M, M) matrices).
    max_overlap: runtime guard: stop at an overlap past this fraction of the smaller diameter (None: off).
    check_domain: runtime guard: stop when an active grain leaves the domain box.
    exits: open ends with masked re-insertion (:class:`ExitSpec`), or None.
    n_species: grain species whose exits are counted apart (a grain's species is its
      material index, < n_species; walls take the materials after them).  1: one count.
    n_bodies: B > 0: the n grains are the component spheres of B rigid clumps
      (:mod:`jaxdem.engine.clump_step`); 0: free spheres.
    kernel: the contact passes, the list rebuild and the clumps' body work as XLA ops
      (``"xla"``, the reference) or as fused kernels (``"fused"``, engine.kernels).
    """

    n: int
    normal: str = "hertz"
    damping: str = "dashpot"
    tangential: str = "viscous"
    clamp_normal: bool = True
    onset: str = "touch"
    wall_model: str = "flat"
    wall_lever: str = "contact"
    walls: tuple = ()
    frame: str = "lab"
    neighbor: str = "auto"
    domain_lo: tuple | None = None
    domain_hi: tuple | None = None
    max_radius: float = 0.5
    skin: float = 0.3
    capacity_multiplier: float = 1.5
    check_every: int | Literal["auto"] = 1
    reorder: bool = False
    n_materials: int = 1
    dtype: str = "float64"
    max_overlap: float | None = 0.05
    check_domain: bool = True
    exits: ExitSpec | None = None
    n_species: int = 1
    n_bodies: int = 0
    kernel: str = "xla"

    def __post_init__(self):
        for name, choices in (("normal", NORMAL_LAWS), ("damping", DAMPING_LAWS), ("tangential", TANGENTIAL_LAWS),
                              ("neighbor", NEIGHBOR_MODES), ("frame", FRAMES), ("onset", ONSETS),
                              ("wall_model", WALL_MODELS), ("wall_lever", WALL_LEVERS), ("dtype", DTYPES),
                              ("kernel", KERNELS)):
            _check_choice(f"spec.{name}", getattr(self, name), choices)
        if self.kernel == "fused" and (why := unsupported(self)):
            raise ValueError(f"spec.kernel = 'fused': {why}")
        if not isinstance(self.n, int) or self.n < 1:
            raise ValueError(f"spec.n (particle capacity) must be an integer >= 1, got {self.n!r}")
        if self.normal == "wca" and self.damping in ("tsuji", "brilliantov", "dashpot_e"):
            raise ValueError(f"spec.damping={self.damping!r} needs an overlap-based elastic law; "
                             "with normal='wca' use damping='none' or 'dashpot'")
        if self.damping == "dashpot_e" and self.normal != "linear":
            raise ValueError("spec.damping='dashpot_e' (gamma_n from e, eq. 3.13) is exact only for normal='linear'; "
                             "for Hertz use damping='tsuji'")
        if not isinstance(self.n_bodies, int) or not 0 <= self.n_bodies <= self.n or (
                self.n_bodies and self.reorder):
            raise ValueError(f"spec.n_bodies = {self.n_bodies!r} must be an integer in [0, n = {self.n}]; clumps "
                             "run without reorder")
        for k, w in enumerate(self.walls):
            if not isinstance(w, WallSpec):
                raise TypeError(f"spec.walls[{k}] must be a WallSpec, got {type(w).__name__}")
            _check_choice(f"spec.walls[{k}].kind", w.kind, WALL_KINDS)
            if w.kind == "polygon" and w.n_vertices < 3:
                raise ValueError(f"spec.walls[{k}]: a polygon needs >= 3 vertices")
            if not 0 <= w.material < self.n_materials:
                raise ValueError(
                    f"spec.walls[{k}].material={w.material} is out of range "
                    f"[0, {self.n_materials}); add materials or fix the index"
                )
        if self.resolved_neighbor == "cell" and (self.domain_lo is None or self.domain_hi is None):
            raise ValueError("spec.neighbor='cell' needs spec.domain_lo and spec.domain_hi (the box the cell list covers); "
                             "give them, or use neighbor='all_pairs'")
        k = self.check_every
        if k != "auto" and (isinstance(k, bool) or not isinstance(k, int) or k < 1):
            raise ValueError(f"spec.check_every (steps per rebuild check) must be an integer >= 1 or \"auto\", got "
                             f"{k!r}; 1 checks every step")
        if not isinstance(self.reorder, bool):
            raise ValueError(f"spec.reorder must be True or False, got {self.reorder!r}")
        if not self.max_radius > 0:
            raise ValueError(f"spec.max_radius must be > 0, got {self.max_radius}")
        if not isinstance(self.n_species, int) or not 1 <= self.n_species <= self.n_materials:
            raise ValueError(f"spec.n_species = {self.n_species!r} must be an integer in [1, n_materials = "
                             f"{self.n_materials}]: a species is a material")
        if self.domain_lo is not None and self.domain_hi is not None and any(
                h <= l for l, h in zip(self.domain_lo, self.domain_hi)):
            raise ValueError(f"spec.domain_hi {self.domain_hi} must exceed spec.domain_lo {self.domain_lo} in every coordinate")

    # -- derived, static --------------------------------------------------------------
    @property
    def friction(self) -> bool:
        return self.tangential != "none"

    @property
    def rotation(self) -> bool:
        """Rotation is integrated only when there is a tangential force to drive it."""
        return self.friction

    @property
    def touch_onset(self) -> bool:  # WCA has no jump at its cut
        return self.onset == "touch" and self.normal != "wca"

    @property
    def virtual_grain(self) -> bool:
        """Walls act as the thesis's virtual grain (``wall_model = "virtual_grain"``)."""
        return self.wall_model == "virtual_grain"

    @property
    def history(self) -> bool:
        return self.tangential == "history"

    @property
    def has_pairs(self) -> bool:
        return self.n > 1

    @property
    def resolved_neighbor(self) -> str:
        if self.neighbor != "auto":
            return self.neighbor
        if self.domain_lo is None or self.domain_hi is None or self.n <= AUTO_ALL_PAIRS_MAX_N:
            return "all_pairs"
        return "cell"

    @property
    def float_dtype(self) -> type[Any]:
        return jnp.float64 if self.dtype == "float64" else jnp.float32

    def replace(self, **kw: Any) -> SceneSpec:
        return dataclasses.replace(self, **kw)


def _check_choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not one of {choices}")


# ----------------------------------------------------------------------------------
# Params
# ----------------------------------------------------------------------------------


@pytree_dataclass
class Motion(PyTreeNode):
    """Sinusoidal translation x(t) = x0 + A sin(2 pi nu t + phase) * direction.

    nu is in cycles per time unit (convert Hz with ``config.hz_to_nu``).
    """

    A: Float[Array, ""]
    nu: Float[Array, ""]
    phase: Float[Array, ""]
    direction: Float[Array, " 3"]

    def displacement(self, t: Float[Array, ""]) -> Float[Array, " 3"]:
        w = 2.0 * jnp.pi * self.nu
        return self.A * jnp.sin(w * t + self.phase) * self.direction

    def velocity(self, t: Float[Array, ""]) -> Float[Array, " 3"]:
        w = 2.0 * jnp.pi * self.nu
        return self.A * w * jnp.cos(w * t + self.phase) * self.direction

    def acceleration(self, t: Float[Array, ""]) -> Float[Array, " 3"]:
        w = 2.0 * jnp.pi * self.nu
        return -self.A * w * w * jnp.sin(w * t + self.phase) * self.direction


@pytree_dataclass
class WallParams(PyTreeNode):
    """Geometry and motion of one wall.

    Plane: ``origin`` is a point on it and ``normal`` its unit normal into the domain;
    ``vertices`` is unused (shape (0, 3)).  Polygon: ``vertices`` (V, 3) in order,
    coplanar and convex; ``origin`` = vertices[0] and ``normal`` their plane's unit
    normal.
    """

    origin: Float[Array, " 3"]
    normal: Float[Array, " 3"]
    vertices: Float[Array, "V 3"]
    motion: Motion


@pytree_dataclass
class Params(PyTreeNode):
    """Everything a sweep may vary or differentiate.

    Pair constants (``k_n``, ``gamma_n``, ``e``, ``A_visc``, ``gamma_t``, ``mu``, ``k_t``,
    ``epsilon``) are scalars or symmetric (M, M) matrices indexed by material.
    ``Y`` (Young's modulus) and ``poisson`` are per-material vectors (M,).
    """

    dt: Float[Array, ""]
    gravity: Float[Array, " 3"]  # (3,)
    Y: Float[Array, " M"]  # (M,)
    poisson: Float[Array, " M"]  # (M,)
    k_n: PairConstant  # linear spring (3.6)
    gamma_n: PairConstant  # dashpot (3.11)
    e: PairConstant  # restitution for dashpot_e (3.13) and tsuji
    A_visc: PairConstant  # Brilliantov dissipative constant (3.14)
    epsilon: PairConstant  # WCA energy scale (3.10)
    gamma_t: PairConstant  # tangential damping (3.17)
    mu: PairConstant  # Coulomb friction coefficient
    k_t: PairConstant  # Cundall-Strack tangential stiffness (3.19)
    walls: tuple[WallParams, ...]  # of WallParams
    drive: Motion  # the frame's motion when spec.frame == "drive"
    seed: UInt32[Array, ""]


def make_params(spec: SceneSpec, *, dt: float = 1e-4, gravity: Vec3In = (0.0, 0.0, -1.0), Y: PerMaterialIn | None = None,
                poisson: PerMaterialIn = 0.3, hertz_k: float | None = None, k_n: PairIn = 1e5, gamma_n: PairIn = 0.0,
                e: PairIn = 1.0, A_visc: PairIn = 0.0, epsilon: PairIn = 1.0, gamma_t: PairIn = 0.0, mu: PairIn = 0.0,
                k_t: PairIn = 0.0, walls: Sequence[WallParams] = (), drive: Motion | None = None, seed: int = 0) -> Params:
    """Build Params with the spec's dtype.

    ``hertz_k`` is a convenience: the Hertz prefactor K in F = K xi^{3/2} for a pair of
    unit-diameter grains of material 0 (R_eff = 1/4).  By eq. 3.7 that is
    K = 2 Y sqrt(R_eff) / (3 (1 - poisson^2)), so Y = 3 K (1 - poisson^2).
    """
    dtype = spec.float_dtype
    require_x64(dtype, "this scene (SceneSpec.dtype float64)")
    M = spec.n_materials
    xp = np if on_host(poisson, Y, hertz_k) else jnp  # host values: numpy, no XLA program
    poisson = xp.broadcast_to(xp.asarray(poisson, dtype), (M,))
    if Y is None:
        Y = 3.0 * xp.asarray(1e5 if hertz_k is None else hertz_k, dtype) * (1.0 - poisson**2)
    Y, poisson = put(xp.broadcast_to(xp.asarray(Y, dtype), (M,))), put(poisson)

    def pair(v, name):
        a = put(v, dtype)
        if a.ndim not in (0, 2) or (a.ndim == 2 and a.shape != (M, M)):
            raise ValueError(f"params.{name} must be a scalar or a ({M}, {M}) matrix, got shape {a.shape}")
        return a

    if len(walls) != len(spec.walls):
        raise ValueError(f"params.walls has {len(walls)} entries but spec.walls has {len(spec.walls)}; "
                         "build them together (see jaxdem.engine.walls.plane / polygon)")
    walls = tuple(cast_tree(w, dtype) for w in walls)
    drive = cast_tree(Motion(A=0.0, nu=0.0, phase=0.0, direction=(0.0, 1.0, 0.0)) if drive is None else drive, dtype)  # pyright: ignore[reportArgumentType]  # host values: cast_tree casts them
    pairs = dict(k_n=k_n, gamma_n=gamma_n, e=e, A_visc=A_visc, epsilon=epsilon, gamma_t=gamma_t, mu=mu, k_t=k_t)
    return Params(
        dt=put(dt, dtype), gravity=_vec3_param(gravity, dtype, "gravity"), Y=Y, poisson=poisson, walls=walls,
        drive=drive,  # pyright: ignore[reportArgumentType]  # cast_tree(Motion) is a Motion
        seed=put(seed, jnp.uint32), **{k: pair(v, k) for k, v in pairs.items()},
    )


def _vec3_param(v: Vec3In, dtype: Any, name: str) -> Float[Array, " 3"]:
    a = put(v, dtype)
    if a.shape != (3,):
        raise ValueError(f"params.{name} must be a 3-vector, got shape {a.shape}")
    return a


def cast_tree(tree: Any, dtype: Any) -> Any:
    """Cast every field of a Motion / WallParams to an array of dtype (tuples become
    vectors, not pytrees of scalars)."""
    if isinstance(tree, (Motion, WallParams)):
        vals = {f.name: cast_tree(getattr(tree, f.name), dtype) for f in dataclasses.fields(tree)}
        return type(tree)(**vals)
    return put(tree, dtype)


def gravity_incline(theta: float | Array, g: float = 1.0, axis: str = "x") -> Float[Array, " 3"]:
    """Gravity in the frame of a plane inclined by theta (radians), the plane's normal z.

    Returns (-g sin theta, 0, -g cos theta): downhill is -x (Sec. 4.1 and the micro-sorter's
    channel frame).
    """
    theta = jnp.asarray(theta)
    if axis != "x":
        raise ValueError("gravity_incline: only axis='x' (downhill is -x) is supported")
    return jnp.stack([-g * jnp.sin(theta), jnp.zeros_like(theta), -g * jnp.cos(theta)])
