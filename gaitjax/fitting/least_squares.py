"""Levenberg–Marquardt on the objective's weighted residuals (`weighted_residuals`).

The objective is a sum of squares, ``J(z) = |r(z)|²`` in the optimizer's scaled units ``z``
(`FitProblem.scales`), so each step solves

    (JᵣᵀJᵣ + μ D) δ = −Jᵣᵀ r,     D = diag(JᵣᵀJᵣ),

with the damping ``μ`` raised after a step that does not lower ``J`` and lowered after one that
does about as well as the linear model predicts (Nielsen's rule). Entries on a bound that the
gradient pushes against are held; an entry a step would carry past its bound is set on it and
the rest solved again.

The Jacobian ``Jᵣ`` comes from one linearization of the whole pipeline per step and trial
(`jax.linearize`; each trial its own compiled call, `FitProblem.per_trial`, the whole-subject
blocks summed):

- a forward tangent per entry of the whole-subject kinds (masses, centres of mass, lengths, …);
- for the `driver_spline` coefficients, which reach a frame through that frame's ``θ, θ̇, θ̈``
  alone: a forward tangent per driver value moved at *every* frame gives every frame's own
  column of the point rows, and a reverse sweep per residual component (force and moment,
  summed over frames; the same linearization transposed, not a second pass through the
  pipeline) every frame's row of the dynamic terms; the chain rule through the four
  cubic B-splines nonzero at a frame gives the coefficients' columns;
- the acceleration rows (`acceleration_rows`) are linear in the coefficients: their columns
  are the B-splines' second derivatives, without a tangent.

``JᵣᵀJᵣ`` is assembled frame by frame: banded in each trial's coefficients (bandwidth
``4 n_dof − 1``), dense in the whole-subject entries, and solved by a banded Cholesky
factorization and a Schur complement; ``N_cc`` leaves the program in its banded form
(``4 n_dof`` rows, 1/18 of the dense matrix on the walking example). A step costs about eight
gradients of the objective (0.7 s against 0.09 s on the walking example, whose dynamics pass
takes 15 steps) and does the work of many first-order ones.
"""

from __future__ import annotations

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..programs import Program
from .fit import FitReport, check_start
from .objective import (
    TERMS,
    FitProblem,
    acceleration_rows,
    acceleration_weight,
    objective_terms,
    padded,
    trial_objective_terms,
    weighted_residuals,
)
from .parameters import Bounds, Parameters

__all__ = ["fit_least_squares", "normal_equations"]


def _spline_windows(basis: jax.Array) -> jax.Array:
    """`(T, 4)` indices of the four B-splines nonzero at each frame (`bspline_basis`)."""
    K = basis.shape[2]
    first = jnp.argmax(jnp.any(basis != 0, axis=0), axis=1)
    return jnp.minimum(first, K - 4)[:, None] + jnp.arange(4)


