"""The fitting objective: the whole pipeline as one differentiable function of the parameters.

For parameters ``p`` (`Parameters`), every trial runs measured points → unit vectors →
driver histories ``θ(t)`` (cubic splines) → per frame, the consistent ``q*`` of
``Φ(q, p, θ) = 0`` (implicit derivatives, `gaitjax.fitting.projection`) and ``q̇``, ``q̈``
(`derivatives`: from the drivers' splines, or the measured coordinates' spline derivatives
projected mass-orthogonally as `gaitjax.pipeline`'s ``consistent`` variant) → inverse
dynamics → base residual force ``F`` and moment ``M``. Frames are `vmap`ped; trials of
one subject (any number, any lengths) share the parameters and add up: each trial runs as a
problem of its own (`FitProblem.per_trial`) through the same compiled programs, padded to
its length bucket (`pad_trial`: frames to a multiple of `FRAME_BUCKET`, the padding weighing
nothing), so another trial of a nearby length compiles nothing and the programs do not grow
with the trials. The objective is

    J(p) = w_track · mean |r(q*) + R d − r_meas|² / σ_p²      (points, over frames and points)
         + w_force · mean |F|² / σ_F² + w_moment · mean |M|² / σ_M²   (over frames)
         + w_acc · mean (B̈ c)² / σ_a²                      (the corrections' accelerations)
         + Σ w_prior,k ((p − p_ref) / s)²                     (over the fitted entries)

with ``R d`` the point offsets (`Parameters.offsets`, zero if not fitted), ``p_ref`` the
table (or the given reference) and ``s`` the per-kind `scales`, the same scales the optimizer
sees parameters in (`gaitjax.fitting.fit`).

```python
trials = [make_trial(model.topology, points, t, loads) for points, t, loads in data]
problem = fit_problem(model, trials, inertia=inertia, free=("lengths", "angles", "mass"))
J, terms = problem.terms(problem.initial)          # value and each weighted term
J, grad = problem.value_and_grad(problem.initial)  # d J / d p, a `Parameters`
```
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache, partial
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..dynamics.inertia import BodyInertia
from ..dynamics.inverse import trial_dynamics
from ..dynamics.loads import Loads, no_loads
from ..dynamics.mass import body_kinds
from ..dynamics.projection import projection_frame
from ..kinematics.constraints import base_frame, driver_values
from ..kinematics.measure import check_times, check_vectors, measured_coordinates, require_x64, stack_points
from ..kinematics.solve import resolve_method
from ..model import Model, Topology
from ..programs import Program
from ..signal.spline import bspline_basis, bspline_count, knot_rates
from .parameters import KINDS, Bounds, Parameters
from .projection import frame_kinematics

__all__ = [
    "Trial",
    "Weights",
    "FitProblem",
    "acceleration_rows",
    "acceleration_weight",
    "make_trial",
    "pad_trial",
    "padded",
    "fit_problem",
    "objective",
    "objective_and_gradient",
    "objective_terms",
    "weighted_residuals",
    "TERMS",
]

TERMS = ("tracking", "force", "moment", "acceleration", "prior")


# ---------------------------------------------------------------------- inputs
#: Default knot spacing (s) of the `driver_spline` corrections: 40 ms follows a heel strike's
#: transient (on the walking example 60 ms left peak residual forces twice as high, with larger
#: joint-angle changes).
KNOT_SPACING = 0.04


#: The fitting programs see a trial's frames padded to a multiple of this (and its
#: `driver_spline` coefficients to the count of the padded span, `pad_trial`), so trials of
#: nearby lengths share one compiled program; the padding weighs nothing.
FRAME_BUCKET = 32


@dataclass(frozen=True)
class Trial:
    """One trial's data, checked (build with `make_trial`).

    **Fields:** `t` `(T,)`; `points` `(T, P, 3)` measured points (m); `vectors` `(T, V, 3)` the
    measured unit vectors flagged in static `given` (zero elsewhere); `loads` `Loads` or
    ``None`` (gravity only); `basis` `(3, T, K)` the cubic B-splines of the `driver_spline`
    corrections and their rates at the frames (`gaitjax.signal.spline.bspline_basis`);
    `residual_frames` `(T,)` each frame's weight in the residual terms (1: its loads are
    measured whole; 0: a foot stands beside the plates, its unmeasured load no error);
    `lengths`, `angles`, `inertia`: the trial's own calibration, or ``None``: the problem's
    (`make_trial`); `n_frames`: ``None``, or in a padded trial (`pad_trial`) the count of its
    own frames, the rest padding. Static: `given`, `knot_spacing` (s) of the basis."""

    t: jax.Array
    points: jax.Array
    vectors: jax.Array
    loads: Loads | None
    basis: jax.Array | None = None
    residual_frames: jax.Array | None = None
    lengths: jax.Array | None = None
    angles: jax.Array | None = None
    inertia: BodyInertia | None = None
    n_frames: jax.Array | None = None
    given: tuple[bool, ...] = field(default=())
    knot_spacing: float = KNOT_SPACING

    @property
    def counted(self) -> jax.Array:
        """`(T,)` 1 on the trial's own frames, 0 on padding."""
        T = self.t.shape[0]
        return jnp.ones(T) if self.n_frames is None else (jnp.arange(T) < self.n_frames).astype(float)

    @property
    def frames(self):
        """The count of the trial's own frames."""
        return self.t.shape[0] if self.n_frames is None else self.n_frames


jax.tree_util.register_dataclass(
    Trial,
    data_fields=[
        "t",
        "points",
        "vectors",
        "loads",
        "basis",
        "residual_frames",
        "lengths",
        "angles",
        "inertia",
        "n_frames",
    ],
    meta_fields=["given", "knot_spacing"],
)


