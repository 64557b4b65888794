"""What a pipeline run found: `Result`, and the plain numbers `summary.json` holds."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .. import programs
from ..dynamics import BodyInertia, support_moment
from ..dynamics.jcs import JOINTS, leg_joint_moments
from ..kinematics import KinematicsSolution, driver_histories
from ..kinematics.measure import frame_ranges
from ..signal import ResidualAnalysis, WhitenessAnalysis
from .plausibility import status as plausibility_status

__all__ = ["Result", "VARIANTS", "flag_warnings", "residual_summary"]

#: The kinematic variants every run solves the inverse dynamics of, all from the same filtered
#: points (docs/method.md §8): ``mass_orthogonal`` (the default: spline derivatives of the
#: filtered coordinates projected mass-orthogonally), ``consistent`` (the paper's: ``Φ_q q̇ = ν``,
#: ``Φ_q q̈ = γ`` from the drivers' splines), ``nonconsistent`` (the filtered coordinates and
#: their spline derivatives) and ``consistent_positions`` (consistent positions, spline
#: derivatives of them).
VARIANTS = ("mass_orthogonal", "consistent", "nonconsistent", "consistent_positions")


@dataclass(frozen=True, eq=False)
class Result:
    """What a pipeline run found (`analyze_sagittal`, `analyze_trial`).

    **Fields:**
    - `t` `(T,)` marker times (s).
    - `cutoff`: markers' cut-off (Hz); `force_cutoff`: the ground reaction's (Hz); `ends`: how
      the low-pass extended the trial at its ends (`gaitjax.pipeline.condition.ENDS`).
    - `residual`: what chose the markers' cut-off: a `WhitenessAnalysis` (``auto``), a
      `ResidualAnalysis` (``residual``), ``None`` if it was given (or ``dynamic``: then
      `dynamic_curve` holds the on-plate base residual force at each cut-off tried).
    - `points`: filtered anatomical points, name → `(T, 3)` (lab, y up).
    - `ground`: side → (force `(T, 3)` N, its moment about the lab origin `(T, 3)` N·m),
      filtered, at the marker frames.
    - `model`: the calibrated `Model`; `inertia`: its `BodyInertia`.
    - `kinematics`: the projection's `KinematicsSolution` (consistent positions, convergence;
      its ``q̇``, ``q̈`` are the ``consistent`` variant); `variants`: variant name (see
      `VARIANTS`) → `Kinematics`; `dynamics`: variant name → `InverseDynamics`.
    - `joints`: side → ``hip``/``knee``/``ankle`` → (column key, sign that makes it positive in
      extension / plantarflexion, for Winter's support moment).
    - `subject`: what was analysed (files, model, height, mass); `checks`: plain numbers of
      the run's quality checks (a lab trial's plausibility checks under ``"plausibility"``,
      docs/method.md §16; `status`); `landmarks`: the `Landmarks` of a lab trial (else ``None``).
    - `angles`: `(T, n_dof)` driver values for reports (rad; base positions m);
      `timings`: stage → seconds (wall clock, compilation included).
    - `warnings`: sentences on what the run could not decide well (a cut-off chosen at an end
      of its search band or grid) and on every frame a solve flagged (its own
      check failed: docs/method.md §12; `flagged_frames`), also in `summary()` and printed by
      ``gaitjax analyze``.
    - `uncertainty`: the moments' `gaitjax.uncertainty.Uncertainty` once
      `gaitjax.uncertainty.moment_uncertainty` has estimated it, else ``None``.
    - `refilter`: the trial before its low-pass, to filter it again at another cut-off by the
      run's own stages (`gaitjax.pipeline.analyze.LabRefilter`, `SagittalRefilter`: ``at(fc)``
      → points, ground); ``None`` for a result made otherwise.
    """

    t: np.ndarray
    cutoff: float
    force_cutoff: float
    residual: object
    points: dict
    ground: dict
    model: object
    inertia: BodyInertia
    kinematics: KinematicsSolution
    variants: dict
    dynamics: dict
    joints: dict
    subject: dict = field(default_factory=dict)
    checks: dict = field(default_factory=dict)
    landmarks: object = None
    angles: np.ndarray | None = None
    timings: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    dynamic_curve: dict | None = None
    uncertainty: object = None
    refilter: object = None
    ends: str = "odd"

    @classmethod
    def of(cls, t, cutoffs, residual, points, ground, subject, solved, about, stage, warnings, landmarks=None):
        """The `Result` of a run's stages: `cutoffs` (markers', ground reaction's), the `Subject`
        model, what `solve_variants` `solved`, `about` the run (`subject`), the `Stages`' timings,
        and the warnings of the stages and of every frame a solve flagged."""
        model, kin, variants, dynamics = solved
        angles = None if subject.anatomical is None else subject.anatomical(driver_histories(model, kin.q))
        result = cls(
            t,
            *cutoffs,
            residual,
            points,
            ground,
            model,
            subject.inertia,
            kin,
            variants,
            dynamics,
            subject.joints,
            about,
            landmarks=landmarks,
            angles=angles,
            timings=stage.timings,
        )
        return replace(result, warnings=tuple(warnings) + flag_warnings(result))

    @property
    def status(self) -> str:
        """``"flagged"`` when a plausibility check of a lab trial failed (`checks["plausibility"]`,
        docs/method.md §16: the numbers may be wrong), else ``"ok"``."""
        return plausibility_status(self.checks.get("plausibility", {}))

    @property
    def sides(self) -> tuple[str, ...]:
        return tuple(self.joints)

    def joint_moments(self, variant: str = "mass_orthogonal", side: str | None = None) -> dict[str, np.ndarray]:
        """``hip``, ``knee``, ``ankle`` moments `(T,)` (N·m, in the column's sign convention)
        and Winter's ``support`` moment (extensors +) of `side` (default: the first)."""
        res = self.dynamics[variant]
        joints = self.joints[side or self.sides[0]]
        out = {j: res.column(key) for j, (key, _) in joints.items()}
        out["support"] = support_moment(res, {key: sign for key, sign in joints.values()})
        return out

    def jcs_moments(self, variant: str = "mass_orthogonal") -> dict[str, np.ndarray] | None:
        """Each side's hip, knee and ankle moments on the ISB joint coordinate system and the
        distal segment's frame, N·m and N·m/kg (`gaitjax.dynamics.jcs.leg_joint_moments`: column
        name → `(T,)`), or ``None`` for a model without a pelvis and both hips (the sagittal leg)."""
        res = self.dynamics[variant]
        topo = res.topology
        joints = {j.name for j in topo.joints}
        if not (
            {"hip_r", "hip_l", "pelvis_axis"} <= set(topo.slot_names)
            and all(f"{j}_{s}" in joints for j in JOINTS for s in self.sides)
        ):
            return None
        points = {n: np.asarray(self.kinematics.point(n)) for n in topo.slot_names}
        out: dict[str, np.ndarray] = {}
        for s in self.sides:
            M = {j: np.stack([res.column(f"reaction_moment/{j}_{s}/{a}") for a in "xyz"], axis=1) for j in JOINTS}
            out |= leg_joint_moments(points, M, s, mass=self.subject.get("mass_kg"))
        return out

    def flagged_frames(self) -> dict[str, str]:
        """The frames each self-checking solve of the run flagged, by stage (``'3–5, 9'``;
        empty: none; docs/method.md §12)."""
        return {stage: frame_ranges(np.flatnonzero(r.flagged)) for stage, r in _checked(self).items()}

    def summary(self) -> dict:
        """Plain numbers for `summary.json`."""
        k = self.kinematics
        out = {
            "status": self.status,
            "subject": dict(self.subject),
            "frames": len(self.t),
            "rate_hz": float(1.0 / np.median(np.diff(self.t))),
            "cutoff_hz": {"markers": self.cutoff, "forces": self.force_cutoff},
            "max_constraint_violation": {
                "before_projection": float(np.max(k.phi_initial)),
                "after_projection": float(np.max(k.phi_max)),
            },
            "convergence": {
                "all_converged": bool(np.all(k.converged)),
                "iterations_min": int(np.min(k.iterations)),
                "iterations_max": int(np.max(k.iterations)),
            },
            "dynamics_residual_max": {v: float(np.max(self.dynamics[v].residual)) for v in VARIANTS},
            "flagged_frames": self.flagged_frames(),
            "base_residuals": {v: residual_summary(self.dynamics[v]) for v in VARIANTS},
            "checks": dict(self.checks),
            "warnings": list(self.warnings),
            "timings_s": dict(self.timings),
            "programs": {"cache_dir": str(programs.cache_dir()), "this_process": programs.stats()},
        }
        out["cutoff_choice"] = self.cutoff_choice()
        if self.uncertainty is not None:
            out["uncertainty"] = self.uncertainty.summary()
        if isinstance(self.residual, ResidualAnalysis):
            out["residual_analysis"] = {
                "search_range_hz": list(self.residual.search_range),
                "coordinates": list(self.residual.channels),
                "cutoff_per_coordinate_hz": np.asarray(self.residual.cutoff).ravel(),
                "noise_rms_m": np.asarray(self.residual.noise_rms).ravel(),
            }
        return out

    @property
    def cutoff_method(self) -> str:
        """``"auto"``, ``"residual"``, ``"dynamic"`` or ``"fixed"``: what chose the cut-off."""
        if self.dynamic_curve is not None:
            return "dynamic"
        if isinstance(self.residual, WhitenessAnalysis):
            return "auto"
        return "residual" if isinstance(self.residual, ResidualAnalysis) else "fixed"

    def cutoff_choice(self) -> dict:
        """For `summary.json`: which method chose the markers' cut-off, why, and its curve."""
        method, a = self.cutoff_method, self.residual
        out = {"method": method, "cutoff_hz": self.cutoff, "ends": self.ends}
        if method == "auto":
            out |= {
                "why": f"the residual of the filter is closest to white noise at this cut-off: least mean squared "
                f"autocorrelation of the residual at lags 1–{a.lags} over the coordinates (Challis 1999)",
                "fc_grid_hz": a.fc_grid,
                "whiteness": a.statistic,
                "coordinates_used": len(a.channels) - len(a.excluded),
                "excluded_constant": list(a.excluded),
            }
        elif method == "residual":
            lo, hi = a.search_range
            out["why"] = (
                f"Winter's residual analysis over {lo:g}–{hi:g} Hz: the largest of the coordinates' cut-offs, where "
                "each one's residual comes down to its noise line (see residual_analysis)"
            )
        elif method == "dynamic":
            out |= {
                "why": "the least RMS on-plate base residual force over the cut-offs tried",
                "curve": self.dynamic_curve,
            }
        else:
            out["why"] = "given"
        return out


def _checked(result: Result) -> dict:
    """The run's solves that check themselves, by stage name (`flagged`, `issues`)."""
    out = {"consistent_kinematics": result.kinematics, "mass_orthogonal_kinematics": result.variants["mass_orthogonal"]}
    return out | {f"inverse_dynamics ({v})": result.dynamics[v] for v in VARIANTS}


def flag_warnings(result: Result) -> tuple[str, ...]:
    """One warning per failed self-check of the run's solves, naming the stage."""
    return tuple(f"{stage}: {issue}" for stage, r in _checked(result).items() for issue in r.issues)


def residual_summary(res) -> dict:
    """Peak and RMS of the base residual force (N) and moment (N·m), per lab axis."""
    f, m = np.asarray(res.base_force), np.asarray(res.base_moment)
    return {
        "force_peak_n": np.max(np.abs(f), axis=0),
        "force_rms_n": np.sqrt(np.mean(f**2, axis=0)),
        "moment_peak_nm": np.max(np.abs(m), axis=0),
        "moment_rms_nm": np.sqrt(np.mean(m**2, axis=0)),
    }
