"""The static part of a model: which points, vectors, bodies, joints and drivers exist.

Natural coordinates (docs/method.md §1): ``q`` stacks the global coordinates of basic points ``r``
and unit vectors ``u``. Internally ``q`` is kept as an array ``X`` of shape ``(P + V, 3)`` whose
rows are the *slots*: points ``0 … P−1``, then vectors ``P … P+V−1``; ``q = X.ravel()``.
A further all-zero slot ``ZERO = P + V`` lets a unit vector ``u`` be written as the difference
``u − 0``, so that every vector appearing in a constraint is ``X[a₁] − X[a₀]``.

Everything here is plain Python/NumPy and hashable: a `Topology` is a static argument of every
jitted function. The numbers that describe a particular subject (lengths, angles) live in
`gaitjax.model.Model` as JAX leaves.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np

__all__ = ["Body", "Joint", "Driver", "VectorRecipe", "DotRow", "Topology", "ModelError"]

JOINT_MOBILITY = {"spherical": 3, "revolute": 1, "universal": 2}


class ModelError(ValueError):
    """An ill-formed model: the message names the offending item and how to fix it."""


@dataclass(frozen=True)
class Body:
    """A rigid body of 3 points + 1 unit vector (``i, j, k, u``) or 2 points + 1 vector (``i, j, u``)."""

    name: str
    points: tuple[int, ...]
    vector: int

    @property
    def kind(self) -> str:
        return "3p1v" if len(self.points) == 3 else "2p1v"


@dataclass(frozen=True)
class Joint:
    """A joint by sharing. ``shared`` are the slots both bodies hold (points and/or a vector).

    `kind` is ``spherical`` (a point), ``revolute`` (type I: a point and a vector; type II: two
    points) or ``universal`` (a point, plus ``u_parent · u_child = 0``).
    """

    name: str
    kind: str
    parent: int
    child: int
    shared: tuple[int, ...]
    cross: tuple[int, int] | None = None  # universal: (u_parent, u_child) slots


@dataclass(frozen=True)
class Driver:
    """One prescribed degree of freedom, ``Φ = φ(q) − θ(t)``.

    - ``angle``: rotation about axis ``a`` from ``v`` to ``w``,
      ``φ = atan2((v × w)·â, v·w − (v·â)(w·â))`` with ``slots = (a₀, a₁, v₀, v₁, w₀, w₁)``.
      Its multiplier is the moment about ``â``.
    - ``position``: coordinate ``axis`` of point ``slots[0]`` (base translation).
    - ``orientation``: Cardan angle ``axis`` (0, 1, 2) of the base body frame built from
      ``b₁ = X[s₁] − X[s₀]``, ``b₂ = X[s₃] − X[s₂]`` (see `Topology.sequence`, `.frame`).
    """

    name: str
    kind: str
    joint: int  # index of the joint it drives; −1 for the base body
    slots: tuple[int, ...]
    axis: int = 0


@dataclass(frozen=True)
class VectorRecipe:
    """How a unit vector is estimated from measured points: ``unit(e₁)``, ``unit(e₁ × e₂)`` or a
    `fixed` lab direction.

    ``slots`` holds ``(a₀, a₁)``, ``(a₀, a₁, b₀, b₁)`` or nothing; each pair is a vector
    ``X[·₁] − X[·₀]``.
    """

    slots: tuple[int, ...]
    fixed: tuple[float, float, float] | None = None

    @property
    def kind(self) -> str:
        return {0: "fixed", 2: "along", 4: "normal"}[len(self.slots)]


@dataclass(frozen=True)
class DotRow:
    """A constant scalar-product constraint ``v·w − |v||w| cos θ = 0`` (docs/method.md §2).

    ``slots = (v₀, v₁, w₀, w₁)``; ``length_v``/``length_w`` index `Model.lengths` (−1: a unit
    vector); ``angle`` indexes `Model.angles` (−1: the same vector, cos θ = 1; −2: a right
    angle, cos θ = 0).
    """

    slots: tuple[int, int, int, int]
    length_v: int
    length_w: int
    angle: int
    body: int  # body (or, for a universal joint's cross, child body) the row belongs to


@dataclass(frozen=True)
class Topology:
    """Points, vectors, bodies, joints and drivers of a model; built by `ModelBuilder`."""

    point_names: tuple[str, ...]
    vector_names: tuple[str, ...]
    recipes: tuple[VectorRecipe, ...]
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    drivers: tuple[Driver, ...]
    base: int
    sequence: tuple[int, int, int]  # base Cardan sequence, e.g. (2, 0, 1) for Z-X-Y
    frame: tuple[tuple[int, int], tuple[int, int]]  # base frame: (axis, sign) of b₁ and b₁ × b₂
    segments: tuple[tuple[int, int], ...]  # two-point segments whose lengths are parameters
    angle_pairs: tuple[tuple[int, int, int, int], ...]  # expression pairs of constant angles
    dot_rows: tuple[DotRow, ...]

    def __hash__(self) -> int:
        return self._hash

    @cached_property
    def _hash(self) -> int:
        """The fields' hash, made once: it walks every body, joint, driver and row, and a
        topology keys the caches of every stage (and JAX's, as static data)."""
        return hash(tuple(getattr(self, f.name) for f in fields(self)))

    # ----------------------------------------------------------------- sizes and names
    @property
    def n_points(self) -> int:
        return len(self.point_names)

    @property
    def n_vectors(self) -> int:
        return len(self.vector_names)

    @property
    def n_slots(self) -> int:
        return self.n_points + self.n_vectors

    @property
    def zero(self) -> int:
        """The all-zero slot."""
        return self.n_slots

    @property
    def n_coordinates(self) -> int:
        return 3 * self.n_slots

    @property
    def n_constraints(self) -> int:
        return len(self.dot_rows) + len(self.drivers)

    @property
    def n_dof(self) -> int:
        """Degrees of freedom: one per driver (validated against the constraints' rank)."""
        return len(self.drivers)

    @cached_property
    def slot_names(self) -> tuple[str, ...]:
        return self.point_names + self.vector_names

    @cached_property
    def driver_names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.drivers)

    @cached_property
    def coordinate_names(self) -> tuple[str, ...]:
        """``q``'s entries: ``'<point or vector>.x'`` etc."""
        return tuple(f"{s}.{c}" for s in self.slot_names for c in "xyz")

    def slot(self, name: str) -> int:
        try:
            return self.slot_names.index(name)
        except ValueError:
            raise KeyError(f"no point or vector named {name!r} in the model") from None

    # ----------------------------------------------------------------- index arrays
    @cached_property
    def dot_arrays(self) -> dict[str, np.ndarray]:
        rows = self.dot_rows
        return {
            "slots": np.array([r.slots for r in rows], dtype=np.int32).reshape(-1, 4),
            "length_v": np.array([r.length_v for r in rows], dtype=np.int32),
            "length_w": np.array([r.length_w for r in rows], dtype=np.int32),
            "angle": np.array([r.angle for r in rows], dtype=np.int32),
        }

    def driver_arrays(self, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, slots, axes)`` of the drivers of one kind; rows index ``self.drivers``."""
        rows = [i for i, d in enumerate(self.drivers) if d.kind == kind]
        width = {"angle": 6, "position": 1, "orientation": 4}[kind]
        slots = np.array([self.drivers[i].slots for i in rows], dtype=np.int32).reshape(-1, width)
        axes = np.array([self.drivers[i].axis for i in rows], dtype=np.int32)
        return np.array(rows, dtype=np.int32), slots, axes

    @cached_property
    def body_levels(self) -> tuple[int, ...]:
        """Depth of each body in the joint tree (base = 0), by breadth-first search."""
        level = {self.base: 0}
        frontier = [self.base]
        while frontier:
            nxt = []
            for b in frontier:
                for j in self.joints:
                    for a, c in ((j.parent, j.child), (j.child, j.parent)):
                        if a == b and c not in level:
                            level[c] = level[b] + 1
                            nxt.append(c)
            frontier = nxt
        return tuple(level[b] for b in range(len(self.bodies)))

    def __repr__(self) -> str:
        return (
            f"Topology({len(self.bodies)} bodies, {len(self.joints)} joints, "
            f"{self.n_points} points, {self.n_vectors} vectors, {self.n_coordinates} coordinates, "
            f"{self.n_constraints} constraints, {self.n_dof} DOF)"
        )