def pad_trial(trial: Trial) -> Trial:
    """`trial` with its frames padded to a multiple of `FRAME_BUCKET` and its basis to the
    B-splines of the padded span (zero columns), so that a uniformly sampled trial's shapes
    depend on its length bucket alone. The padding repeats the last frame's points, vectors
    and loads at later times and weighs nothing: no residual or tracking row, no driver rate
    (`gaitjax.signal.spline.knot_rates` stops at `n_frames`), no spline coefficient. Padded
    on the host: no operation of the trial's own shapes is compiled."""
    if trial.n_frames is not None:
        return trial
    t = np.asarray(trial.t)
    T = len(t)
    extra = -T % FRAME_BUCKET
    step = (t[-1] - t[0]) / (T - 1)
    K = trial.basis.shape[2]
    coefficients = max(K, bspline_count(step * (T + extra - 1), trial.knot_spacing))

    def repeat(x):
        x = np.asarray(x)
        return jax.device_put(np.concatenate([x, np.repeat(x[-1:], extra, axis=0)]))

    return replace(
        trial,
        t=jax.device_put(np.concatenate([t, t[-1] + step * np.arange(1, extra + 1)])),
        points=repeat(trial.points),
        vectors=repeat(trial.vectors),
        loads=jax.tree.map(repeat, trial.loads),
        basis=jax.device_put(np.pad(np.asarray(trial.basis), ((0, 0), (0, extra), (0, coefficients - K)))),
        residual_frames=jax.device_put(np.pad(np.asarray(trial.residual_frames), (0, extra))),
        n_frames=jax.device_put(np.asarray(T)),
    )


def make_trial(
    topology: Topology,
    points: Mapping[str, np.ndarray],
    t,
    loads: Loads | None = None,
    *,
    residual_frames=None,
    knot_spacing: float = KNOT_SPACING,
    model: Model | None = None,
    inertia: BodyInertia | None = None,
) -> Trial:
    """A `Trial` from name → `(T, 3)` trajectories (as `consistent_kinematics` takes them) and
    optional `Loads` of the same frames (`gaitjax.dynamics.make_loads`).

    `residual_frames`: `(T,)` bool or weights, the frames whose base residuals enter the
    objective (default all; a lab trial's: `gaitjax.pipeline.checks.measured_frames`);
    `knot_spacing`: of the `driver_spline` corrections' B-splines (s); `model`, `inertia`: the
    trial's own calibration (one subject's trials, each calibrated on its own frames), used for
    this trial instead of the problem's: the fitted masses scale its table as the problem's, and
    fitted centres of mass move its own by the same change."""
    require_x64()
    P, V, given = stack_points(topology, points)
    t = check_times(t, P.shape[0])
    _, flags = measured_coordinates(topology, np.asarray(P), t, np.asarray(V), given)  # NumPy: nothing compiled
    check_vectors(topology, flags)
    if loads is not None and loads.n_frames != len(t):
        raise ValueError(f"the loads have {loads.n_frames} frames but the points {len(t)}")
    frames = np.ones(len(t)) if residual_frames is None else np.asarray(residual_frames, dtype=float)
    if frames.shape != (len(t),) or not (frames >= 0).all() or not frames.any():
        raise ValueError(f"residual_frames must be {len(t)} nonnegative weights (or bools), not all zero")
    basis = jax.device_put(bspline_basis(np.asarray(t), knot_spacing))
    if model is not None and model.topology.slot_names != topology.slot_names:
        raise ValueError("the trial's model is of another topology than its points")
    lengths, angles = (None, None) if model is None else (jnp.asarray(model.lengths), jnp.asarray(model.angles))
    inertia = None if inertia is None else inertia.numpy()
    return Trial(
        jax.device_put(np.asarray(t)),
        jax.device_put(P),
        jax.device_put(V),
        loads,
        basis,
        jax.device_put(frames),
        lengths,
        angles,
        inertia,
        None,
        given,
        knot_spacing,
    )


@dataclass(frozen=True)
class Weights:
    """Weights ``w`` and scales ``σ`` of the objective's terms (module docstring).

    **Fields:** `tracking`, `force`, `moment`, `prior` (dimensionless, ≥ 0; a zero weight
    drops its term, and zero `force` and `moment` skip the dynamics altogether);
    `point_scale` ``σ_p`` (m); `force_scale` ``σ_F`` (N; ``None``: 5 % of the subject's
    weight) and `moment_scale` ``σ_M`` (N·m; ``None``: ``σ_F × 0.1 m``); `priors` pairs
    ``(kind, w)`` that replace `prior` for those kinds, e.g. ``(("mass", 0.1),)``;
    `acceleration` ``w_acc`` and `acceleration_scale` ``σ_a`` (rad/s², m/s² for the base's
    position): the `driver_spline` corrections' accelerations ``δθ̈ = B̈ c``, over every
    frame and driver, so that the residuals are not bought with motion that is small in
    position and large in acceleration.

    Every number is data to the compiled programs (a leaf of the pytree): a fit with other
    weights or scales reuses them, and only which scales are given and which kinds have their
    own prior are part of the programs' structure."""

    tracking: float = 1.0
    force: float = 1.0
    moment: float = 1.0
    prior: float = 1e-3
    point_scale: float = 0.01
    force_scale: float | None = None
    moment_scale: float | None = None
    priors: tuple[tuple[str, float], ...] = ()
    acceleration: float = 0.0
    acceleration_scale: float = 10.0

    def prior_of(self, kind: str) -> float:
        """The prior's weight ``w`` on `kind`."""
        return dict(self.priors).get(kind, self.prior)


def _flatten_weights(w: Weights):
    scales = tuple(s for s in (w.force_scale, w.moment_scale) if s is not None)
    structure = (w.force_scale is not None, w.moment_scale is not None, tuple(k for k, _ in w.priors))
    leaves = (w.tracking, w.force, w.moment, w.prior, w.point_scale, w.acceleration, w.acceleration_scale)
    return (*leaves, *scales, *(v for _, v in w.priors)), structure


