"""Gradient-based fitting with any optax optimizer, inside bounds, with a report.

The optimizer sees the parameters in scaled units ``z = (p − p_ref) / s`` (`FitProblem.scales`:
1 cm for lengths and offsets, 0.01 rad for angles, 10 % of the table for masses …), so that one
learning rate suits every kind. After each step the parameters are projected back into the
bounds. A step whose objective is not finite, or exceeds `diverge` times the starting value,
stops the fit: the report says so and keeps the original parameters.

```python
report = fit(problem, steps=300)                             # Adam, cosine-decayed
report = fit(problem, optimizer=optax.lbfgs(), steps=50)     # or any optax optimizer
print(report.summary()); model, inertia = problem.apply(report.params)
```
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache, partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..kinematics import ProjectionError
from .objective import TERMS, FitProblem, objective_and_gradient, objective_terms
from .parameters import Bounds, Parameters

__all__ = ["FitReport", "fit", "default_optimizer"]


@dataclass(frozen=True)
class FitReport:
    """What a fit did.

    **Fields:**
    - `params0`: the parameters as given; `start`: them projected into the bounds (the fit's
      starting point); `params`: the best iterate (the lowest objective), or `params0` when
      the fit diverged.
    - `history` `(k,)`: the objective at every iterate evaluated, `start` first.
    - `terms0`, `terms`: each weighted term (`TERMS`) at `start` and at `params`.
    - `status`: ``converged`` (the objective changed by less than `rtol` for `patience`
      steps), ``max_steps``, ``diverged`` or ``projection`` (a step went where the projection
      did not converge); `message` says why in words.
    - `projected` `(k − 1,)`: entries moved back into the bounds after each step;
      `initial_projected`: entries of `params0` outside the bounds.
    """

    params0: Parameters
    start: Parameters
    params: Parameters
    history: np.ndarray
    terms0: dict[str, float]
    terms: dict[str, float]
    status: str
    message: str
    projected: np.ndarray
    initial_projected: int

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def steps(self) -> int:
        return len(self.history) - 1

    @staticmethod
    def shares(terms: dict[str, float]) -> dict[str, float]:
        """Each term's fraction of the objective."""
        total = sum(terms.values())
        return {k: v / total if total else 0.0 for k, v in terms.items()}

    def summary(self) -> str:
        """A few lines for a terminal: status, objective and term shares before and after."""
        before, after = self.shares(self.terms0), self.shares(self.terms)
        lines = [
            f"fit {self.status} after {self.steps} steps: {self.message}",
            f"objective {sum(self.terms0.values()):.6g} → {sum(self.terms.values()):.6g}",
        ]
        lines += [
            f"  {k:9s} {self.terms0[k]:12.6g} ({100 * before[k]:5.1f} %) → {self.terms[k]:12.6g} "
            f"({100 * after[k]:5.1f} %)"
            for k in TERMS
        ]
        if self.initial_projected or self.projected.sum():
            lines.append(
                f"bounds: {self.initial_projected} starting entries and "
                f"{int(self.projected.sum())} entries over {int((self.projected > 0).sum())} "
                "steps projected back"
            )
        return "\n".join(lines)


@lru_cache(maxsize=16)
def default_optimizer(steps: int) -> optax.GradientTransformation:
    """Adam, learning rate 0.1 (scaled units: 1 mm for a length) decaying by a cosine to
    10⁻³ over `steps`; one object per `steps`, so that every fit of that many steps runs one
    compiled optimizer step."""
    return optax.adam(optax.cosine_decay_schedule(0.1, max(steps, 1), alpha=0.01))


def _floats(terms) -> dict[str, float]:
    return {k: float(v) for k, v in terms.items()}


@partial(jax.jit, static_argnames="optimizer")
def _step(problem: FitProblem, bounds: Bounds, z, state, value, grad_p, *, optimizer):
    """One optimizer step in scaled units, projected into `bounds`: ``(z, state, moved)``.
    Compiled once per optimizer object (optax's transformations are closures, compared by
    identity: a new ``optax.adam(0.1)`` is another program) and problem structure: the problem
    and the bounds are arguments, not constants, and `fit` gives it the problem
    `FitProblem.padded`, so a fit of another subject or of a trial in the same length bucket
    reuses the program (and JAX's persistent cache can serve it to another process)."""
    grad = grad_p.map(lambda _, g, s: g * s, problem.scales)  # ∂J/∂z
    kwargs = {}
    if isinstance(optimizer, optax.GradientTransformationExtraArgs):
        kwargs = dict(value=value, grad=grad, value_fn=lambda zz: objective_terms(problem, problem.to_p(zz))[0])
    delta, state = optimizer.update(grad, state, z, **kwargs)
    p, moved = bounds.project(problem.to_p(optax.apply_updates(z, delta)))
    return problem.to_z(p), state, moved