def _normal_equations(problem: FitProblem, params: Parameters):
    """``(N_gg, b_g, [(N_cc, N_cg, b_c) per trial], J, max_r |Φ_r|/s_r)`` at `params`: the blocks of
    ``N = JᵣᵀJᵣ`` and ``b = Jᵣᵀ r`` in scaled units, ``g`` the whole-subject kinds
    (`FitProblem.flat_z` order), ``c`` a trial's `driver_spline` coefficients, ``N_cc`` banded
    (`scipy.linalg.cholesky_banded`'s upper form, ``(4 n_dof, K n_dof)``); ``J = |r|²``. The
    prior's rows are left out of ``N`` and ``b`` (`fit_least_squares` adds ``diag(w)``, ``w z``)."""
    spline = params.driver_spline
    whole = replace(params, driver_spline=None)
    n_dof = problem.model.topology.n_dof
    frames = [tr.t.shape[0] for tr in problem.trials]
    local0 = tuple(jnp.zeros((T, 3, n_dof)) for T in frames)

    def rows(p, local):  # per trial: tracking (T, 3P) and dynamics (T, 6) rows
        res, worst = weighted_residuals(problem, replace(p, driver_spline=spline), local)
        dyn = [jnp.concatenate(fm, axis=1) for fm in zip(res["force"], res["moment"], strict=True)]
        return res["tracking"], dyn, worst

    (track, dyn, worst), linear = jax.linearize(rows, whole, local0)
    accel = acceleration_rows(problem, params)  # linear in the coefficients alone: their rows are known
    r = [jnp.concatenate(a, axis=1) for a in zip(track, dyn, accel, strict=True)]
    zero_p = jax.tree.map(jnp.zeros_like, whole)
    if whole.kinds:  # one tangent per whole-subject entry
        scale, unravel = ravel_pytree(replace(problem.scales, driver_spline=None))
        Jg = jax.vmap(
            lambda v: [
                jnp.concatenate((*a, jnp.zeros_like(c)), axis=1)
                for a, c in zip(zip(*linear(v, local0)[:2], strict=True), accel, strict=True)
            ]
        )(jax.vmap(unravel)(jnp.diag(scale)))  # per trial (G, T, R); the acceleration rows do not move
    else:
        Jg = [jnp.zeros((0,) + a.shape) for a in r]
    Ngg = sum(jnp.einsum("gtr,htr->gh", j, j) for j in Jg)
    bg = sum(jnp.einsum("gtr,tr->g", j, a) for j, a in zip(Jg, r, strict=True))
    blocks = []
    if spline is not None:
        # tracking rows: forward, one tangent per driver value θ_d moved at every frame
        position = jnp.zeros((3, 1)).at[0].set(1.0)

        def along(d):
            return tuple(jnp.broadcast_to(position * (jnp.arange(n_dof) == d), (T, 3, n_dof)) for T in frames)

        L_track = jax.vmap(lambda d: linear(zero_p, along(d))[0])(jnp.arange(n_dof))  # per trial (n, T, 3P)
        # dynamics rows: reverse, one cotangent per residual component at every frame, by
        # transposing the linearization (a VJP would trace and linearize the pipeline again)
        pull = jax.linear_transpose(lambda u: linear(zero_p, u)[1], local0)
        L_dyn = jax.vmap(lambda e: pull([jnp.broadcast_to(e, (T, 6)) for T in frames])[0])(jnp.eye(6))
        scales = problem.scales.driver_spline
        band = 4 * n_dof  # a frame couples four consecutive knots: bandwidth 4 n_dof − 1
        for trial, Lt, Ld, j, a, s in zip(problem.trials, L_track, L_dyn, Jg, r, scales, strict=True):
            T = a.shape[0]
            K = trial.basis.shape[2]
            window = _spline_windows(trial.basis)  # (T, 4)
            Bw = jnp.take_along_axis(trial.basis, window[None], axis=2)  # (3, T, 4)
            sw = s[window]  # (T, 4, n)
            # the rows' derivatives by the four active coefficients of every driver: (T, 4 n, R)
            rho = acceleration_weight(problem) * trial.counted
            Lc = jnp.concatenate(
                [
                    jnp.einsum("tj,dtr,tjd->tjdr", Bw[0], Lt, sw),
                    jnp.einsum("atj,ktad,tjd->tjdk", Bw, Ld, sw),
                    jnp.einsum("t,tj,tjd,de->tjde", rho, Bw[2], sw, jnp.eye(n_dof)),
                ],
                axis=3,
            ).reshape(T, 4 * n_dof, -1)
            index = (window[:, :, None] * n_dof + jnp.arange(n_dof)).reshape(T, 4 * n_dof)
            # banded, upper form: entry (i, j ≥ i) at row u + i − j, column j
            rows, cols = index[:, :, None], jnp.broadcast_to(index[:, None, :], (T, 4 * n_dof, 4 * n_dof))
            upper = cols >= rows
            Ncc = (
                jnp.zeros((band, K * n_dof))
                .at[jnp.where(upper, band - 1 + rows - cols, 0), cols]
                .add(jnp.where(upper, jnp.einsum("tir,tjr->tij", Lc, Lc), 0.0))
            )
            Ncg = jnp.zeros((K * n_dof, Jg[0].shape[0])).at[index].add(jnp.einsum("tir,gtr->tig", Lc, j))
            bc = jnp.zeros(K * n_dof).at[index].add(jnp.einsum("tir,tr->ti", Lc, a))
            blocks.append((Ncc, Ncg, bc))
    value = sum(jnp.sum(a**2) for a in r)
    return Ngg, bg, blocks, value, worst


#: One trial's blocks of ``JᵣᵀJᵣ`` and ``Jᵣᵀr``, ``|r|²`` and ``max_r |Φ_r|/s_r`` (a `FitProblem.per_trial` problem).
trial_normal_equations = Program("normal_equations", _normal_equations)


def normal_equations(problem: FitProblem, params: Parameters):
    """`_normal_equations` of the whole problem, each trial one compiled call
    (`FitProblem.per_trial`): the whole-subject blocks summed, each trial's own kept."""
    parts = [_unpadded(trial_normal_equations(*padded(p, q)), q) for p, q in problem.per_trial(params)]
    if len(parts) == 1:
        return parts[0]
    return (
        sum(a[0] for a in parts),
        sum(a[1] for a in parts),
        [b for a in parts for b in a[2]],
        sum(a[3] for a in parts),
        jnp.max(jnp.stack([a[4] for a in parts])),
    )