def _unflatten_weights(structure, leaves) -> Weights:
    has_force, has_moment, kinds = structure
    leaves = list(leaves)
    tracking, force, moment, prior, point_scale, acceleration, acceleration_scale = leaves[:7]
    rest = leaves[7:]
    force_scale = rest.pop(0) if has_force else None
    moment_scale = rest.pop(0) if has_moment else None
    priors = tuple(zip(kinds, rest, strict=True))
    return Weights(
        tracking, force, moment, prior, point_scale, force_scale, moment_scale, priors, acceleration, acceleration_scale
    )


jax.tree_util.register_pytree_node(Weights, _flatten_weights, _unflatten_weights)


#: Scale ``s`` of each kind: the unit the optimizer sees (and the priors' width). For `mass`
#: a fraction of each group's table mass.
SCALES = dict(
    lengths=0.01, angles=0.01, offsets=0.01, mass=0.1, com=0.01, gyration=0.1, drivers=0.01, driver_spline=0.01
)

#: Default `FitProblem.bounds`: ``(lower, upper)`` around the reference, relative (×) for
#: lengths and mass, absolute (±) otherwise.
BOUNDS = dict(
    lengths=(0.8, 1.2),
    angles=0.2,
    offsets=0.05,
    mass=(0.5, 1.5),
    com=0.05,
    gyration=(0.5, 1.5),
    drivers=0.2,
    driver_spline=0.1,
)


