"""Exact kinematics of open-tree models, independent of gaitjax's constraint solver.

`ExactTree` moves a model's zero pose by products of exponentials: every joint is a rotation
about its zero-pose axis through its zero-pose centre, composed from the base outwards, and the
base is placed by its Cardan angles from explicit elementary rotation matrices. Nothing here
uses ``Φ``: it is the truth that the projection and the velocity/acceleration solves are tested
(and benchmarked) against, and the geometry an independent rigid-body library is built from.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import jax
import jax.numpy as jnp
import numpy as np

from ..kinematics.constraints import driver_values
from ..model import Model, Topology, geometry_constants

__all__ = ["ExactTree", "rotation", "cardan_matrix"]


def rotation(axis, angle):
    """Rodrigues: rotation matrix by `angle` about unit `axis`."""
    axis = jnp.asarray(axis)
    K = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * K + (1.0 - jnp.cos(angle)) * (K @ K)


def cardan_matrix(angles, sequence):
    """``R_i(α) R_j(β) R_k(γ)`` for the intrinsic `sequence` ``(i, j, k)``."""
    R = jnp.eye(3)
    for axis, a in zip(sequence, angles, strict=True):
        R = R @ rotation(np.eye(3)[axis], a)
    return R


@dataclass(frozen=True)
class JointMove:
    """How a body moves on its parent: about `axes` through `centre`, by `drivers`."""

    centre: np.ndarray
    axes: tuple[np.ndarray, ...]
    drivers: tuple[int, ...]
    parent: int  # body


@dataclass(frozen=True, eq=False)
class ExactTree:
    """A tree `topology` at its zero pose `X0` `(P+V, 3)`.

    `pose(θ)` is the exact configuration whose drivers measure `θ` `(n_drivers,)`: joint angles
    are rotations from the zero pose, offset by the drivers' values at the zero pose."""

    topology: Topology
    X0: np.ndarray

    @cached_property
    def model(self) -> Model:
        """The model whose constants are those of the zero pose (exact at every pose)."""
        with jax.ensure_compile_time_eval():  # constants, even when first asked for inside a trace
            lengths, angles = geometry_constants(self.topology, jnp.asarray(self.X0))
        return Model(self.topology, lengths, angles)

    @cached_property
    def offsets(self) -> np.ndarray:
        """Driver values at the zero pose."""
        with jax.ensure_compile_time_eval():
            return np.asarray(driver_values(self.model, jnp.asarray(self.X0).reshape(-1)))

    @cached_property
    def moves(self):
        """Body index → how it moves on its parent at the zero pose: the joint centre, axes and
        the drivers that turn them (`pose` composes them root to leaf)."""
        topo, X0 = self.topology, self.X0
        moves = {}
        driver_of = {}
        for k, d in enumerate(topo.drivers):
            driver_of.setdefault(d.joint, []).append(k)
        X0z = np.vstack([X0, np.zeros((1, 3))])
        for ji, j in enumerate(topo.joints):
            if j.kind == "spherical":
                raise ValueError("ExactTree supports revolute and universal joints")
            centre = X0[[s for s in j.shared if s < topo.n_points][0]]
            axes = []
            for k in driver_of[ji]:  # each driver turns about its own (signed) axis
                a0, a1 = topo.drivers[k].slots[:2]
                a = X0z[a1] - X0z[a0]
                axes.append(a / np.linalg.norm(a))
            axes = tuple(axes)
            moves[j.child] = JointMove(centre, axes, tuple(driver_of[ji]), j.parent)
        return moves

    @cached_property
    def _slot_body(self) -> np.ndarray:
        """The body nearest the base holding each slot (the one that carries it)."""
        level = self.topology.body_levels
        out = np.full(self.topology.n_slots, -1)
        for b in sorted(range(len(self.topology.bodies)), key=lambda b: level[b]):
            body = self.topology.bodies[b]
            for s in body.points + (body.vector,):
                if out[s] == -1:
                    out[s] = b
        return out

    @cached_property
    def _base_frame0(self) -> np.ndarray:
        topo, X0 = self.topology, self.X0
        b = topo.bodies[topo.base]
        b1 = X0[b.points[1]] - X0[b.points[0]]
        b2 = X0[b.points[2]] - X0[b.points[0]] if b.kind == "3p1v" else X0[b.vector]
        (a1, s1), (a2, s2) = topo.frame
        e = np.zeros((3, 3))
        e[a1] = s1 * b1 / np.linalg.norm(b1)
        n = np.cross(b1, b2)
        e[a2] = s2 * n / np.linalg.norm(n)
        a3 = 3 - a1 - a2
        e[a3] = np.cross(e[(a3 + 1) % 3], e[(a3 + 2) % 3])
        return e.T

    def pose(self, theta) -> jnp.ndarray:
        """Exact slots `X` `(P+V, 3)` at driver values `theta` (jit-compiled, differentiable)."""
        return self._pose(theta)

    @cached_property
    def _pose(self):
        return jax.jit(self._pose_of)

    @cached_property
    def _levels(self) -> list[tuple[np.ndarray, ...]]:
        """Per level of the tree below the base, its bodies' `(bodies, parents, centres (n, 3),
        axes (n, 2, 3), drivers (n, 2))`: a revolute joint's second axis turns by the padding
        driver (index ``n_drivers``, always 0), so every joint is two rotations."""
        topo = self.topology
        pad = len(topo.drivers)
        out = []
        for level in range(1, max(topo.body_levels) + 1):
            bodies = [b for b in range(len(topo.bodies)) if topo.body_levels[b] == level]
            moves = [self.moves[b] for b in bodies]
            axes = np.array([(m.axes + m.axes)[:2] for m in moves])
            drivers = np.array([(m.drivers + (pad,))[:2] for m in moves])
            parents = np.array([m.parent for m in moves])
            out.append((np.array(bodies), parents, np.array([m.centre for m in moves]), axes, drivers))
        return out

    def _pose_of(self, theta):
        topo, X0 = self.topology, jnp.asarray(self.X0)
        rel = jnp.append(jnp.asarray(theta) - self.offsets, 0.0)
        B = len(topo.bodies)
        R_of = jnp.zeros((B, 3, 3)).at[topo.base].set(jnp.eye(3))  # x ↦ R x + p, in zero-pose frame
        p_of = jnp.zeros((B, 3))
        turn = jax.vmap(rotation)
        for bodies, parents, centres, axes, drivers in self._levels:  # base outwards, a level at once
            R = turn(axes[:, 0], rel[drivers[:, 0]]) @ turn(axes[:, 1], rel[drivers[:, 1]])
            Rp, pp = R_of[parents], p_of[parents]
            c = jnp.asarray(centres)
            R_of = R_of.at[bodies].set(Rp @ R)
            p_of = p_of.at[bodies].set(jnp.einsum("nij,nj->ni", Rp, c - jnp.einsum("nij,nj->ni", R, c)) + pp)
        Rs, ps = R_of[self._slot_body], p_of[self._slot_body]
        is_point = (np.arange(topo.n_slots) < topo.n_points)[:, None]
        X = jnp.einsum("sij,sj->si", Rs, X0) + jnp.where(is_point, ps, 0.0)
        # Place the base: its first point at the position drivers, its frame at the Cardan angles.
        base = topo.bodies[topo.base]
        pos = [k for k, d in enumerate(topo.drivers) if d.kind == "position"]
        ori = [k for k, d in enumerate(topo.drivers) if d.kind == "orientation"]
        Q = cardan_matrix(jnp.asarray(theta)[np.array(ori)], topo.sequence) @ self._base_frame0.T
        p0 = X0[base.points[0]]
        moved = (X - jnp.where(is_point, p0, 0.0)) @ Q.T
        return moved + jnp.where(is_point, jnp.asarray(theta)[np.array(pos)], 0.0)