def _unpadded(equations, params: Parameters):
    """`_normal_equations` of a `padded` problem, each trial's blocks cut to the coefficients of
    `params` (row-major ``(K, n_dof)``: the padding's rows and columns follow the trial's own), on the host."""
    Ngg, bg, blocks, value, worst = equations
    sizes = [c.size for c in params.driver_spline or ()]
    cut = [
        (np.asarray(Ncc)[:, :k], np.asarray(Ncg)[:k], np.asarray(bc)[:k])
        for (Ncc, Ncg, bc), k in zip(blocks, sizes, strict=True)
    ]
    return Ngg, bg, cut, value, worst


class _Normal:
    """``N = JᵣᵀJᵣ + diag(w)`` and ``b = Jᵣᵀr + w z`` (the prior's weights `w` included) in blocks: dense for
    the whole-subject entries ``g``, banded for each trial's spline coefficients ``c`` (a frame
    couples four consecutive knots: bandwidth ``4 n_dof − 1``)."""

    def __init__(self, Ngg, bg, blocks, z, w, n_dof):
        G = len(bg)
        self.G, self.u = G, 4 * n_dof - 1
        u = self.u  # N_cc's diagonal is row u of its banded form
        self.Ngg = np.asarray(Ngg) + np.diag(w[:G])
        self.bg = np.asarray(bg) + w[:G] * z[:G]
        self.Ncc, self.Ncg, self.bc = [], [], []
        at = G
        for Ncc, Ncg, bc in blocks:
            k = len(bc)
            banded = np.array(Ncc)
            banded[u] += w[at : at + k]
            self.Ncc.append(banded)
            self.Ncg.append(np.asarray(Ncg))
            self.bc.append(np.asarray(bc) + w[at : at + k] * z[at : at + k])
            at += k
        diag = np.concatenate([np.diag(self.Ngg), *(a[u] for a in self.Ncc)])
        self.D = np.maximum(diag, 1e-12 * diag.max())

    def _banded(self, ab, d):
        """``A + diag(d)`` of `A` in `scipy.linalg.cholesky_banded`'s upper form `ab`."""
        ab = ab.copy()
        ab[self.u] += d
        return ab

    def solve(self, mu: float, fixed: np.ndarray, target: np.ndarray) -> np.ndarray:
        """The step ``δ = −(N + μ D)⁻¹ b`` with the entries `fixed` set to `target`, by the Schur
        complement on ``g`` (a fixed entry's diagonal outweighs its row by 10¹²)."""
        from scipy.linalg import cho_solve_banded, cholesky_banded

        G, at = self.G, self.G
        H = np.where(fixed, 1e12 * self.D, 0.0)
        D = mu * self.D + H
        f = H * target - np.concatenate([self.bg, *self.bc])
        S = self.Ngg + np.diag(D[:G])
        rhs = f[:G].copy()
        factors = []
        for A, C in zip(self.Ncc, self.Ncg, strict=True):
            k = A.shape[1]
            chol = cholesky_banded(self._banded(A, D[at : at + k]))
            X = cho_solve_banded((chol, False), np.column_stack([C, f[at : at + k]]))  # A⁻¹ [N_cg  f_c]
            S -= C.T @ X[:, :G]
            rhs -= C.T @ X[:, G]
            factors.append((chol, C, f[at : at + k]))
            at += k
        dg = np.linalg.solve(S, rhs)
        steps = [dg]
        for chol, C, fc in factors:
            steps.append(cho_solve_banded((chol, False), fc - C @ dg))
        return np.concatenate(steps)

    def predicted(self, step: np.ndarray) -> float:
        """The linear model's decrease of ``J``: ``−(2 bᵀδ + δᵀ N δ)``."""
        from scipy.linalg.blas import dsbmv

        G, at = self.G, self.G
        dg = step[:G]
        quad = dg @ self.Ngg @ dg
        lin = self.bg @ dg
        for A, C, bc in zip(self.Ncc, self.Ncg, self.bc, strict=True):
            dc = step[at : at + len(bc)]
            quad += dc @ dsbmv(self.u, 1.0, A, dc) + 2 * dc @ C @ dg  # BLAS: A dc, A in its upper band
            lin += bc @ dc
            at += len(bc)
        return -(2 * lin + quad)