# ---------------------------------------------------------------------- the problem
@dataclass(frozen=True)
class FitProblem:
    """A fitting problem (build with `fit_problem`): the model and inertia table, the trials,
    the reference and scales of each fitted kind, and the objective's weights.

    **Fields:** `model`; `inertia` (`BodyInertia` or ``None``: kinematic terms only);
    `trials`; `reference`, `scales` (`Parameters` of the fitted kinds); `gravity` `(3,)`;
    `totals` `(2,)`: the frames and the measured frames' weight (`Trial.residual_frames`) of
    all the subject's trials, the denominators of the objective's means (``None``: this
    problem's trials'); `prior_scale`: the factor on the prior's rows of the whole-subject
    kinds (``None``: 1; ``1/√N`` in each of the `per_trial` problems); `weights` (`Weights`
    with ``σ_F`` and ``σ_M`` resolved for this subject's weight; its numbers are data, so
    other weights compile nothing). Static: `dynamic_terms` (whether the force and moment
    terms are on: `fit_problem` sets it from `weights`), `group_of` `(B,)` (each body's mass
    group, −1: none), `groups` (group names), `method`, `tol`, `max_iter`, `unrolled` (0:
    implicit derivatives of the projection; n > 0: n Newton steps, differentiated through),
    `derivatives` (see `fit_problem`), `hold_mass` (the groups' masses rescaled to their table
    total)."""

    model: Model
    inertia: BodyInertia | None
    trials: tuple[Trial, ...]
    reference: Parameters
    scales: Parameters
    weights: Weights
    gravity: jax.Array
    totals: jax.Array | None = None
    prior_scale: jax.Array | None = None
    group_of: tuple[int, ...] = ()
    groups: tuple[str, ...] = ()
    method: str = "tree"
    tol: float = 1e-12
    max_iter: int = 20
    unrolled: int = 0
    derivatives: str = "consistent"
    hold_mass: bool = False
    dynamic_terms: bool = True

    @property
    def free(self) -> tuple[str, ...]:
        return self.reference.kinds

    @property
    def dynamics(self) -> bool:
        """Whether the dynamic terms are computed (an inertia table and a nonzero weight)."""
        return self.inertia is not None and self.dynamic_terms

    @property
    def initial(self) -> Parameters:
        """The reference values: the starting point of a fit by default."""
        return self.reference

    def bounds(self, **widths) -> Bounds:
        """Bounds around the reference: `BOUNDS`, with any kind's width replaced by `widths`
        (a factor pair ``(lo, hi)`` for lengths and mass, a half-width for the others)."""
        unknown = set(widths) - set(KINDS)
        if unknown:
            raise ValueError(f"unknown kinds {sorted(unknown)}; kinds are {KINDS}")
        spec = BOUNDS | widths

        def side(i):
            def edge(k, ref):
                w = spec[k]
                return ref * w[i] if isinstance(w, tuple) else ref + (w if i else -w)

            return self.reference.map(edge)

        return Bounds(side(0), side(1))

    def to_z(self, params: Parameters) -> Parameters:
        """The optimizer's scaled units ``z = (p − p_ref) / s``."""
        return params.map(lambda _, v, r, s: (v - r) / s, self.reference, self.scales)

    def to_p(self, z: Parameters) -> Parameters:
        """Parameters ``p = p_ref + s z`` from scaled units."""
        return z.map(lambda _, v, r, s: r + s * v, self.reference, self.scales)

    def flat_z(self, params: Parameters) -> jax.Array:
        """``z`` as one vector: the whole-subject kinds (`ravel_pytree` order), then each
        trial's `driver_spline` coefficients ``(K, n_dof)`` row-major."""
        return _flat(self.to_z(params))

    def prior_weights(self) -> jax.Array:
        """The prior's weight ``w`` of every entry, in `flat_z` order."""
        return self._prior_table() * self._prior_scale() ** 2

    def _prior_table(self) -> jax.Array:
        """`Weights.prior_of` each entry's kind, in `flat_z` order."""
        return _flat(self.reference.map(lambda k, v: jnp.full(v.shape, self.weights.prior_of(k))))

    def _prior_scale(self) -> jax.Array:
        """`prior_scale` on the whole-subject entries, 1 on the trials' spline coefficients (`flat_z` order)."""
        whole = ravel_pytree(replace(self.reference, driver_spline=None))[0].size
        spline = sum(c.size for c in self.reference.driver_spline or ())
        scale = 1.0 if self.prior_scale is None else self.prior_scale
        return jnp.concatenate([jnp.full(whole, 1.0) * scale, jnp.ones(spline)])

    def _totals(self) -> jax.Array:
        """`totals`, or this problem's trials' where not given."""
        if self.totals is not None:
            return self.totals
        frames, weights = [tr.frames for tr in self.trials], [tr.residual_frames for tr in self.trials]
        if any(isinstance(x, jax.core.Tracer) for x in frames + weights):
            return jnp.array([sum(frames), sum(jnp.sum(w) for w in weights)])
        return jax.device_put(np.array([float(sum(frames)), sum(float(np.sum(np.asarray(w))) for w in weights)]))

    def per_trial(self, params: Parameters) -> list[tuple[FitProblem, Parameters]]:
        """Each trial as a problem of its own with its parameters, so that the objective, its
        gradient and the normal equations of this problem are the sums of theirs: this
        problem's `totals`, and the whole-subject kinds' prior rows scaled by ``1/√N`` in each.
        One trial, or per-frame `drivers` fitted: this problem alone, its `totals` stated."""
        n = len(self.trials)
        totals = jnp.asarray(self._totals(), jnp.float64)
        given = 1.0 if self.prior_scale is None else self.prior_scale
        if n == 1 or params.drivers is not None:
            return [(replace(self, totals=totals, prior_scale=jnp.asarray(given, jnp.float64)), params)]

        def own(p: Parameters, k: int) -> Parameters:
            return p if p.driver_spline is None else replace(p, driver_spline=(p.driver_spline[k],))

        scale = jnp.asarray(given / np.sqrt(n), jnp.float64)
        return [
            (
                replace(
                    self,
                    trials=(trial,),
                    reference=own(self.reference, k),
                    scales=own(self.scales, k),
                    totals=totals,
                    prior_scale=scale,
                ),
                own(params, k),
            )
            for k, trial in enumerate(self.trials)
        ]

    def padded(self) -> FitProblem:
        """This problem with every trial padded to its length bucket (`pad_trial`), the
        reference and scales of the per-trial kinds to match (zero, of scale 1): the same
        objective, in shapes that trials of nearby lengths share. Inside a trace (where the
        programs are traced into the caller), and for a padded problem, the problem itself."""
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(self.trials)):
            return self
        trials = tuple(pad_trial(tr) for tr in self.trials)
        grown = replace(self, trials=trials)
        return replace(grown, reference=grown.pad(self.reference), scales=grown.pad(self.scales, 1.0))

    def pad(self, params: Parameters, fill: float = 0.0) -> Parameters:
        """`params` with the per-trial kinds (`drivers`, `driver_spline`) grown by rows of
        `fill` to this problem's trials' frames and coefficients."""

        def rows(arrays, lengths):
            return tuple(
                a
                if a.shape[0] == n
                else jax.device_put(np.pad(np.asarray(a), ((0, n - a.shape[0]), (0, 0)), constant_values=fill))
                for a, n in zip(arrays, lengths, strict=True)
            )

        out = params
        if params.drivers is not None:
            out = replace(out, drivers=rows(params.drivers, [tr.t.shape[0] for tr in self.trials]))
        if params.driver_spline is not None:
            out = replace(out, driver_spline=rows(params.driver_spline, [tr.basis.shape[2] for tr in self.trials]))
        return out

    def cut(self, params: Parameters) -> Parameters:
        """`params` of this problem's `padded` form cut back to its own trials' shapes."""
        return replace(
            params,
            **{
                k: tuple(
                    _cut(a, n)
                    for a, n in zip(
                        getattr(params, k),
                        [tr.t.shape[0] if k == "drivers" else tr.basis.shape[2] for tr in self.trials],
                        strict=True,
                    )
                )
                for k in ("drivers", "driver_spline")
                if getattr(params, k) is not None
            },
        )

    def unflat_z(self, like: Parameters, flat) -> Parameters:
        """The parameters whose `flat_z` is `flat` (shapes from `like`)."""
        z = self.to_z(like)
        whole, unravel = ravel_pytree(replace(z, driver_spline=None))
        flat = jnp.asarray(flat)
        G = whole.shape[0]
        out = unravel(flat[:G]) if G else replace(z, driver_spline=None)
        if z.driver_spline is not None:
            ends = G + np.cumsum([c.size for c in z.driver_spline])
            coeffs = [flat[e - c.size : e].reshape(c.shape) for c, e in zip(z.driver_spline, ends, strict=True)]
            out = replace(out, driver_spline=tuple(coeffs))
        return self.to_p(out)

    def apply(self, params: Parameters, trial: int | None = None) -> tuple[Model, BodyInertia | None]:
        """The `Model` and `BodyInertia` that `params` describe (unfitted kinds from the table);
        of trial `trial` where it has its own calibration (`make_trial`)."""
        return _apply(self, params, None if trial is None else self.trials[trial])

    def terms(self, params: Parameters) -> tuple[jax.Array, dict[str, jax.Array]]:
        """``(J, {term: weighted value})`` at `params` (terms in `TERMS`)."""
        value, (terms, _) = objective_terms(self, params)
        return value, terms

    def value(self, params: Parameters) -> jax.Array:
        return objective_terms(self, params)[0]

    def value_and_grad(self, params: Parameters) -> tuple[jax.Array, Parameters]:
        """``J`` and ``∂J/∂p`` (a `Parameters` of the fitted kinds), one jitted call."""
        (value, _), grad = objective_and_gradient(self, params)
        return value, grad

    def prepare_evaluate(self, params: Parameters) -> None:
        """Start building `evaluate`'s programs for parameters like `params` in the background
        (`gaitjax.programs.Program.prepare`), so that they compile beside a fit's own."""
        for p, q in self.per_trial(params):
            trial_evaluate.prepare(*padded(p, q))

    def evaluate(self, params: Parameters) -> list[dict[str, jax.Array]]:
        """Per trial: `q`, `qd`, `qdd` `(T, n)`, `phi_max` `(T,)` ``max_r |Φ_r|/s_r`` after the
        projection (converged where ``≤ tol``: `gaitjax.kinematics.row_scales`), `point_error` `(T, P, 3)`
        (model minus measured points), and with dynamics `base_force`, `base_moment` `(T, 3)`."""
        return [
            {k: _cut(v, trial.t.shape[0]) for k, v in out.items()}
            for p, q in self.per_trial(params)
            for trial, out in zip(p.trials, trial_evaluate(*padded(p, q)), strict=True)
        ]


