"""Kinematically consistent positions, velocities and accelerations of a whole trial
(Silva & Ambrósio 2002, §5.1; docs/method.md §4), and the non-consistent spline baseline.

Measured coordinates, splines and checks run in NumPy; every per-frame solve runs through a
compiled `gaitjax.programs.FrameProgram`, so a trial of another length or subject reuses it.

```python
model = calibrate(topology, points, t)             # lengths and angles: trial averages
sol = consistent_kinematics(model, points, t)      # q, q̇, q̈ for every frame
base = spline_kinematics(topology, points, t)      # the non-consistent comparison
```
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import jax
import numpy as np

from ..model import Model, ModelError, Topology
from ..programs import FrameProgram, chunk_by_method
from ..signal.spline import CubicSpline, interpolate
from .checks import CHECK_TOL, Check, FlaggedFramesError, enforce, singularity_checks
from .constraints import coordinate_scales, driver_values, no_motion, phi_q, row_scales
from .measure import (
    check_times,
    check_vectors,
    measured_coordinates,
    model_from_coordinates,
    require_x64,
    stack_points,
)
from .solve import resolve_method, solve_frame

__all__ = [
    "Kinematics",
    "KinematicsSolution",
    "KinematicsError",
    "ProjectionError",
    "calibrate",
    "check_model",
    "consistent_kinematics",
    "driver_histories",
    "prepare_programs",
    "spline_kinematics",
]


class ProjectionError(FlaggedFramesError):
    """Frames where the projection or the velocity and acceleration solves failed their
    checks (docs/method.md §12): Newton–Raphson short of the tolerance, ``Φ_q q̇ = ν`` or
    ``Φ_q q̈ = γ`` not holding, or a pose near a singular one."""


class KinematicsError(ValueError):
    """`Kinematics` that do not fit the model they are used with: wrong shapes or NaN samples."""


@dataclass(frozen=True)
class Kinematics:
    """Natural coordinates of a trial. **Fields:** `t` `(T,)`; `q`, `qd`, `qdd` `(T, n)`."""

    topology: Topology
    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array

    def point(self, name: str, derivative: int = 0) -> jax.Array:
        """Trajectory `(T, 3)` of a point or vector (`derivative` 0, 1, 2)."""
        s = self.topology.slot(name)
        return (self.q, self.qd, self.qdd)[derivative][:, 3 * s : 3 * s + 3]


@dataclass(frozen=True)
class KinematicsSolution(Kinematics):
    """Consistent kinematics and how the projection went, per frame.

    **Fields** (besides `Kinematics`'): `phi_initial`/`phi_max` `(T,)` max|Φ| at the measured
    and the projected coordinates (mixed units: m², m, rad); `phi_relative` `(T,)`
    ``max_r |Φ_r|/s_r`` at the projected ones (`row_scales`: a pure number); `iterations`
    `(T,)`; `converged` `(T,)` bool (``phi_relative ≤ tol``); `motion` the spline ``θ(t)`` of the
    driver histories; `vector_fallback` `(T, V)` frames whose measured unit vector came from
    interpolation (degenerate recipe). Self-checks (docs/method.md §12): `velocity_error`,
    `acceleration_error` `(T,)` the backward errors of ``Φ_q q̇ = ν``, ``Φ_q q̈ = γ``; `pivot`
    `(T, B)` each body's smallest relative pivot; `conditioning` `(T, n_dof)` each driver's
    distance from its singular poses; `flagged` `(T,)` the frames failing any check (not
    converged included); `issues` a sentence per failed check."""

    phi_initial: jax.Array
    phi_max: jax.Array
    iterations: jax.Array
    converged: jax.Array
    motion: CubicSpline
    vector_fallback: jax.Array
    phi_relative: jax.Array
    velocity_error: jax.Array
    acceleration_error: jax.Array
    pivot: jax.Array
    conditioning: jax.Array
    flagged: jax.Array
    issues: tuple[str, ...] = ()


jax.tree_util.register_dataclass(Kinematics, data_fields=["t", "q", "qd", "qdd"], meta_fields=["topology"])
jax.tree_util.register_dataclass(
    KinematicsSolution,
    data_fields=[
        "t",
        "q",
        "qd",
        "qdd",
        "phi_initial",
        "phi_max",
        "iterations",
        "converged",
        "motion",
        "vector_fallback",
        "phi_relative",
        "velocity_error",
        "acceleration_error",
        "pivot",
        "conditioning",
        "flagged",
    ],
    meta_fields=["topology", "issues"],
)


def _inputs(topology: Topology, points: Mapping[str, np.ndarray], t):
    """Checked ``(P, V, given, t)``: points, given vectors (see `stack_points`), times."""
    require_x64()
    P, V, given = stack_points(topology, points)
    return P, V, given, check_times(t, P.shape[0])


def _measure(topology: Topology, points, t):
    P, V, given, t = _inputs(topology, points, t)
    X, flags = measured_coordinates(topology, P, t, V, given)
    check_vectors(topology, flags)
    return X, flags, t


_DRIVERS = FrameProgram("driver_values", lambda model, q: (driver_values(model, q),))


def _scaled_jacobian(model: Model, X):
    """``diag(1/s) Φ_q diag(c)`` at pose `X` (docs/method.md §12): its ranks are the same in
    any unit of length."""
    J = phi_q(model, no_motion(model.topology), X, 0.0)
    return (J / row_scales(model)[:, None] * coordinate_scales(model),)


_JACOBIAN = FrameProgram("constraint_jacobian", _scaled_jacobian, chunk=1)


def driver_histories(model: Model, q) -> np.ndarray:
    """``φ(q)`` `(T, n_dof)` of every driver at every frame of `q` `(T, n)`: the measured
    driver histories (angles wrapped to ``(−π, π]``; base positions in m)."""
    return _DRIVERS(model, np.asarray(q).reshape(len(q), -1))[0]


def check_model(model: Model, X: jax.Array) -> None:
    """Refuse a model that is ill-formed at pose `X` `(P+V, 3)`: a coplanar (3p1v) or
    collinear (2p1v) body basis, a DOF count that differs from the number of drivers, or a
    driver that does not act on an independent degree of freedom."""
    topo = model.topology
    X = np.asarray(X)
    for b in topo.bodies:
        r = X[list(b.points)]
        u = X[b.vector]
        e1 = r[1] - r[0]
        if b.kind == "3p1v":
            e2 = r[2] - r[0]
            size = np.linalg.det(np.stack([e1, e2, u])) / (np.linalg.norm(e1) * np.linalg.norm(e2))
        else:
            size = np.linalg.norm(np.cross(e1, u)) / np.linalg.norm(e1)
        if not abs(size) > 1e-3:
            kind = "coplanar" if b.kind == "3p1v" else "collinear"
            raise ModelError(
                f"body {b.name!r}: its basis (points {[topo.slot_names[p] for p in b.points]}, "
                f"vector {topo.slot_names[b.vector]!r}) is {kind}; choose a vector out of that "
                f"{'plane' if b.kind == '3p1v' else 'line'}"
            )
    J = _JACOBIAN(model, X[None])[0][0]
    n_dot = len(topo.dot_rows)
    singular = [topo.drivers[r - n_dot].name for r in np.nonzero(~np.isfinite(J).all(axis=1))[0]]
    if singular:
        raise ModelError(
            f"drivers {singular} are singular at this pose (a driver vector along its axis, or "
            "the base's Cardan sequence at gimbal lock); choose other reference vectors, "
            "base frame or sequence"
        )

    def rank(A):
        s = np.linalg.svd(A, compute_uv=False)
        return int(np.sum(s > 1e-9 * s[0] * max(A.shape))) if s.size else 0

    rigid = rank(J[:n_dot])
    mobility = topo.n_coordinates - rigid
    if mobility != topo.n_dof:
        raise ModelError(
            f"the model has {mobility} degrees of freedom but {topo.n_dof} drivers; every DOF needs exactly one driver"
        )
    if rank(J) == rigid + topo.n_dof:  # each driver adds one to the rank: all independent
        return
    r = rigid
    for k, d in enumerate(topo.drivers):  # the first driver that adds nothing
        r_new = rank(J[: n_dot + k + 1])
        if r_new == r:
            raise ModelError(
                f"driver {d.name!r} does not act on an independent degree of freedom at this "
                "pose (its axis is locked by the joint, another driver already fixes it, or the "
                "base's Cardan sequence is at gimbal lock)"
            )
        r = r_new


def calibrate(topology: Topology, points: Mapping[str, np.ndarray], t) -> Model:
    """A validated `Model` whose lengths and angles are the trial averages of the measured
    coordinates (the paper's §5.1 step 1). Use `model_from_coordinates` for given dimensions."""
    X, flags, t = _measure(topology, points, t)
    model = model_from_coordinates(topology, X)
    check_model(model, X[int(np.argmin(np.asarray(flags).sum(axis=1)))])
    return model


def _projection_frame(model: Model, frame, *, method: str, tol: float, max_iter: int):
    """One frame of `consistent_kinematics`. The drivers' motion near ``t`` is its Taylor
    polynomial from the spline's ``θ, θ̇, θ̈`` at ``t``: ``Φ``, ``ν`` and ``γ`` at ``t`` are
    those of the spline itself, and the program does not depend on the trial's length."""
    q0, t, theta, theta_d, theta_dd = frame
    motion = lambda s: theta + (s - t) * (theta_d + 0.5 * (s - t) * theta_dd)  # noqa: E731
    fs = solve_frame(model, motion, q0, t, method=method, tol=tol, max_iter=max_iter)
    return (
        fs.q,
        fs.qd,
        fs.qdd,
        fs.phi_initial,
        fs.phi_max,
        fs.iterations,
        fs.phi_relative,
        fs.velocity_error,
        fs.acceleration_error,
        fs.pivot,
        fs.conditioning,
    )


_PROJECTION = FrameProgram("consistent_kinematics", _projection_frame, chunk=chunk_by_method)


def prepare_programs(model: Model, *, method: str = "auto", tol: float = 1e-12, max_iter: int = 20) -> None:
    """Start loading or compiling, in the background, the programs of `calibrate` and
    `consistent_kinematics` (with these options) for models of `model`'s structure."""
    topo = model.topology
    n, d = topo.n_coordinates, topo.n_dof
    _DRIVERS.prepare(model, np.zeros((1, n)))
    _JACOBIAN.prepare(model, np.zeros((1, topo.n_slots, 3)))
    frame = (np.zeros((1, n)), np.zeros(1), np.zeros((1, d)), np.zeros((1, d)), np.zeros((1, d)))
    _PROJECTION.prepare(model, frame, method=resolve_method(topo, method), tol=tol, max_iter=max_iter)


def driver_motion(model: Model, q_measured: np.ndarray, t: np.ndarray):
    """The drivers' motion ``θ(t)``: cubic splines through the measured driver histories
    (angles unwrapped). **Returns:** ``(spline, θ, θ̇, θ̈)``, the last three `(T, n_dof)` at `t`."""
    theta = driver_histories(model, q_measured)
    angular = np.array([d.kind != "position" for d in model.topology.drivers], dtype=bool)
    theta = np.where(angular, np.unwrap(theta, axis=0), theta)
    spline, theta_d, theta_dd = interpolate(t, theta)
    return spline, theta, theta_d, theta_dd


def consistent_kinematics(
    model: Model,
    points: Mapping[str, np.ndarray],
    t,
    *,
    method: str = "auto",
    tol: float = 1e-12,
    max_iter: int = 20,
    throw: bool = True,
) -> KinematicsSolution:
    """Kinematically consistent ``q, q̇, q̈`` for every frame of a trial (one compiled per-frame
    program, reused by every trial of the same model structure).

    **Arguments:**
    - `model`: from `calibrate` (trial averages) or `model_from_coordinates` (given pose).
    - `points`: name → `(T, 3)` trajectory of every model point (m), filtered; unit vectors
      of the model given here by name are used instead of their recipes.
    - `t`: `(T,)` strictly increasing times (s).
    - `method`: ``auto`` (tree where possible), ``tree`` or ``dense`` (see `solve`).
    - `tol`: stop and converged when ``max_r |Φ_r|/s_r ≤ tol`` (`row_scales`: the rigid rows
      relative to their lengths, so the same in mm as in m). `max_iter`: Newton iterations per
      frame.
    - `throw`: raise `ProjectionError` naming the frames that fail a check (unconverged, a
      velocity or acceleration solve off by more than `CHECK_TOL` in backward error, a body
      block or a driver near a singular pose: docs/method.md §12); ``False``: return them
      flagged (`flagged`, `issues`).

    **Returns:** a `KinematicsSolution`.

    Steps (docs/method.md §4): unit vectors from the points; driver angles ``θ`` measured at every
    frame and interpolated by cubic splines; per frame, Newton–Raphson from the measured
    coordinates onto ``Φ(q, t) = 0``; then ``Φ_q q̇ = ν`` and ``Φ_q q̈ = γ``.
    """
    topo = model.topology
    method = resolve_method(topo, method)
    X, fallback, t = _measure(topo, points, t)
    q_measured = X.reshape(X.shape[0], -1)
    motion, theta, theta_d, theta_dd = driver_motion(model, q_measured, t)
    frames = (q_measured, t, theta, theta_d, theta_dd)
    out = _PROJECTION(model, frames, method=method, tol=tol, max_iter=max_iter)
    q, qd, qdd, phi_initial, phi_max, iterations, phi_relative, v_error, a_error, pivot, conditioning = out
    finite = np.isfinite(q).all(1) & np.isfinite(qd).all(1) & np.isfinite(qdd).all(1)
    converged = (phi_relative <= tol) & finite
    singular = (
        "Check those frames for a joint at a singular pose (a driver's vector along its axis, the base at "
        "gimbal lock), or choose other reference vectors or base sequence."
    )
    checks = [
        Check(
            "the projection did not converge",
            "max|Φ_r|/s_r",
            np.where(finite, phi_relative, np.nan),
            tol,
            "Check those frames for mislabelled or jumping markers, or raise max_iter.",
        ),
        Check("Φ_q q̇ = ν does not hold", "backward error", v_error, CHECK_TOL, singular),
        Check("Φ_q q̈ = γ does not hold", "backward error", a_error, CHECK_TOL, singular),
        *singularity_checks(topo, pivot, conditioning, singular),
    ]
    flagged, issues = enforce("consistent_kinematics", checks, throw, ProjectionError)
    return KinematicsSolution(
        topo,
        t,
        q,
        qd,
        qdd,
        phi_initial,
        phi_max,
        iterations,
        converged,
        motion,
        fallback,
        phi_relative,
        v_error,
        a_error,
        pivot,
        conditioning,
        flagged,
        issues,
    )


def spline_kinematics(topology: Topology, points: Mapping[str, np.ndarray], t) -> Kinematics:
    """The non-consistent baseline: measured coordinates and their cubic-spline first and
    second time derivatives (the paper's §2), frame by frame."""
    X, _, t = _measure(topology, points, t)
    q = X.reshape(X.shape[0], -1)
    _, qd, qdd = interpolate(t, q)
    return Kinematics(topology, t, q, qd, qdd)