def fit_least_squares(
    problem: FitProblem,
    params0: Parameters | None = None,
    *,
    steps: int = 30,
    bounds: Bounds | None = None,
    rtol: float = 1e-6,
    damping: float = 1e-3,
    progress=None,
) -> FitReport:
    """Minimize the objective of `problem` by Levenberg–Marquardt (module docstring).

    **Arguments:**
    - `problem`, `params0`, `bounds`: as in `fit`; `drivers` (one value per frame) is not
      fitted here (its normal matrix would be dense in every frame pair): use `driver_spline`.
    - `steps`: at most this many linearizations (accepted steps).
    - `rtol`: converged when an accepted step lowers the objective by less than `rtol` of it.
    - `damping`: the starting ``μ``.
    - `progress`: called with a line of text after every linearization, or ``None``.

    **Returns:** a `FitReport` (`history`: the objective at every linearization point).
    """
    params0 = problem.initial if params0 is None else params0
    if params0.kinds != problem.free:
        raise ValueError(f"params0 has kinds {params0.kinds} but the problem fits {problem.free}")
    if params0.drivers is not None:
        raise ValueError(
            "fit_least_squares does not fit per-frame 'drivers' corrections: fit 'driver_spline' instead, "
            "or use fit() with an optax optimizer"
        )
    bounds = problem.bounds() if bounds is None else bounds
    bounds.check(params0)
    original, given = problem, params0
    problem = problem.padded()  # every step in the shapes of the trials' length buckets
    params0, bounds = problem.pad(params0), Bounds(problem.pad(bounds.lower), problem.pad(bounds.upper))
    start, moved = bounds.project(params0)
    for p, q in problem.per_trial(start):  # a step's two programs built at once, in the background
        trial_normal_equations.prepare(*padded(p, q))
        trial_objective_terms.prepare(*padded(p, q))
    lower, upper = (np.asarray(problem.flat_z(side)) for side in (bounds.lower, bounds.upper))
    w = np.asarray(problem.prior_weights())
    params, value, mu, grow = start, None, damping, 2.0
    history, projected = [], []
    status, message = "max_steps", f"stopped after {steps} steps"
    z = np.asarray(problem.flat_z(start))
    for _ in range(steps):
        Ngg, bg, blocks, J, worst = normal_equations(problem, params)
        if value is None:
            check_start(problem, worst)
            value = float(J) + float(w @ z**2)
            history.append(value)
        normal = _Normal(Ngg, bg, blocks, z, w, problem.model.topology.n_dof)
        gradient = np.concatenate([normal.bg, *normal.bc])
        held = ((z <= lower) & (gradient > 0)) | ((z >= upper) & (gradient < 0))
        while mu < 1e12:  # damp until a step lowers J
            step = _bounded_step(normal, mu, held, z, lower, upper)
            trial, n_moved = bounds.project(problem.unflat_z(params, z + step))
            z_trial = np.asarray(problem.flat_z(trial))
            step = z_trial - z
            J_new, (_, worst_new) = objective_terms(problem, trial)
            J_new = float(J_new)
            predicted = normal.predicted(step)
            rho = (value - J_new) / predicted if predicted > 0 else -1.0
            if np.isfinite(J_new) and float(worst_new) <= problem.tol and rho > 0:
                mu *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
                grow = 2.0
                break
            mu *= grow
            grow *= 2
        else:
            status, message = "converged", "no step lowers the objective (the damping reached its limit)"
            break
        params, z, previous, value = trial, z_trial, value, J_new
        history.append(value)
        projected.append(int(n_moved))
        if progress is not None:
            progress(f"fit step {len(projected)}: objective {value:.6g}")
        if previous - value <= rtol * abs(value):
            status, message = "converged", f"a step lowered the objective by less than {rtol:g} of it"
            break
    return FitReport(
        given,
        original.cut(start),
        given if params is params0 else original.cut(params),
        np.array(history),
        _terms(problem, start),
        _terms(problem, params),
        status,
        message,
        np.array(projected, dtype=int),
        int(moved),
    )


def _bounded_step(normal: _Normal, mu: float, held, z, lower, upper) -> np.ndarray:
    """A damped step inside the box: entries `held` stay, and an entry the step carries past a
    bound is set on it and the rest solved again (a few rounds)."""
    fixed, target = held.copy(), np.zeros_like(z)
    for _ in range(8):
        step = normal.solve(mu, fixed, target)
        out = ((z + step < lower) | (z + step > upper)) & ~fixed
        if not out.any():
            break
        target[out] = np.clip(z + step, lower, upper)[out] - z[out]
        fixed |= out
    return step


def _terms(problem: FitProblem, params: Parameters) -> dict[str, float]:
    _, (terms, _) = objective_terms(problem, params)
    return {k: float(terms[k]) for k in TERMS}