jax.tree_util.register_dataclass(
    FitProblem,
    data_fields=[
        "model",
        "inertia",
        "trials",
        "reference",
        "scales",
        "weights",
        "gravity",
        "totals",
        "prior_scale",
    ],
    meta_fields=[
        "group_of",
        "groups",
        "method",
        "tol",
        "max_iter",
        "unrolled",
        "derivatives",
        "hold_mass",
        "dynamic_terms",
    ],
)


def _flat(params: Parameters) -> jax.Array:
    whole, _ = ravel_pytree(replace(params, driver_spline=None))
    return jnp.concatenate([whole, *(jnp.ravel(c) for c in params.driver_spline or ())])


def _group_index(topology: Topology, inertia: BodyInertia | None, groups):
    names = [b.name for b in topology.bodies]
    if groups is None:
        mass = np.asarray(inertia.mass) if inertia is not None else np.zeros(len(names))
        groups = {n: (n,) for n, m in zip(names, mass, strict=True) if m > 0}
    group_of = np.full(len(names), -1)
    for g, (group, members) in enumerate(groups.items()):
        for body in members:
            if body not in names:
                raise ValueError(f"mass group {group!r}: unknown body {body!r}; the model's bodies are {names}")
            if group_of[names.index(body)] >= 0:
                raise ValueError(f"body {body!r} is in two mass groups")
            group_of[names.index(body)] = g
    return tuple(int(g) for g in group_of), tuple(groups)


def fit_problem(
    model: Model,
    trials: Sequence[Trial],
    *,
    inertia: BodyInertia | None = None,
    free: Sequence[str] = ("lengths", "angles"),
    weights: Weights = Weights(),
    groups: Mapping[str, Sequence[str]] | None = None,
    reference: Parameters | None = None,
    gravity=(0.0, -9.81, 0.0),
    method: str = "auto",
    tol: float = 1e-12,
    max_iter: int = 20,
    unrolled: int = 0,
    derivatives: str = "consistent",
    hold_mass: bool = False,
) -> FitProblem:
    """Set up a fit of `free` kinds of parameters to `trials` of one subject.

    **Arguments:**
    - `model`: the starting `Model` (e.g. `calibrate` or a scaled table).
    - `trials`: `Trial`s from `make_trial`.
    - `inertia`: the table's `BodyInertia`; needed for the dynamic terms and for fitting
      `mass`, `com` or `gyration`.
    - `free`: kinds to fit, from `gaitjax.fitting.parameters.KINDS`.
    - `weights`: `Weights` of the terms.
    - `groups`: mass groups, name → body names (e.g. the segments of
      `gaitjax.models.whole_body.SEGMENTS`); default one per body with mass.
    - `reference`: values the priors pull toward (default the table: `model`, `inertia`,
      zero offsets).
    - `gravity`, `method`, `tol`, `max_iter`: as in `inverse_dynamics` and
      `consistent_kinematics`.
    - `unrolled`: 0 for implicit derivatives of the projection; ``n > 0`` to run and
      differentiate through ``n`` Newton steps instead (the reference for the implicit path).
    - `derivatives`: ``"consistent"`` (``Φ_q q̇ = ν``, ``Φ_q q̈ = γ`` from the drivers' splines,
      the paper's) or ``"mass_orthogonal"`` (the measured coordinates' spline derivatives
      projected onto the rigid-body rows in the metric of ``M(p)`` at ``q*``,
      `gaitjax.dynamics.mass_orthogonal_kinematics`).
    - `hold_mass`: the fitted group masses ``m_g`` enter as ``m_g Σ m⁰ / Σ m`` (``m⁰`` the
      table's), so the body's total mass stays the table's (the subject's weighed mass) and
      the fit only moves mass between segments.

    **Returns:** a `FitProblem`.
    """
    require_x64()
    topo = model.topology
    free = tuple(free)
    unknown = [k for k in free if k not in KINDS]
    if unknown:
        raise ValueError(f"unknown parameter kinds {unknown}; choose from {KINDS}")
    if not trials:
        raise ValueError("give at least one trial")
    dynamic = {"mass", "com", "gyration"} & set(free)
    if dynamic and inertia is None:
        raise ValueError(f"fitting {sorted(dynamic)} needs the inertia table: pass inertia=")
    if inertia is not None:
        inertia = inertia.numpy()
        if inertia.mass.shape != (len(topo.bodies),):
            raise ValueError(f"inertia is for {inertia.mass.shape[0]} bodies, the model has {len(topo.bodies)}")
    if derivatives not in ("consistent", "mass_orthogonal"):
        raise ValueError(f"derivatives must be 'consistent' or 'mass_orthogonal', got {derivatives!r}")
    dynamic_terms = inertia is not None and bool(weights.force or weights.moment)
    if derivatives == "mass_orthogonal" and {"drivers", "driver_spline"} & set(free) and dynamic_terms:
        raise ValueError(
            "driver corrections move the positions but not the measured coordinates' derivatives "
            "that derivatives='mass_orthogonal' projects: fit them with derivatives='consistent'"
        )
    bad = [(k, v) for k, v in weights.priors if k not in KINDS or not v >= 0]
    if bad:
        raise ValueError(f"Weights.priors {bad}: give (kind, weight ≥ 0) pairs with kinds from {KINDS}")
    if not (np.isfinite(weights.acceleration) and weights.acceleration >= 0 and weights.acceleration_scale > 0):
        raise ValueError(
            f"Weights(acceleration={weights.acceleration}, acceleration_scale={weights.acceleration_scale}): the "
            "weight must be finite and 0 or more, the scale positive (rad/s²)"
        )
    group_of, group_names = _group_index(topo, inertia, groups)
    loose = _pose_read_bases(topo)
    if loose and inertia is not None and (weights.force or weights.moment) and {"lengths", "angles"} & set(free):
        raise ValueError(
            f"bodies {loose} have basis scalar products that no rigid row states (gaitjax.dynamics.mass "
            "reads them from the pose, without derivatives), so the dynamic terms have no exact gradient "
            "with respect to lengths and angles: fit those with Weights(force=0, moment=0), or state the "
            "products as rigid constraints in the model"
        )
    for trial in trials:
        if trial.points.shape[1] != topo.n_points or len(trial.given) != topo.n_vectors:
            raise ValueError("a trial was made for another model; build it with make_trial(model.topology, ...)")
        if trial.lengths is not None and {"lengths", "angles"} & set(free):
            raise ValueError(
                "fitting lengths or angles fits one geometry to every trial: build the trials without their own model"
            )
        if trial.inertia is not None and (inertia is None or trial.inertia.mass.shape != inertia.mass.shape):
            raise ValueError("a trial's own inertia table needs the problem's inertia= of the same bodies")
    total = float(jnp.sum(inertia.mass)) if inertia is not None else 0.0
    g = jnp.asarray(gravity, jnp.float64)
    force_scale = weights.force_scale or 0.05 * total * float(jnp.linalg.norm(g))
    if inertia is not None and not force_scale > 0:
        raise ValueError("the inertia table has no mass: give Weights(force_scale=...)")
    moment_scale = weights.moment_scale or 0.1 * force_scale
    table_mass = _table_group_mass(inertia, group_of, len(group_names)) if inertia is not None else None
    table = dict(
        lengths=model.lengths,
        angles=model.angles,
        offsets=jnp.zeros((topo.n_points, 3)),
        mass=table_mass,
        com=None if inertia is None else inertia.com,
        gyration=jnp.ones(len(group_names)),
        drivers=tuple(np.zeros((len(tr.t), topo.n_dof)) for tr in trials),
        driver_spline=tuple(np.zeros((tr.basis.shape[2], topo.n_dof)) for tr in trials),
    )
    if {"mass", "gyration"} & set(free) and (table_mass <= 0).any():
        empty = [group_names[i] for i in np.nonzero(np.asarray(table_mass) <= 0)[0]]
        raise ValueError(f"mass groups {empty} have no mass in the table; leave their bodies out of groups")
    if reference is None:
        reference = Parameters(**{k: jax.tree.map(_on_device, table[k]) for k in free})
    elif reference.kinds != free:
        raise ValueError(f"reference has kinds {reference.kinds}, the fit {free}")
    scales = reference.map(lambda k, v: jnp.broadcast_to(SCALES[k] * (table_mass if k == "mass" else 1.0), v.shape))
    return FitProblem(
        model=model,
        inertia=inertia,
        trials=tuple(trials),
        reference=reference,
        scales=scales,
        weights=replace(weights, force_scale=force_scale, moment_scale=moment_scale),
        gravity=g,
        group_of=group_of,
        groups=group_names,
        method=resolve_method(topo, method),
        tol=tol,
        max_iter=max_iter,
        unrolled=unrolled,
        derivatives=derivatives,
        hold_mass=hold_mass,
        dynamic_terms=bool(weights.force or weights.moment),
    )


