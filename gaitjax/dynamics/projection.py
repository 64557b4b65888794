"""Mass-orthogonal projection of velocities and accelerations onto the constraint equations
(Bayo & Ledesma 1996, *Nonlinear Dynamics* 9: 113–130): consistent ``q̇``, ``q̈`` nearest a
reference motion in the kinetic-energy metric.

With ``Φᴿ`` the rigid-body and joint rows of ``Φ`` (time-independent, so ``νᴿ = 0``) and
``W = M(q) + ε I``:

    q̇ = argmin ½ (q̇ − q̇*)ᵀ W (q̇ − q̇*)   subject to   Φᴿ_q q̇ = 0
    q̈ = argmin ½ (q̈ − q̈*)ᵀ W (q̈ − q̈*)   subject to   Φᴿ_q q̈ = γᴿ(q, q̇)

i.e. ``x = x* − W⁻¹ Φᴿ_qᵀ (Φᴿ_q W⁻¹ Φᴿ_qᵀ)⁻¹ (Φᴿ_q x* − b)``: Gauss's principle of least
constraint with the reference's inertial forces as the applied ones. The drivers are left
out, so the degrees of freedom keep the reference's motion, and ``M (q̈ − q̈*)`` lies in the
span of ``Φᴿ_qᵀ``: the driver multipliers (net joint moments, base residuals) of ``M q̈`` are
those of ``M q̈*`` at the same ``q``, and only the rigid-body multipliers take up the part of
the reference that would deform the bodies (2p1v bodies add a small velocity-dependent
difference). ``ε = 10⁻⁹ tr(M)/n`` makes ``W`` positive definite where massless bodies leave
``M`` singular; there it is the plain least-squares projection.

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


import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from ..kinematics import Kinematics
from ..kinematics.constraints import driver_values, gamma, no_motion, phi_q
from ..kinematics.measure import frame_ranges
from ..kinematics.solve import _linear_solver, resolve_method
from ..model import Model
from ..programs import FrameProgram, chunk_by_method
from .inertia import BodyInertia
from .mass import body_mass_matrices, mass_matrix

__all__ = ["mass_orthogonal_kinematics", "prepare_programs", "projection_frame"]


def _dense_frame(model: Model, inertia: BodyInertia, q, qd_ref, qdd_ref, t):
    """One frame by the dense formula: the projected ``q̇`` and ``q̈``."""
    topo = model.topology
    rows = len(topo.dot_rows)
    motion = no_motion(topo)  # the rigid-body rows do not depend on the drivers
    A = phi_q(model, motion, q, t)[:rows]
    M = mass_matrix(model, inertia, q)
    W = M + 1e-9 * jnp.trace(M) / M.shape[0] * jnp.eye(M.shape[0])
    WiAt = jsl.cho_solve(jsl.cho_factor(W), A.T)
    S = jsl.cho_factor(A @ WiAt)

    def project(x, b):
        return x - WiAt @ jsl.cho_solve(S, A @ x - b)

    qd = project(qd_ref, jnp.zeros(rows))
    return qd, project(qdd_ref, gamma(model, motion, q, qd, t)[:rows])


def _tree_frame(model: Model, inertia: BodyInertia, q, qd_ref, qdd_ref, t):
    """One frame through the driver rates (module docstring): the projected ``q̇`` and ``q̈``."""
    topo = model.topology
    rows, n = len(topo.dot_rows), topo.n_coordinates
    theta = driver_values(model, q)
    motion = lambda s: theta  # noqa: E731  (the drivers held where q has them: Φ_q square at q)
    factor, solve = _linear_solver(model, motion, "tree")
    _, fac = factor(q, t)
    N = jax.vmap(lambda e: solve(fac, e), out_axes=1)(jnp.eye(n)[rows:])  # (n, n_dof): Φ_q N = [0; I]
    mats = body_mass_matrices(model, inertia, q).values()
    eps = 1e-9 * sum(jnp.sum(jnp.trace(Mb, axis1=1, axis2=2)) for _, _, Mb in mats) / n
    WN = eps * N
    for _, slots, Mb in mats:  # W N, body by body
        idx = (3 * slots[:, :, None] + np.arange(3)).reshape(slots.shape[0], -1)  # (nb, 3S) coordinates
        idx = np.where(slots.repeat(3, axis=1) == topo.zero, n, idx)  # the zero slot: dropped
        Nb = jnp.concatenate([N, jnp.zeros((1, N.shape[1]))])[idx]
        WN = WN + jnp.zeros((n + 1, N.shape[1])).at[idx].add(jnp.einsum("bij,bjk->bik", Mb, Nb))[:n]
    gram = jsl.cho_factor(N.T @ WN)

    def project(x_ref, b):
        x0 = solve(fac, jnp.concatenate([b, jnp.zeros(n - rows)]))
        return x0 + N @ jsl.cho_solve(gram, WN.T @ (x_ref - x0))

    qd = project(qd_ref, jnp.zeros(rows))
    return qd, project(qdd_ref, gamma(model, motion, q, qd, t)[:rows])


def projection_frame(model: Model, inertia: BodyInertia, q, qd_ref, qdd_ref, t, *, method: str):
    """One frame: the projected ``(q̇, q̈)`` by the ``tree`` or the ``dense`` path."""
    frame = _tree_frame if method == "tree" else _dense_frame
    return frame(model, inertia, q, qd_ref, qdd_ref, t)


_PROGRAM = FrameProgram("mass_orthogonal_kinematics",
                        lambda consts, f, method: projection_frame(*consts, *f, method=method),
                        chunk=chunk_by_method)  # fmt: skip


def prepare_programs(model: Model, inertia: BodyInertia, *, method: str = "auto") -> None:
    """Start loading or compiling `mass_orthogonal_kinematics`' program for models of `model`'s
    structure in the background."""
    n = model.topology.n_coordinates
    frame = (np.zeros((1, n)), np.zeros((1, n)), np.zeros((1, n)), np.zeros(1))
    _PROGRAM.prepare((model, inertia.numpy()), frame, method=resolve_method(model.topology, method))


def mass_orthogonal_kinematics(model: Model, inertia: BodyInertia, positions, reference, *,
                               method: str = "auto") -> Kinematics:
    """Consistent velocities and accelerations at consistent positions, nearest a reference's.

    **Arguments:**
    - `model`, `inertia`: the calibrated `Model` and its `BodyInertia` (the metric ``M``).
    - `positions`: anything with `t` `(T,)` and `q` `(T, n)` satisfying the rigid-body rows
      (e.g. `consistent_kinematics`).
    - `reference`: anything with `qd`, `qdd` `(T, n)` at the same times (e.g. the spline
      derivatives of the measured coordinates, `spline_kinematics`).
    - `method`: ``auto`` (``tree`` where the model is an open tree), ``tree`` or ``dense``.

    **Returns:** `Kinematics` with `positions`' ``q`` and the projected ``q̇``, ``q̈``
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
    qd, qdd = _PROGRAM((model, inertia), (q, qd_ref, qdd_ref, t), method=resolve_method(topo, method))
    bad = np.nonzero(~(np.isfinite(np.asarray(qd)).all(axis=1) & np.isfinite(np.asarray(qdd)).all(axis=1)))[0]
    if bad.size:
        raise ValueError(f"the mass-orthogonal projection failed at frames {frame_ranges(bad)} (a singular metric "
                         "on the constraint set: bodies without mass on a free degree of freedom, or a singular "
                         "driver at those poses); give those bodies mass, or use the drivers' derivatives")
    return Kinematics(topo, t, q, qd, qdd)
