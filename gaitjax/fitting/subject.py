"""A lab trial made dynamically consistent (`fit_subject`): segment masses and centres of mass
and, in the dynamics pass, smooth corrections of every driver's history, fitted to the base
residuals of the frames whose loads are measured, as OpenSim's residual reduction does.

The dynamics pass (``free=("mass", "com", "driver_spline")``) minimizes

    J = mean |r(q*) − r_meas|² / σ_p² + w_F mean_on-plate |F|² / σ_F² + w_M mean_on-plate |M|² / σ_M²
        + w_prior Σ ((p − p_ref) / s)²

over cubic B-spline coefficients ``c`` of driver corrections ``δθ(t) = B(t) c`` (knots every
`KNOT_SPACING` s), segment masses (their total held: `hold_mass`) and centres of mass, with
``q*`` the exact projection of ``θ + δθ`` and ``q̇, q̈`` from ``θ̇ + Ḃ c``, ``θ̈ + B̈ c``. The
marker term keeps the corrected motion on the measured points; the prior keeps the corrections
and the segments near the measurement and the table."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import Sequence

import numpy as np

from ..dynamics import inverse_dynamics, mass_orthogonal_kinematics
from ..kinematics import Kinematics
from ..kinematics.measure import frame_ranges
from ..models.whole_body import SEGMENTS as WB_SEGMENTS
from ..pipeline.checks import dynamic_checks, measured_frames
from ..pipeline.ground import ground_loads
from ..pipeline.result import Result, flag_warnings, residual_summary
from .fit import fit
from .least_squares import fit_least_squares
from .objective import KNOT_SPACING, Weights, fit_problem, make_trial

__all__ = [
    "FIT_KINDS",
    "PASS_BOUNDS",
    "PASS_WEIGHTS",
    "SAME_SUBJECT_LENGTHS",
    "SUBJECT_BOUNDS",
    "SUBJECT_PRIOR",
    "SubjectFit",
    "fit_subject",
    "fit_trials",
    "subject_problem",
]

#: `fit_subject`'s box around the table: masses ×0.75–1.25, centres of mass ±3 cm; and the
#: prior's weight (a 10 % mass or 1 cm change costs 0.1, against residual terms of order 1–100).
SUBJECT_BOUNDS = dict(mass=(0.75, 1.25), com=0.03)
SUBJECT_PRIOR = 0.1
#: The dynamics pass's weights (`Weights`: σ_p 1 cm, σ_F 5 % of body weight, σ_M σ_F × 0.1 m;
#: priors: a 10 % mass or 1 cm centre-of-mass change costs 0.1, a driver coefficient of 0.01 rad
#: 0.003) and box: masses ×0.75–1.25, centres of mass ±3 cm, driver corrections ±0.1 rad (±10 cm).
PASS_WEIGHTS = Weights(
    tracking=1.0, force=100.0, moment=3.0, prior=1e-3, priors=(("mass", 0.1), ("com", 0.1), ("driver_spline", 3e-3))
)
PASS_BOUNDS = dict(mass=(0.75, 1.25), com=0.03, driver_spline=0.1)
#: The dynamics pass's most Levenberg–Marquardt steps (`fit_least_squares`).
PASS_STEPS = 15
#: What ``gaitjax analyze --fit`` and a manifest's ``fit`` name: the kinds each fits.
FIT_KINDS = {"motion": ("mass", "com", "driver_spline"), "segments": ("mass", "com")}
#: `fit_trials`: trials of one subject, each calibrated on its own frames, differ in segment
#: lengths by a few millimetres; more than this fraction is another subject.
SAME_SUBJECT_LENGTHS = 0.05
_SEGMENT_GROUPS = {seg: bodies for seg, (_, bodies, _, _) in WB_SEGMENTS.items()}


@dataclass(frozen=True, eq=False)
class SubjectFit:
    """What `fit_subject` did. **Fields:** `report` the `FitReport`; `free` kinds fitted;
    `masses` segment → (table kg, fitted kg); `residuals` ``before``/``after`` →
    `gaitjax.pipeline.result.residual_summary` of the base residuals (the dynamics pass: of the
    ``consistent`` variant and of the ``fitted`` one, on the frames whose loads are measured;
    masses and centres of mass alone: the ``mass_orthogonal`` variant over the trial); `changes`
    plain numbers of what moved (marker RMSE; per driver the RMS of the correction, of its
    acceleration and of the change of the driver's moment, fitted against consistent, each with
    its largest joint; centres of mass) and
    `frames` `(T,)` the frames the residual terms weighed; both empty without driver corrections."""

    report: object
    free: tuple[str, ...]
    masses: dict[str, tuple[float, float]]
    residuals: dict[str, dict]
    changes: dict = field(default_factory=dict)
    frames: np.ndarray | None = None

    def segments_toml(self) -> str:
        """The fitted segment masses as a `--segments` file (`gaitjax.models.anthropometry`):
        an analysis of another trial of the subject given it starts from them. The fitted
        centres of mass stay in `fit.json`: the file's ``com`` is a point on the segment's axis."""
        total = sum(fitted for _, fitted in self.masses.values())
        lines = [
            f"# Segment masses fitted by gaitjax ({', '.join(self.free)}; {total:.3f} kg in all).",
            "# Give it to `gaitjax analyze --segments`; the fitted centres of mass are in fit.json.",
        ]
        for seg, (_, fitted) in self.masses.items():
            lines += ["", f"[segments.{seg}]", f"mass = {fitted:.6f}"]
        return "\n".join(lines) + "\n"

    def summary(self) -> dict:
        r = self.report
        return {
            "status": r.status,
            "message": r.message,
            "steps": r.steps,
            "free": list(self.free),
            "objective": {
                "before": float(r.history[0]),
                "after": float(min(r.history)),
                "history": np.asarray(r.history),
            },
            "terms_before": r.terms0,
            "terms_after": r.terms,
            "shares_after": r.shares(r.terms),
            "segment_mass_kg": {k: {"table": a, "fitted": b} for k, (a, b) in self.masses.items()},
            "base_residuals": self.residuals,
        } | self.changes


def subject_problem(result: Result, free=("mass", "com"), knot_spacing: float = KNOT_SPACING):
    """The `FitProblem` of `fit_subject` for a whole-body `Result`, its `Bounds` and the trial's
    `Loads`."""
    problem, bounds, (loads,) = _problem([result], free, knot_spacing)
    return problem, bounds, loads


def _problem(results, free, knot_spacing: float, acceleration: float = 0.0):
    """`subject_problem` of several trials of one subject: ``(FitProblem, Bounds, [Loads])``."""
    if acceleration and "driver_spline" not in free:  # with them, fit_problem checks the weight's value
        raise ValueError(
            "the acceleration weight weighs the dynamics pass's kinematic corrections: fit them "
            '(free with "driver_spline", the default) or leave acceleration at 0'
        )
    first = results[0]
    for result in results:
        if result.subject.get("model") != "whole-body":
            raise ValueError("fit_subject fits the whole-body model's segments; a result is not whole-body")
        same = (
            result.model.topology.slot_names == first.model.topology.slot_names
            and np.allclose(result.inertia.mass, first.inertia.mass)
            and np.all(np.abs(np.asarray(result.model.lengths) / first.model.lengths - 1) <= SAME_SUBJECT_LENGTHS)
        )
        if not same:
            raise ValueError(
                "fit_trials fits one subject: its trials must share the segment table and their calibrated segment "
                f"lengths agree within {SAME_SUBJECT_LENGTHS:.0%} (analyse them with the same height, mass and "
                "--segments)"
            )
    motion = "driver_spline" in free
    geometry = {"lengths", "angles"} & set(free)
    trials, loads = [], []
    for result in results:
        topology = result.model.topology
        loads.append(ground_loads(topology, result.ground))
        frames = measured_frames(result) if motion and tuple(result.sides) == ("r", "l") else None
        if frames is not None and not frames.any():
            frames = None
        points = dict(result.points) | dict(result.landmarks.vectors)
        # Each trial its own calibration, one trial too (one trial and many run the same programs),
        # unless a single trial's geometry is fitted.
        own = dict(model=result.model, inertia=result.inertia) if len(results) > 1 or not geometry else {}
        trials.append(
            make_trial(topology, points, result.t, loads[-1], residual_frames=frames, knot_spacing=knot_spacing, **own)
        )
    problem = fit_problem(
        first.model,
        trials,
        inertia=first.inertia,
        free=free,
        groups=_SEGMENT_GROUPS,
        weights=replace(PASS_WEIGHTS, acceleration=acceleration)
        if motion
        else Weights(tracking=0.0, prior=SUBJECT_PRIOR),
        derivatives="consistent" if motion else "mass_orthogonal",
        hold_mass=motion,
    )
    box = PASS_BOUNDS if motion else SUBJECT_BOUNDS
    return problem, problem.bounds(**{k: v for k, v in box.items() if k in free}), loads


def fit_subject(
    result: Result,
    *,
    free=FIT_KINDS["motion"],
    steps: int | None = None,
    optimizer=None,
    knot_spacing: float = KNOT_SPACING,
    acceleration: float = 0.0,
    progress=None,
) -> tuple[Result, SubjectFit]:
    """A whole-body `Result` (`gaitjax.pipeline.analyze_trial`) made dynamically consistent by
    Gauss–Newton steps through the whole pipeline (`fit_problem`: projection, velocities,
    accelerations, multipliers, with implicit derivatives).

    By default (``free=("mass", "com", "driver_spline")``, the dynamics pass of the module
    docstring; ``gaitjax analyze --fit``) the objective weighs the base residuals of the frames
    where every stance foot is on a plate (`gaitjax.pipeline.checks.measured_frames`) against
    the markers and the priors; the total mass is held. The returned `Result` keeps every
    unfitted variant as it was and adds the ``fitted`` variant: the corrected kinematics, with
    its inverse dynamics under the fitted masses and centres of mass (`Result.dynamics["fitted"]`;
    `SubjectFit.changes` has the fitted inertia's numbers). With ``free=("mass", "com")``
    (``--fit segments``) the segments alone are fitted to the ``mass_orthogonal`` variant's
    residuals over the whole trial, and the returned `Result` has the fitted inertia in every
    variant.

    `steps`: the dynamics pass's most Levenberg–Marquardt steps (`fit_least_squares`, default
    `PASS_STEPS`), or optimizer steps of `optimizer` (default 150); `optimizer`: any optax
    transformation (`fit`; the segments alone default to Adam, cosine-decayed); `acceleration`:
    the dynamics pass's weight ``w_acc`` of its corrections' accelerations (`Weights`; 0, the
    default, lowers the residuals most, and moves the joint moments most: docs/validation.md;
    refused where ``free`` has no ``driver_spline``, no corrections to weigh).
    **Returns:** ``(Result, SubjectFit)``."""
    options = dict(free=free, steps=steps, optimizer=optimizer, knot_spacing=knot_spacing, acceleration=acceleration)
    return fit_trials([result], **options, progress=progress)[0]


def fit_trials(
    results: Sequence[Result],
    *,
    free=FIT_KINDS["motion"],
    steps: int | None = None,
    optimizer=None,
    knot_spacing: float = KNOT_SPACING,
    acceleration: float = 0.0,
    progress=None,
) -> list[tuple[Result, SubjectFit]]:
    """`fit_subject` of several trials of one subject at once: the segments' masses and centres
    of mass are shared by all the trials (each trial's frames add to the one objective), the
    dynamics pass's corrections are each trial's own. Each trial keeps its own calibration
    (segment lengths, and the table's centres of mass on them), moved by the shared changes; the
    trials must share the segment table's masses, and their lengths agree within
    `SAME_SUBJECT_LENGTHS`. **Returns:** per trial, ``(Result, SubjectFit)``; the
    `SubjectFit`s share one `FitReport` and the fitted masses."""
    results = list(results)
    if not results:
        raise ValueError("give at least one result")
    if progress is not None:
        progress("fit (compiling the objective's Jacobian)")
    problem, bounds, loads = _problem(results, free, knot_spacing, acceleration)
    problem.prepare_evaluate(problem.initial)  # the fitted trials' programs compile beside the fit's
    if "driver_spline" in free and optimizer is None:
        report = fit_least_squares(problem, steps=steps or PASS_STEPS, bounds=bounds, progress=progress)
    else:
        report = fit(problem, optimizer=optimizer, steps=steps or 150, bounds=bounds)
    inertias = [problem.apply(report.params, i)[1] for i in range(len(results))]  # each trial's table, fitted
    table = results[0].inertia
    names = [b.name for b in results[0].model.topology.bodies]

    def segment_mass(i, bodies) -> float:
        return float(sum(np.asarray(i.mass)[names.index(b)] for b in bodies))

    masses = {seg: (segment_mass(table, b), segment_mass(inertias[0], b)) for seg, b in _SEGMENT_GROUPS.items()}
    if "driver_spline" in free:
        before, after = (problem.evaluate(p) for p in (report.start, report.params))  # every trial at once
        return [
            _pass_result(result, problem, report, inertia, trial_loads, masses, i, before[i], after[i])
            for i, (result, inertia, trial_loads) in enumerate(zip(results, inertias, loads, strict=True))
        ]
    return [
        _segments_result(result, report, inertia, trial_loads, masses, free)
        for result, inertia, trial_loads in zip(results, inertias, loads, strict=True)
    ]


def _segments_result(result: Result, report, inertia, loads, masses, free):
    """A `Result` with the fitted segments in every variant, and its `SubjectFit`."""
    projected = mass_orthogonal_kinematics(
        result.model, inertia, result.kinematics, result.variants["nonconsistent"], throw=False
    )
    variants = result.variants | {"mass_orthogonal": projected}
    dynamics = {v: inverse_dynamics(result.model, inertia, k, loads, throw=False) for v, k in variants.items()}
    fitted = replace(result, inertia=inertia, variants=variants, dynamics=dynamics)
    before = flag_warnings(result)
    fitted = replace(fitted, warnings=tuple(w for w in result.warnings if w not in before) + flag_warnings(fitted))
    residuals = {
        "before": residual_summary(result.dynamics["mass_orthogonal"]),
        "after": residual_summary(dynamics["mass_orthogonal"]),
    }
    fitted = replace(fitted, checks=result.checks | dynamic_checks(fitted, result.subject["mass_kg"]))
    return fitted, SubjectFit(report, tuple(free), masses, residuals)


def _on(res, frames) -> dict:
    """`residual_summary` of the frames `frames`."""
    return residual_summary(SimpleNamespace(base_force=res.base_force[frames], base_moment=res.base_moment[frames]))


def _pass_result(result: Result, problem, report, inertia, loads, masses, index: int, before, after):
    """The dynamics pass's `Result` of trial `index` (the ``fitted`` variant beside the others)
    and its `SubjectFit`; `before`, `after`: that trial's `FitProblem.evaluate` at the start and
    at the fitted parameters."""
    topo = result.model.topology
    kin = Kinematics(topo, result.t, *(np.asarray(after[k]) for k in ("q", "qd", "qdd")))
    unfitted = Kinematics(topo, result.t, *(np.asarray(before[k]) for k in ("q", "qd", "qdd")))
    dyn = {
        "consistent": inverse_dynamics(result.model, result.inertia, unfitted, loads, throw=False),
        "fitted": inverse_dynamics(result.model, inertia, kin, loads, throw=False),
    }
    frames = np.asarray(problem.trials[index].residual_frames) > 0
    residuals = {"frames": frame_ranges(np.flatnonzero(frames))}
    residuals |= {"before": _on(dyn["consistent"], frames), "after": _on(dyn["fitted"], frames)}
    whole = {"before": residual_summary(dyn["consistent"]), "after": residual_summary(dyn["fitted"])}
    residuals |= {"whole_trial": whole}
    trial = problem.trials[index]
    basis, coefficients = np.asarray(trial.basis), np.asarray(report.params.driver_spline[index])

    def per_driver(x, angle=1.0, position=1.0) -> dict:
        """RMS over the frames of `x` `(T, n_dof)`, per driver, the angles' times `angle`, the
        base positions' times `position`."""
        rms = np.sqrt(np.mean(np.square(x), axis=0))
        scale = [position if d.kind == "position" else angle for d in topo.drivers]
        return {d.name: float(s * v) for d, s, v in zip(topo.drivers, scale, rms, strict=True)}

    change = per_driver(basis[0] @ coefficients, np.degrees(1.0), 1e3)  # the correction δθ = B c
    acceleration = per_driver(basis[2] @ coefficients, np.degrees(1.0))  # its δθ̈ = B̈ c
    moment = per_driver(np.asarray(dyn["fitted"].moment) - np.asarray(dyn["consistent"].moment))

    def marker_rmse(out) -> float:
        return float(1e3 * np.sqrt(np.mean(np.sum(np.asarray(out["point_error"]) ** 2, axis=-1))))

    com = 1e3 * (np.asarray(inertia.com) - np.asarray(result.inertia.com))
    joints = [d.name for d in topo.drivers if d.kind == "angle"]  # (the base's moments are its residuals)

    def by_driver(unit: str, values: dict) -> dict:
        """`values` per driver, and the joint of the largest (``largest_joint``)."""
        largest = max(joints, key=values.__getitem__, default=None)
        return {"unit": unit, "per_driver": values, "largest_joint": [largest, values.get(largest)]}

    changes = {
        "marker_rmse_mm": {"before": marker_rmse(before), "after": marker_rmse(after)},
        "driver_rms_change": by_driver("deg; mm for base positions", change),
        "driver_acceleration_rms_change": by_driver("deg/s²; m/s² for base positions", acceleration),
        "moment_rms_change": by_driver("N·m; N for base positions", moment),
        "total_mass_kg": {"table": float(np.sum(result.inertia.mass)), "fitted": float(np.sum(inertia.mass))},
        "com_change_mm": {b.name: com[i] for i, b in enumerate(topo.bodies) if np.any(com[i] != 0)},
    }
    fitted = replace(
        result, variants=result.variants | {"fitted": kin}, dynamics=result.dynamics | {"fitted": dyn["fitted"]}
    )
    return fitted, SubjectFit(report, tuple(problem.free), masses, residuals, changes, frames)