def _on_device(x) -> jax.Array:
    """`x` as a float64 JAX array, put on the device from the host (no program of its shape)."""
    return jax.device_put(np.asarray(x, np.float64))


def _pose_read_bases(topology: Topology) -> list[str]:
    """Bodies whose mass data use a basis scalar product read from the pose (`body_kinds`)."""
    out = []
    for k in body_kinds(topology):
        rows = k.gram_rows if k.name == "3p1v" else k.gram_rows[:, :2, :2]  # 2p1v: e₃ is built
        out += [topology.bodies[b].name for b, r in zip(k.bodies, rows, strict=True) if (r < 0).any()]
    return out


def _table_group_mass(inertia: BodyInertia, group_of, n_groups: int) -> jax.Array:
    return jnp.zeros(n_groups + 1).at[np.asarray(group_of)].add(inertia.mass)[:n_groups]


# ---------------------------------------------------------------------- the objective
def _apply(problem: FitProblem, params: Parameters, trial: Trial | None = None) -> tuple[Model, BodyInertia | None]:
    model = problem.model
    own = trial is not None and trial.lengths is not None
    model = Model(
        model.topology,
        params.lengths if params.lengths is not None else trial.lengths if own else model.lengths,
        params.angles if params.angles is not None else trial.angles if own else model.angles,
    )
    table = problem.inertia
    if table is None:
        return model, None
    own = trial is not None and trial.inertia is not None
    group = np.asarray(problem.group_of)
    in_group = group >= 0
    factor = jnp.ones_like(table.mass)
    if params.mass is not None:
        table_mass = _table_group_mass(table, problem.group_of, len(problem.groups))
        mass = params.mass * (jnp.sum(table_mass) / jnp.sum(params.mass)) if problem.hold_mass else params.mass
        ratio = mass / table_mass
        factor = jnp.where(in_group, ratio[np.maximum(group, 0)], 1.0)
    gyration = 1.0
    if params.gyration is not None:
        gyration = jnp.where(in_group, params.gyration[np.maximum(group, 0)], 1.0)[:, None, None]
    com = table.com if params.com is None else params.com
    if own:  # the trial's table, scaled and moved as the problem's
        com = trial.inertia.com if params.com is None else trial.inertia.com + (params.com - table.com)
        table = trial.inertia
    return model, BodyInertia(table.mass * factor, com, table.inertia * factor[:, None, None] * gyration**2)