def check_start(problem: FitProblem, worst) -> None:
    """Refuse a start where the projection does not converge (`worst`: ``max_r |Φ_r|/s_r``
    over every frame): the implicit derivatives there would not be those of a root."""
    if not float(worst) <= problem.tol:
        raise ProjectionError(
            f"the projection does not converge at the starting parameters (max_r |Φ_r|/s_r = {float(worst):.3g} > "
            f"tol = {problem.tol:g}): its implicit derivatives would not be those of a root. Check the trials "
            "(consistent_kinematics names the frames), or raise max_iter of fit_problem",
            np.zeros(0, int),
            (),
        )


def fit(
    problem: FitProblem,
    params0: Parameters | None = None,
    *,
    optimizer: optax.GradientTransformation | None = None,
    steps: int = 200,
    bounds: Bounds | None = None,
    rtol: float = 1e-9,
    patience: int = 5,
    diverge: float = 10.0,
) -> FitReport:
    """Minimize the objective of `problem` over its free parameters.

    **Arguments:**
    - `problem`: a `FitProblem`.
    - `params0`: starting `Parameters` (default `problem.initial`, the table), with exactly
      the problem's free kinds.
    - `optimizer`: any optax `GradientTransformation` (default `default_optimizer(steps)`);
      those needing ``value``, ``grad`` and ``value_fn`` (e.g. `optax.lbfgs`) receive them.
      Its step is compiled once per optimizer object: give later fits the same object (a
      fresh ``optax.lbfgs()``, whose line search evaluates the objective, compiles again).
    - `steps`: at most this many optimizer steps.
    - `bounds`: `Bounds` on the parameters (default `problem.bounds()`).
    - `rtol`, `patience`: converged when the relative change of the objective stays below
      `rtol` for `patience` consecutive steps.
    - `diverge`: stop (and keep `params0`) if the objective exceeds `diverge` × its starting
      value or is not finite.

    **Returns:** a `FitReport`.
    """
    params0 = problem.initial if params0 is None else params0
    if params0.kinds != problem.free:
        raise ValueError(f"params0 has kinds {params0.kinds} but the problem fits {problem.free}")
    bounds = problem.bounds() if bounds is None else bounds
    bounds.check(params0)
    if not diverge > 1:
        raise ValueError(f"diverge must be > 1, got {diverge}")
    original, given = problem, params0
    problem = problem.padded()  # every step in the shapes of the trials' length buckets
    params0, bounds = problem.pad(params0), Bounds(problem.pad(bounds.lower), problem.pad(bounds.upper))
    start, moved = bounds.project(params0)
    optimizer = default_optimizer(steps) if optimizer is None else optimizer
    update = partial(_step, optimizer=optimizer)
    z = problem.to_z(start)
    state = optimizer.init(z)
    (value, (terms0, phi0)), grad = objective_and_gradient(problem, start)
    check_start(problem, phi0)
    history, projected = [float(value)], []
    best = (float(value), start, terms0)
    status, message, calm = "max_steps", f"stopped after {steps} steps", 0
    for _ in range(steps):
        z, state, n = update(problem, bounds, z, state, value, grad)
        projected.append(int(n))
        (value, (terms, phi)), grad = objective_and_gradient(problem, problem.to_p(z))
        v = float(value)
        history.append(v)
        if not float(phi) <= problem.tol:
            status = "projection"
            message = (
                f"step {len(history) - 1} went where the projection does not converge (max_r |Φ_r|/s_r = "
                f"{float(phi):.3g} > tol = {problem.tol:g}), so its gradient is not that of a root; the best "
                "parameters before it kept — lower the learning rate, tighten the bounds or raise max_iter"
            )
            history.pop()
            projected.pop()
            break
        finite = np.isfinite(v) and all(bool(jnp.isfinite(g).all()) for g in jax.tree.leaves(grad))
        if not finite or v > diverge * history[0]:
            status = "diverged"
            message = (
                f"objective {v:.4g} at step {len(history) - 1} (start {history[0]:.4g}); "
                "original parameters kept — lower the learning rate or tighten the bounds"
            )
            break
        if v < best[0]:
            best = (v, problem.to_p(z), terms)
        calm = calm + 1 if abs(history[-2] - v) <= rtol * abs(v) else 0
        if calm >= patience:
            status, message = "converged", f"relative change below {rtol:g} for {patience} steps"
            break
    params, terms = (params0, terms0) if status == "diverged" else best[1:]
    return FitReport(
        given,
        original.cut(start),
        given if params is params0 else original.cut(params),
        np.array(history),
        _floats(terms0),
        _floats(terms),
        status,
        message,
        np.array(projected, dtype=int),
        int(moved),
    )
