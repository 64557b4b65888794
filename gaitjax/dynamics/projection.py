"""Mass-orthogonal projection of velocities and accelerations onto the constraint equations
(Bayo & Ledesma 1996, *Nonlinear Dynamics* 9: 113–130): consistent ``q̇``, ``q̈`` nearest a
reference motion in the kinetic-energy metric.

With ``Φᴿ`` the rigid-body and joint rows of ``Φ`` (time-independent, so ``νᴿ = 0``) and
``W = M(q) + ε C⁻²``:

    q̇ = argmin ½ (q̇ − q̇*)ᵀ W (q̇ − q̇*)   subject to   Φᴿ_q q̇ = 0
    q̈ = argmin ½ (q̈ − q̈*)ᵀ W (q̈ − q̈*)   subject to   Φᴿ_q q̈ = γᴿ(q, q̇)

i.e. ``x = x* − W⁻¹ Φᴿ_qᵀ (Φᴿ_q W⁻¹ Φᴿ_qᵀ)⁻¹ (Φᴿ_q x* − b)``: Gauss's principle of least
constraint with the reference's inertial forces as the applied ones. The drivers are left
out, so the degrees of freedom keep the reference's motion, and ``M (q̈ − q̈*)`` lies in the
span of ``Φᴿ_qᵀ``: the driver multipliers (net joint moments, base residuals) of ``M q̈`` are
those of ``M q̈*`` at the same ``q``, and only the rigid-body multipliers take up the part of
the reference that would deform the bodies (2p1v bodies add a small velocity-dependent
difference). ``ε C⁻²``, with ``C = diag(c)`` (`gaitjax.kinematics.coordinate_scales`: ``ℓ`` on
point coordinates, 1 on unit vectors) and ``ε = 10⁻⁹ tr(C M C)/n``, makes ``W`` positive
definite where massless bodies (or a 2p1v body's coordinates that carry no kinetic energy)
leave ``M`` singular; there it is the least-squares projection in the coordinates ``q/c``,
and the projection is the same in any unit of length.

Two paths, as in `gaitjax.kinematics.solve`:
- ``dense``: the reference; the formula above with Cholesky factors of ``W`` and of
  ``Φᴿ_q W⁻¹ Φᴿ_qᵀ``.
- ``tree``: the constraint set is searched by its driver rates ``s``. With the drivers held
  at their own values at ``q``, ``Φ_q = [Φᴿ_q; Φᴰ_q]`` is square, block lower triangular and
  nonsingular, so ``x = x₀ + N s`` with ``Φ_q x₀ = [b; 0]`` and ``Φ_q N = [0; I]`` (44 + 1
  forward substitutions for the whole body), and ``s`` solves the ``n_dof × n_dof`` system
  ``(Nᵀ W N) s = Nᵀ W (x* − x₀)``, ``W`` applied body by body.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from ..kinematics import Kinematics
from ..kinematics.checks import CHECK_TOL, Check, backward_error, enforce, singularity_checks
from ..kinematics.constraints import coordinate_scales, driver_values, gamma, no_motion, phi, phi_q, row_scales
from ..kinematics.measure import frame_ranges
from ..kinematics.solve import (
    cholesky,
    cholesky_solve,
    dense_singularity,
    linear_solver,
    resolve_method,
    tree_solve_transposed,
    tree_structure,
)
from ..model import Model
from ..programs import FrameProgram, chunk_by_method
from .inertia import BodyInertia
from .mass import body_mass_matrices, mass_matrix

__all__ = ["ProjectedKinematics", "mass_orthogonal_kinematics", "prepare_programs", "projection_frame"]


@dataclass(frozen=True)
class ProjectedKinematics(Kinematics):
    """`mass_orthogonal_kinematics`' result and its self-checks (docs/method.md §12), per frame.

    **Fields** (besides `Kinematics`'): `input_error` `(T,)` ``max_r |Φᴿ_r|/s_r`` of the given
    positions (`row_scales`); `velocity_error`, `acceleration_error` `(T,)` the backward errors
    of ``Φᴿ_q q̇ = 0``, ``Φᴿ_q q̈ = γᴿ``; `pivot` `(T, B)` each body's smallest relative pivot
    (the drivers held at ``q``); `flagged` `(T,)` frames failing any check; `issues` a sentence
    per failed check."""

    input_error: jax.Array
    velocity_error: jax.Array
    acceleration_error: jax.Array
    pivot: jax.Array
    flagged: jax.Array
    issues: tuple[str, ...] = ()


jax.tree_util.register_dataclass(
    ProjectedKinematics,
    data_fields=["t", "q", "qd", "qdd", "input_error", "velocity_error", "acceleration_error", "pivot", "flagged"],
    meta_fields=["topology", "issues"],
)


def _rigid_error(model: Model, q, t):
    """``max_r |Φᴿ_r(q)|/s_r`` over the rigid-body rows."""
    rows = len(model.topology.dot_rows)
    return jnp.max(jnp.abs(phi(model, no_motion(model.topology), q, t)[:rows]) / row_scales(model)[:rows])


def _dense_frame(model: Model, inertia: BodyInertia, q, qd_ref, qdd_ref, t):
    """One frame by the dense formula: the projected ``q̇``, ``q̈`` and the checks (see
    `projection_frame`)."""
    topo = model.topology
    rows = len(topo.dot_rows)
    motion = no_motion(topo)  # the rigid-body rows do not depend on the drivers
    theta = driver_values(model, q)
    J = phi_q(model, lambda s: theta, q, t)  # the drivers held where q has them: square
    A = J[:rows]
    M = mass_matrix(model, inertia, q)
    c2 = coordinate_scales(model) ** 2
    W = M + 1e-9 * jnp.sum(jnp.diag(M) * c2) / M.shape[0] * jnp.diag(1.0 / c2)
    WiAt = jsl.cho_solve(jsl.cho_factor(W), A.T)
    S = jsl.cho_factor(A @ WiAt)

    def project(x, b):
        return x - WiAt @ jsl.cho_solve(S, A @ x - b)

    qd = project(qd_ref, jnp.zeros(rows))
    g = gamma(model, motion, q, qd, t)[:rows]
    qdd = project(qdd_ref, g)
    s, c = row_scales(model)[:rows], coordinate_scales(model)
    norm = jnp.max(jnp.abs(A) @ c / s)

    def error(x, b):  # scaled as in gaitjax.kinematics.checks
        return backward_error((A @ x - b) / s, norm, x / c, b / s)

    return (
        qd,
        qdd,
        _rigid_error(model, q, t),
        error(qd, jnp.zeros(rows)),
        error(qdd, g),
        dense_singularity(model, J)[1],
    )


def _metric(model: Model, inertia: BodyInertia, q):
    """``V ↦ W V`` for `(n, k)` columns ``V``, ``W = M(q) + ε C⁻²`` applied body by body."""
    topo = model.topology
    n = topo.n_coordinates
    c2 = jnp.concatenate([coordinate_scales(model) ** 2, jnp.zeros(1)])  # the zero slot: weight 0
    blocks, trace = [], 0.0
    for _, slots, Mb in body_mass_matrices(model, inertia, q).values():
        idx = (3 * slots[:, :, None] + np.arange(3)).reshape(slots.shape[0], -1)  # (nb, 3S) coordinates
        blocks.append((np.where(slots.repeat(3, axis=1) == topo.zero, n, idx), Mb))  # the zero slot: dropped
        trace = trace + jnp.sum(jnp.diagonal(Mb, axis1=1, axis2=2) * c2[blocks[-1][0]])

    def apply(V):
        WV = jnp.zeros_like(V)
        for idx, Mb in blocks:
            Vb = jnp.concatenate([V, jnp.zeros((1, V.shape[1]), V.dtype)])[idx]
            WV = WV + jnp.zeros((n + 1, V.shape[1]), V.dtype).at[idx].add(jnp.einsum("bij,bjk->bik", Mb, Vb))[:n]
        return WV + 1e-9 * trace / n * V / c2[:n, None]

    return apply


def _tree_solution(model: Model, inertia: BodyInertia, q, qd_ref, qdd_ref, t):
    """The tree path's outputs (see `projection_frame`) and ``kkt(r_N, b)``: the solution of
    ``W x + Φᴿ_qᵀ μ = r``, ``Φᴿ_q x = b`` given ``r_N = Nᵀ r``."""
    topo = model.topology
    rows, n = len(topo.dot_rows), topo.n_coordinates
    theta = driver_values(model, q)
    factor, solve, error = linear_solver(model, lambda s: theta, "tree")  # the drivers held: Φ_q square
    _, fac = factor(q, t)
    N = jax.vmap(lambda e: solve(fac, e), out_axes=1)(jnp.eye(n)[rows:])  # (n, n_dof): Φ_q N = [0; I]
    WN = _metric(model, inertia, q)(N)
    gram = cholesky(N.T @ WN)
    zero = jnp.zeros(n - rows)

    def kkt(r_N, b):
        x0 = solve(fac, jnp.concatenate([b, zero]))
        return x0 + N @ cholesky_solve(gram, r_N - WN.T @ x0)

    qd = kkt(WN.T @ qd_ref, jnp.zeros(rows))
    g = gamma(model, no_motion(topo), q, qd, t)[:rows]
    qdd = kkt(WN.T @ qdd_ref, g)
    out = (
        qd,
        qdd,
        _rigid_error(model, q, t),
        error(fac, qd, jnp.zeros(n), rows),
        error(fac, qdd, jnp.concatenate([g, zero]), rows),
        fac.pivot,
    )
    return out, kkt, N, fac


@jax.custom_jvp
def _tree_frame(model: Model, inertia: BodyInertia, q, qd_ref, qdd_ref, t):
    """One frame through the driver rates (module docstring): the projected ``q̇``, ``q̈`` and
    the checks (see `projection_frame`), with `_tree_frame_jvp`'s derivatives."""
    return _tree_solution(model, inertia, q, qd_ref, qdd_ref, t)[0]


@_tree_frame.defjvp
def _tree_frame_jvp(primals, tangents):
    """Tangents of ``q̇``, ``q̈`` by the projection's own optimality conditions,
    ``W x + Φᴿ_qᵀ μ = W x*``, ``Φᴿ_q x = b``: differentiated, they are the same system,

        W δx + Φᴿ_qᵀ δμ = W δx* + δW (x* − x) − δΦᴿ_qᵀ μ,   Φᴿ_q δx = δb − δΦᴿ_q x,

    solved with the frame's own factors (the basis ``N`` is not differentiated; the checks have
    no derivative). ``μ`` from ``Φ_qᵀ [μ; 0] = W (x* − x)``."""
    model, inertia, q, qd_ref, qdd_ref, t = primals
    d_model, d_inertia, dq, dqd_ref, dqdd_ref, _ = tangents  # nothing here depends on t
    topo = model.topology
    rows = len(topo.dot_rows)
    out, kkt, N, fac = _tree_solution(model, inertia, q, qd_ref, qdd_ref, t)
    qd, qdd = out[:2]
    metric = _metric(model, inertia, q)

    def rigid(m, qq):
        return phi(m, no_motion(topo), qq, t)[:rows]

    def system(x, x_ref, dx_ref):
        """``Nᵀ r`` and ``−δΦᴿ_q x`` of the differentiated system."""
        dev = (x_ref - x)[:, None]
        mu = tree_solve_transposed(topo, tree_structure(topo), fac.inverse, metric(dev)[:, 0])[:rows]
        _, dW = jax.jvp(lambda m, i, a: _metric(m, i, a)(dev)[:, 0], (model, inertia, q), (d_model, d_inertia, dq))
        _, dA_mu = jax.jvp(lambda m, qq: jax.grad(lambda a: mu @ rigid(m, a))(qq), (model, q), (d_model, dq))
        _, dA_x = jax.jvp(lambda m, qq: jax.jvp(lambda a: rigid(m, a), (qq,), (x,))[1], (model, q), (d_model, dq))
        return N.T @ (metric(dx_ref[:, None])[:, 0] + dW - dA_mu), -dA_x

    dqd = kkt(*system(qd, qd_ref, dqd_ref))
    _, dg = jax.jvp(lambda m, qq, v: gamma(m, no_motion(topo), qq, v, t)[:rows], (model, q, qd), (d_model, dq, dqd))
    r_N, c = system(qdd, qdd_ref, dqdd_ref)
    dqdd = kkt(r_N, dg + c)
    return out, (dqd, dqdd, *(jnp.zeros_like(o) for o in out[2:]))


def projection_frame(model: Model, inertia: BodyInertia, q, qd_ref, qdd_ref, t, *, method: str):
    """One frame by the ``tree`` or the ``dense`` path: the projected ``(q̇, q̈)``, then the
    checks of `ProjectedKinematics`: ``max_r |Φᴿ_r(q)|/s_r``, the backward errors of
    ``Φᴿ_q q̇ = 0`` and ``Φᴿ_q q̈ = γᴿ``, and the pivots `(B,)`."""
    frame = _tree_frame if method == "tree" else _dense_frame
    return frame(model, inertia, q, qd_ref, qdd_ref, t)


_PROGRAM = FrameProgram(
    "mass_orthogonal_kinematics",
    lambda consts, f, method: projection_frame(*consts, *f, method=method),
    chunk=chunk_by_method,
)


def prepare_programs(model: Model, inertia: BodyInertia, *, method: str = "auto") -> None:
    """Start loading or compiling `mass_orthogonal_kinematics`' program for models of `model`'s
    structure in the background."""
    n = model.topology.n_coordinates
    frame = (np.zeros((1, n)), np.zeros((1, n)), np.zeros((1, n)), np.zeros(1))
    _PROGRAM.prepare((model, inertia.numpy()), frame, method=resolve_method(model.topology, method))


def mass_orthogonal_kinematics(
    model: Model, inertia: BodyInertia, positions, reference, *, method: str = "auto", throw: bool = True
) -> ProjectedKinematics:
    """Consistent velocities and accelerations at consistent positions, nearest a reference's.

    **Arguments:**
    - `model`, `inertia`: the calibrated `Model` and its `BodyInertia` (the metric ``M``).
    - `positions`: anything with `t` `(T,)` and `q` `(T, n)` satisfying the rigid-body rows
      (e.g. `consistent_kinematics`).
    - `reference`: anything with `qd`, `qdd` `(T, n)` at the same times (e.g. the spline
      derivatives of the measured coordinates, `spline_kinematics`).
    - `method`: ``auto`` (``tree`` where the model is an open tree), ``tree`` or ``dense``.
    - `throw`: raise `FlaggedFramesError` naming the frames that fail a check — positions off
      the rigid-body rows by more than `CHECK_TOL` (``max_r |Φᴿ_r|/s_r``), a projected ``q̇`` or
      ``q̈`` off its equations by more than `CHECK_TOL` in backward error, a body block near
      singular (docs/method.md §12); ``False``: return them flagged.

    **Returns:** `ProjectedKinematics` with `positions`' ``q`` and the projected ``q̇``, ``q̈``
    (``Φᴿ_q q̇ = 0`` and ``Φᴿ_q q̈ = γᴿ`` to rounding).
    """
    topo = model.topology
    t, q = np.asarray(positions.t), np.asarray(positions.q)
    qd_ref, qdd_ref = np.asarray(reference.qd), np.asarray(reference.qdd)
    for name, a in (("positions.q", q), ("reference.qd", qd_ref), ("reference.qdd", qdd_ref)):
        if a.shape != (len(t), topo.n_coordinates):
            raise ValueError(f"{name} must have shape ({len(t)}, {topo.n_coordinates}) for this model, got {a.shape}")
        bad = np.nonzero(~np.isfinite(np.asarray(a)).all(axis=1))[0]
        if bad.size:
            raise ValueError(f"{name} has NaN or infinite values at frames {frame_ranges(bad)}; fill or trim them")
    if hasattr(reference, "t") and not np.allclose(np.asarray(reference.t), t, rtol=0.0, atol=1e-9):
        raise ValueError("positions and reference are at different times; resample one to the other's")
    inertia = inertia.numpy()
    qd, qdd, input_error, v_error, a_error, pivot = _PROGRAM(
        (model, inertia), (q, qd_ref, qdd_ref, t), method=resolve_method(topo, method)
    )
    bad = np.nonzero(~(np.isfinite(np.asarray(qd)).all(axis=1) & np.isfinite(np.asarray(qdd)).all(axis=1)))[0]
    if bad.size:
        raise ValueError(
            f"the mass-orthogonal projection failed at frames {frame_ranges(bad)} (a singular metric "
            "on the constraint set: bodies without mass on a free degree of freedom, or a singular "
            "driver at those poses); give those bodies mass, or use the drivers' derivatives"
        )
    fix = "Check those frames for a joint at a singular pose, or trim them."
    checks = [
        Check(
            "the positions are off the rigid-body constraints",
            "max|Φᴿ_r|/s_r",
            input_error,
            CHECK_TOL,
            "Give positions that satisfy them: consistent_kinematics' (spline_kinematics' are the measured "
            "coordinates, which do not).",
        ),
        Check("Φᴿ_q q̇ = 0 does not hold", "backward error", v_error, CHECK_TOL, fix),
        Check("Φᴿ_q q̈ = γᴿ does not hold", "backward error", a_error, CHECK_TOL, fix),
        *singularity_checks(topo, pivot, np.ones((len(t), 0)), fix),
    ]
    flagged, issues = enforce("mass_orthogonal_kinematics", checks, throw)
    return ProjectedKinematics(topo, t, q, qd, qdd, input_error, v_error, a_error, pivot, flagged, issues)