@lru_cache(maxsize=64)
def _carriers(topology: Topology) -> np.ndarray:
    """`(P, 4)` slots ``(i, j, k, l)`` of the body frame carrying each point (the body nearest
    the base holding it): ``b₁ = X_j − X_i``, ``b₂ = X_l − X_k`` as in `gaitjax.dynamics.inertia`."""
    level = topology.body_levels
    out = np.zeros((topology.n_points, 4), np.int32)
    done = np.zeros(topology.n_points, bool)
    for b in sorted(range(len(topology.bodies)), key=lambda b: level[b]):
        body = topology.bodies[b]
        i, j = body.points[:2]
        second = (i, body.points[2]) if body.kind == "3p1v" else (topology.zero, body.vector)
        for p in body.points:
            if not done[p]:
                out[p], done[p] = (i, j) + second, True
    return out


def _offset_vectors(topology: Topology, X: jax.Array, offsets: jax.Array) -> jax.Array:
    """``R d`` `(T, P, 3)`: body-frame `offsets` `(P, 3)` in the lab at poses `X` `(T, P+V, 3)`."""
    c = _carriers(topology)
    Xz = jnp.concatenate([X, jnp.zeros_like(X[:, :1])], axis=1)
    frames = jax.vmap(jax.vmap(base_frame))(Xz[:, c[:, 1]] - Xz[:, c[:, 0]], Xz[:, c[:, 3]] - Xz[:, c[:, 2]])
    return jnp.einsum("tpij,pj->tpi", frames, offsets)


def _trial(
    problem: FitProblem, model: Model, inertia, offsets, drivers, smooth, local, trial: Trial
) -> dict[str, jax.Array]:
    """Per-frame results of one trial at the given model (see `FitProblem.evaluate`); `local`
    `(T, 3, n_dof)` or ``None``: additive changes of each frame's ``θ, θ̇, θ̈`` (zero where the
    least-squares fit linearizes, `gaitjax.fitting.least_squares`)."""
    topo = model.topology
    T, P = trial.points.shape[:2]
    measured = partial(measured_coordinates, topo, t=trial.t, vectors=trial.vectors, given=trial.given)
    points = trial.points
    if offsets is not None:  # the model's points: measured minus the offsets at the measured pose
        points = points - _offset_vectors(topo, measured(points)[0], offsets)
    q0 = measured(points)[0].reshape(T, -1)
    theta = jax.vmap(partial(driver_values, model))(q0)
    angular = np.array([d.kind != "position" for d in topo.drivers])
    theta = jnp.where(angular, jnp.unwrap(theta, axis=0), theta)
    if drivers is not None:
        theta = theta + drivers
    theta_d, theta_dd = knot_rates(trial.t, theta, trial.n_frames)
    if smooth is not None:  # δθ, δθ̇, δθ̈ = B c, Ḃ c, B̈ c: one curve
        theta, theta_d, theta_dd = (
            x + b @ smooth for x, b in zip((theta, theta_d, theta_dd), trial.basis, strict=True)
        )
    if local is not None:
        theta, theta_d, theta_dd = theta + local[:, 0], theta_d + local[:, 1], theta_dd + local[:, 2]
    frame = partial(
        frame_kinematics,
        model,
        method=problem.method,
        tol=problem.tol,
        max_iter=problem.max_iter,
        unrolled=problem.unrolled,
    )
    if problem.dynamics and problem.derivatives == "consistent":
        q, qd, qdd, err = jax.vmap(lambda th, q, a, b: frame(th, q, rates=(a, b)))(theta, q0, theta_d, theta_dd)
    else:
        q, qd, qdd, err = jax.vmap(frame)(theta, q0)
    if problem.dynamics and problem.derivatives == "mass_orthogonal":
        qd, qdd, *_ = jax.vmap(partial(projection_frame, model, inertia, method=problem.method))(
            q, *knot_rates(trial.t, q0, trial.n_frames), trial.t
        )  # XLA drops the checks
    X = q.reshape(T, -1, 3)
    model_points = X[:, :P] if offsets is None else X[:, :P] + _offset_vectors(topo, X, offsets)
    out = dict(q=q, phi_max=err * trial.counted, point_error=model_points - trial.points)
    if problem.dynamics:
        loads = no_loads(T) if trial.loads is None else trial.loads
        result = trial_dynamics(model, inertia, loads, problem.gravity, trial.t, q, qd, qdd, problem.method)
        out |= dict(qd=qd, qdd=qdd, base_force=result.base_force, base_moment=result.base_moment)
    return out


def weighted_residuals(problem: FitProblem, params: Parameters, local=None):
    """The objective's residuals, each weighted so that ``J`` is the sum of their squares:
    ``({term: per trial (T, k) rows, or (n,) for the prior}, max_r |Φ_r|/s_r)``, tracking rows
    ``(T, 3P)``, force and moment rows ``(T, 3)`` (zero off the measured frames and without
    dynamics), acceleration rows ``(T, n_dof)`` (`acceleration_rows`); `local` as in `_trial`,
    one per trial."""
    w = problem.weights
    results = _trials(problem, params, local)
    frames, measured = problem._totals()
    n_points = problem.model.topology.n_points
    track = jnp.sqrt(w.tracking / (frames * n_points * w.point_scale**2))
    rows = dict(
        tracking=[
            track * tr.counted[:, None] * r["point_error"].reshape(r["q"].shape[0], -1)
            for r, tr in zip(results, problem.trials, strict=True)
        ]
    )
    for term, key, weight, scale in (
        ("force", "base_force", w.force, w.force_scale),
        ("moment", "base_moment", w.moment, w.moment_scale),
    ):
        rows[term] = [
            jnp.sqrt(weight * tr.residual_frames / measured)[:, None] * r[key] / scale
            if problem.dynamics
            else jnp.zeros((r["q"].shape[0], 3))
            for r, tr in zip(results, problem.trials, strict=True)
        ]
    rows["acceleration"] = acceleration_rows(problem, params)
    rows["prior"] = jnp.sqrt(problem._prior_table()) * problem._prior_scale() * problem.flat_z(params)
    worst = jnp.max(jnp.stack([jnp.max(r["phi_max"]) for r in results]))
    return rows, worst


def acceleration_weight(problem: FitProblem) -> jax.Array:
    """``√(w_acc / (T n_dof)) / σ_a``: the weight of each frame's and driver's ``δθ̈`` in
    `acceleration_rows` (``T`` the frames of every trial)."""
    w, n_dof = problem.weights, problem.model.topology.n_dof
    return jnp.sqrt(w.acceleration / (problem._totals()[0] * n_dof)) / w.acceleration_scale


def acceleration_rows(problem: FitProblem, params: Parameters) -> list:
    """Per trial the weighted accelerations of its `driver_spline` correction, ``(T, n_dof)``
    rows ``√(w_acc / (T n_dof)) δθ̈ / σ_a`` (zero on padding), or ``(T, 0)`` without them."""
    if params.driver_spline is None:
        return [jnp.zeros((tr.t.shape[0], 0)) for tr in problem.trials]
    rho = acceleration_weight(problem)
    return [
        rho * tr.counted[:, None] * (tr.basis[2] @ c)
        for tr, c in zip(problem.trials, params.driver_spline, strict=True)
    ]


def objective(problem: FitProblem, params: Parameters):
    """``(J, (terms, max_r |Φ_r|/s_r))``: the objective, each weighted term (`TERMS`), and the
    projection's worst scaled constraint violation over every frame of every trial (above
    `problem.tol`: a frame did not converge, and the implicit derivatives are not those of a
    root)."""
    rows, worst = weighted_residuals(problem, params)
    terms = {k: sum(jnp.sum(a**2) for a in jax.tree.leaves(rows[k])) for k in TERMS}
    return sum(terms.values()), (terms, worst)


def _value_and_gradient(problem: FitProblem, params: Parameters):
    return jax.value_and_grad(objective, argnums=1, has_aux=True)(problem, params)


# Compiled once per trial structure and length bucket (`padded`) and kept in the program cache
# (`gaitjax.programs.Program`): a later process, another subject, or another trial of the same
# bucket neither traces nor compiles them again.

#: One trial's ``(J, (terms, max_r |Φ_r|/s_r))`` of `objective` (a `FitProblem.per_trial` problem).
trial_objective_terms = Program("objective_terms", objective)

#: One trial's ``((J, (terms, max_r |Φ_r|/s_r)), ∂J/∂p)`` of `objective`.
trial_objective_and_gradient = Program("objective_and_gradient", _value_and_gradient)

#: One trial's `FitProblem.evaluate`, a list of one.
trial_evaluate = Program("fit_evaluate", lambda problem, params: _trials(problem, params))


def padded(problem: FitProblem, params: Parameters) -> tuple[FitProblem, Parameters]:
    """`FitProblem.padded` and the parameters to match: a `FitProblem.per_trial` problem as the
    compiled programs take it, of the shapes of its trials' length buckets; inside a trace (the
    programs traced into the caller) the arguments themselves."""
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((problem, params))):
        return problem, params
    problem = problem.padded()
    return problem, problem.pad(params)


def _cut(x, n: int):
    """The first `n` rows of `x`, cut on the host (a traced `x` in the trace)."""
    if x.shape[0] == n:
        return x
    return x[:n] if isinstance(x, jax.core.Tracer) else jax.device_put(np.asarray(x)[:n])


def objective_terms(problem: FitProblem, params: Parameters):
    """``(J, (terms, max_r |Φ_r|/s_r))`` of `objective`, each trial one compiled call."""
    parts = [trial_objective_terms(*padded(p, q)) for p, q in problem.per_trial(params)]
    if len(parts) == 1:
        return parts[0]
    return _sum_values(parts)


def objective_and_gradient(problem: FitProblem, params: Parameters):
    """``((J, (terms, max_r |Φ_r|/s_r)), ∂J/∂p)`` of `objective`, each trial one compiled call."""
    parts = []
    for p, q in problem.per_trial(params):
        value, grad = trial_objective_and_gradient(*padded(p, q))
        parts.append((value, p.cut(grad)))
    if len(parts) == 1:
        return parts[0]
    return _sum_values([v for v, _ in parts]), _join_gradients([g for _, g in parts])


def _sum_values(parts):
    """The trials' ``(J, (terms, worst))`` added (the worst violation the largest)."""
    return (
        sum(v for v, _ in parts),
        ({k: sum(t[k] for _, (t, _) in parts) for k in parts[0][1][0]}, jnp.max(jnp.stack([w for _, (_, w) in parts]))),
    )


def _join_gradients(parts: Sequence[Parameters]) -> Parameters:
    """The whole problem's ``∂J/∂p`` from its trials' (`FitProblem.per_trial`): the
    whole-subject kinds summed, the trials' `driver_spline` side by side."""
    return replace(
        parts[0],
        **{
            k: tuple(c for g in parts for c in g.driver_spline)
            if k == "driver_spline"
            else sum(getattr(g, k) for g in parts)
            for k in parts[0].kinds
        },
    )


def _trials(problem: FitProblem, params: Parameters, local=None):
    none = (None,) * len(problem.trials)
    drivers = none if params.drivers is None else params.drivers
    smooth = none if params.driver_spline is None else params.driver_spline
    local = none if local is None else local
    return [
        _trial(problem, *_apply(problem, params, trial), params.offsets, d, c, u, trial)
        for d, c, u, trial in zip(drivers, smooth, local, problem.trials, strict=True)
    ]
