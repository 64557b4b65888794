"""The two entry points, one pipeline: a lab trial's files (`analyze_trial`) and a sagittal
leg's arrays (`analyze_sagittal`) run the same stages; they differ only in how the points and
the ground reaction arrive."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..io import GroundReactions, MarkerTrial
from ..io.errors import AxesError, MarkerError
from ..io.trial import axis_vector, lab_rotation
from ..kinematics import check_times
from ..landmarks import WELL_DETERMINED, MarkerMap, MarkerMapError, anatomical_points, compare_hip_centres
from ..kinematics.measure import frame_ranges
from ..signal import FilterError
from .checks import lab_checks, measured_frames, on_plate_force_rms
from .plausibility import plausibility_checks, plausibility_warnings, refuse_reversed_plates
from .condition import check_ends, condition_markers, filter_markers, filter_points, on_uniform_times, sampling_rate
from .ground import filtered_plate, ground_loads, lab_ground, plate_wrench
from .result import Result
from .subject import MODELS, Subject, planar_inertia, subject_model
from .variants import Stages, prepare_programs, solve_variants

__all__ = [
    "DYNAMIC_STEP",
    "LabRefilter",
    "SagittalRefilter",
    "analyze_sagittal",
    "analyze_trial",
    "dynamic_cutoff",
    "dynamic_grid",
    "facing_axis",
]


def analyze_trial(
    trial: MarkerTrial,
    plates: Sequence[GroundReactions],
    *,
    marker_map: MarkerMap,
    mass: float,
    height: float,
    static: MarkerTrial | None = None,
    model: str = "whole-body",
    side: str = "r",
    segments=None,
    cutoff: str | float = "auto",
    same_cutoff: bool = True,
    search_range: str | tuple[float, float] = "markers",
    ends: str = "odd",
    max_gap: float = 0.2,
    hip_centre: str | None = None,
    hip_trial: MarkerTrial | None = None,
    progress=None,
) -> Result:
    """A lab trial through the whole-body model (or the lower body, or one sagittal leg): markers
    and force plates → joint moments.

    **Arguments:**
    - `trial`: the movement trial's markers (`gaitjax.io`); `plates`: each plate's reactions
      at its own rate, in the same lab axes (``[p.reactions for p in c3d.plates]``, or the
      per-foot reactions of a ``.mot``).
    - `marker_map`: markers → the model's points (`gaitjax.landmarks`; its fallbacks and
      subject measurements resolved on this trial, `MarkerMap.for_trial`, and each choice
      listed in `Result.subject["marker_map_notes"]`); `static`: the standing trial the map's
      clusters are calibrated on.
    - `model`: a name of `gaitjax.pipeline.MODELS`: ``"whole-body"``
      (`gaitjax.models.whole_body`), ``"lower-body"`` (`gaitjax.models.lower_body`: pelvis and
      legs, for lower-body marker sets; `default_model` says which of the two a map is for) or
      ``"sagittal"`` (`gaitjax.models.sagittal_leg` of `side`, on the points' projection onto
      the sagittal plane; the map needs only that side's points).
    - `mass` (kg), `height` (m): the subject; `segments`: measured segment properties (TOML
      path or mapping, `gaitjax.models.anthropometry`) replacing de Leva's. Segment lengths
      not given are the trial averages of the anatomical points.
    - `cutoff`, `same_cutoff`, `search_range`, `ends`: as in `analyze_sagittal` (the search range is
      residual analysis'; by default the paper's 2–8 Hz for walking), and ``"dynamic"``: the
      cut-off of `dynamic_grid` with the least on-plate base residual force
      (`dynamic_cutoff`; whole-body and lower-body models, trials with plates). Without
      `same_cutoff` the plates are filtered at a quarter of their rate.
    - `max_gap`: longest marker gap (s) filled by spline; the trial is first trimmed to the
      frames from the first to the last in which every marker the map needs is seen.
    - `hip_centre`: ``"harrington"``, ``"bell"`` or ``"score"`` (the functional centre of the
      thigh's motion on the pelvis, Ehrig et al. 2006) for every hip point, instead of the
      map's (`gaitjax.landmarks.HIP_CHOICES`); `hip_trial`: the range-of-motion trial SCoRE is
      fitted to (default: this trial), in the same lab axes.
    - `progress`: called with each stage's name as it starts, or ``None``.

    **Returns:** a `Result` for the model's sides, in the model's lab axes: y up, x the
    horizontal file axis the feet point along (`facing_axis`), z to the right.
    """
    check_ends(ends)
    if cutoff == "dynamic":
        if len(subject_model(model).sides(side)) != 2:
            raise FilterError(
                f"--cutoff dynamic needs both legs on plates (the whole-body or lower-body model), not the {model} "
                "model: use --cutoff auto, or residual, or a cut-off in Hz"
            )
        options = dict(marker_map=marker_map, mass=mass, height=height, static=static, model=model, side=side)
        options |= dict(segments=segments, max_gap=max_gap, hip_centre=hip_centre, hip_trial=hip_trial, ends=ends)

        def run(fc, progress=None, same=same_cutoff):
            return analyze_trial(trial, plates, **options, cutoff=fc, same_cutoff=same, progress=progress)

        return dynamic_cutoff(run, trial.rate, progress)
    describe = subject_model(model)
    check_times(trial.t, len(trial.t), name=f"{trial.source}: the time column")
    refuse_reversed_plates(plates)
    prepare_programs(describe.topology(side), describe.sides(side))
    stage = Stages(progress)
    marker_map, notes, needed = map_for_trial(marker_map, trial, static, describe, side)
    lab, frames, fc, analysis, warnings, conditioning, unfiltered = stage(
        "filter",
        condition_markers,
        trial,
        needed,
        max_gap=max_gap,
        cutoff=cutoff,
        search_range=search_range,
        ends=ends,
    )
    lm = stage("anatomical_points", lab_points, marker_map, lab, plates, describe, side, static, hip_centre, hip_trial)
    cutoffs = (fc, fc if same_cutoff else min(p.rate for p in plates) / 4)  # markers, ground reaction
    feet = describe.feet_points(side, marker_map)
    ground, reactions = stage(
        "ground_reactions",
        lab_ground,
        lm.plates,
        lab.t,
        lm.points,
        feet,
        cutoff=cutoffs[1],
        source=lab.source,
        ends=ends,
    )
    subject = stage(
        "model", describe.subject, lm.points, lm.vectors, height=height, mass=mass, segments=segments, side=side
    )
    ground = {s: ground[s] for s in subject.sides}
    solved = solve_variants(subject, lab.t, ground_loads(subject.topology, ground), stage)
    about = lab_subject(model, lab, static, plates, marker_map, mass, height, frames, subject, lm, notes)
    warnings += lm.warnings
    result = Result.of(
        lab.t, cutoffs, analysis, lm.points, ground, subject, solved, about, stage, warnings, lm.landmarks
    )
    static_lengths = describe.static_lengths(lm.landmarks.static_points)
    checks = lab_checks(result, reactions, mass, static_lengths)
    checks["plausibility"] = plausibility_checks(result, reactions, lm.plates, conditioning, mass, static_lengths)
    refilter = LabRefilter(
        unfiltered,
        tuple(needed),
        (marker_map, describe, side, static, hip_centre, hip_trial),
        lm.plates,
        tuple(feet),
        subject.sides,
        None if same_cutoff else cutoffs[1],
        ends,
    )
    return replace(
        result,
        ends=ends,
        checks=checks,
        warnings=result.warnings + plausibility_warnings(checks["plausibility"]),
        refilter=refilter,
    )


DYNAMIC_STEP = 1.0
"""Hz between the cut-offs `dynamic_cutoff` tries."""


def dynamic_grid(fs: float) -> np.ndarray:
    """The cut-offs `dynamic_cutoff` tries at marker rate `fs`: 2 Hz to fs/4 (at most 20 Hz),
    `DYNAMIC_STEP` apart."""
    return np.arange(2.0, min(fs / 4, 20.0) + 1e-9, DYNAMIC_STEP)


def dynamic_cutoff(run, fs: float, progress=None) -> Result:
    """The run at the cut-off of `dynamic_grid` whose on-plate base residual force is least.

    Where every stance foot stands on a plate the plates measure the whole ground reaction, and
    the base residual force is the disagreement between the body's acceleration from the
    markers and from the plates (`checks.on_plate_force_rms`): a measure of the cut-off
    independent of the markers' own statistics. For the curve the plates are filtered only at
    a quarter of their rate: filtered at the markers' cut-off too, both sides of the linear
    Newton equation would lose the same content and the residual would fall with the cut-off
    without measuring what the filter took. The returned run filters both at the chosen
    cut-off (unless `same_cutoff` was off). `run(fc, progress=None, same=...)` analyses the
    trial at `fc`, the plates at the same cut-off if `same`.
    **Returns:** the `Result` at the minimum, with the curve in `Result.dynamic_curve`.
    """
    grid = dynamic_grid(fs)
    curve = []
    for fc in grid:
        result = run(float(fc), same=False)
        measured = measured_frames(result)
        if not measured.any():
            raise FilterError(
                "--cutoff dynamic needs frames where every stance foot is on a plate, and this trial has none: "
                "use --cutoff auto, or residual, or a cut-off in Hz"
            )
        curve.append(on_plate_force_rms(result, measured))
        result_plates_cutoff = result.force_cutoff
    best = int(np.argmin(curve))
    result = run(float(grid[best]), progress)
    about = {
        "cutoff_hz": grid.tolist(),
        "on_plate_base_force_rms_n": curve,
        "plates_filtered_at_hz": result_plates_cutoff,
        "frames": frame_ranges(np.flatnonzero(measured_frames(result))),
    }
    warnings = ()
    if best in (0, len(grid) - 1):
        warnings = (
            f"cut-off dynamic: the least on-plate base residual force is at the {'bottom' if best == 0 else 'top'} "
            f"of the cut-offs tried, {grid[0]:g}–{grid[-1]:g} Hz: set by the range, not by the data.",
        )
    return replace(result, dynamic_curve=about, warnings=result.warnings + warnings)


def map_for_trial(marker_map: MarkerMap, trial: MarkerTrial, static, describe, side: str):
    """The marker map resolved on this trial (`MarkerMap.for_trial`: each point's first buildable
    definition), after refusing a map without the model's points or a trial without the map's
    markers. **Returns:** ``(map, notes on the choices made, the file's names of the markers
    needed)``."""
    points = describe.points(side, marker_map)
    undefined = [n for n in points if n not in marker_map.rules]
    if undefined:
        raise MarkerMapError(
            f"{marker_map.source} does not define the {describe.name} model's point(s) {', '.join(undefined)}; add "
            f"them to [points], or choose another model (--model {' | '.join(MODELS)})"
        )
    marker_map, notes = marker_map.for_trial(trial, static=static, points=points)
    needed = [marker_map.resolve(n, trial.names) for n in describe.markers(marker_map, side)]
    _check_present(marker_map, trial, needed)
    return marker_map, notes, needed


def lab_subject(model, lab, static, plates, marker_map, mass, height, frames, subject, lm, notes) -> dict:
    """What a lab trial's run analysed (`Result.subject`): files, model, subject, frames used."""
    first, dropped = frames
    return {
        "model": model,
        "markers": lab.source,
        "static": static.source if static is not None else None,
        "forces": sorted({p.source for p in plates}),
        "marker_map": marker_map.source,
        "mass_kg": float(mass),
        "height_m": float(height),
        "facing_axis_in_file": lm.forward,
        "frames_used": [first, first + len(lab.t) - 1],
        "frames_dropped": dropped,
        "segment_lengths_m": subject.lengths,
        "hip_centres": lm.hips,
        "marker_map_notes": list(notes),
    }


def _check_present(marker_map: MarkerMap, trial: MarkerTrial, needed) -> None:
    """Refuse a trial that lacks a marker the map needs, naming the points built from it."""
    absent = [n for n in dict.fromkeys(needed) if n not in trial.names and "#" not in n]
    if absent:
        users = {
            m: [p for p, r in marker_map.rules.items() if m in marker_map.definition_markers(r) + r.cluster]
            for m in absent
        }
        said = "; ".join(f"{m} (for {', '.join(u) or 'a vector'})" for m, u in users.items())
        raise MarkerError(
            f"{trial.source}: no marker {said}, which {marker_map.source} needs ({len(trial.t)} frames, "
            f"markers: {', '.join(trial.names)}); give a map for this marker set (--marker-map), or add an alias "
            "or a fallback for it"
        )


class LabPoints(NamedTuple):
    """Step 2's output: the `Landmarks` in the model's axes, the file's axis the subject faces,
    the plates in the model's axes, the hip centres' summary and warnings."""

    landmarks: object
    forward: str
    plates: list
    hips: dict
    warnings: tuple[str, ...]

    @property
    def points(self) -> dict:
        return self.landmarks.points

    @property
    def vectors(self) -> dict:
        return self.landmarks.vectors


def lab_points(marker_map: MarkerMap, lab: MarkerTrial, plates, describe, side: str, static, hip_method, functional):
    """Step 2, points: the model's anatomical points (and the map's vectors) of the filtered trial,
    turned with the plates from the file's axes into the model's (y up, x the facing axis); hips
    by `hip_method` (fitted to the `functional` trial for ``score``) or the map's, and how far the
    estimators' centres lie apart (`hip_centres`). **Returns:** `LabPoints`."""
    landmarks, forward, in_file = model_axes_landmarks(marker_map, lab, describe, side, static, hip_method, functional)
    hips = hip_centres(marker_map, lab, in_file, static=static, functional=functional, method=hip_method)
    warnings = tuple(hips.pop("warnings"))
    return LabPoints(landmarks, forward, [p.to_lab("y", forward) for p in plates], hips, warnings)


def model_axes_landmarks(marker_map: MarkerMap, lab: MarkerTrial, describe, side: str, static, hip_method, functional):
    """The anatomical points and vectors of `lab` by the marker map, in the model's axes (y up, x
    the facing axis). **Returns:** ``(landmarks, facing axis in the file, landmarks in the file's axes)``."""
    landmarks = anatomical_points(
        marker_map,
        lab,
        static=static,
        names=describe.points(side, marker_map),
        vectors=describe.vectors,
        hip_method=hip_method,
        functional=functional,
    )
    check_vertical(landmarks.points, lab.up, lab.source)
    forward = facing_axis(landmarks.points, lab.up)
    R = lab_rotation(lab.up, forward, "y")
    turned = replace(
        landmarks,
        points={n: p @ R.T for n, p in landmarks.points.items()},
        vectors={n: v @ R.T for n, v in landmarks.vectors.items()},
    )
    return turned, forward, landmarks


@dataclass(frozen=True, eq=False)
class LabRefilter:
    """A lab trial low-passed again at another markers' cut-off by the run's own steps 1–3
    (`at`): the uncertainty's cut-off source (docs/method.md §17). **Fields:** the conditioned
    trial before its low-pass and the markers it filters; the arguments of its anatomical
    points (map, model description, side, static trial, hip method, functional trial); the plates
    in the model's axes; the feet's points; the model's sides; the ground reaction's own cut-off
    (Hz), ``None`` where it follows the markers' (`same_cutoff`); the filter's `ends`."""

    unfiltered: MarkerTrial
    needed: tuple[str, ...]
    points_of: tuple
    plates: list
    feet: tuple[str, ...]
    sides: tuple[str, ...]
    force_cutoff: float | None
    ends: str = "odd"

    def at(self, fc: float) -> tuple[dict, dict]:
        """``(points and the map's vectors, name → (T, 3); ground, side → (force, moment about
        the origin) (T, 3))`` of the trial low-passed at `fc` (Hz), as the run makes them."""
        lab = filter_markers(self.unfiltered, self.needed, fc, self.ends)
        landmarks, _, _ = model_axes_landmarks(self.points_of[0], lab, *self.points_of[1:])
        cutoff = fc if self.force_cutoff is None else self.force_cutoff
        ground, _ = lab_ground(
            self.plates, lab.t, landmarks.points, self.feet, cutoff=cutoff, source=lab.source, ends=self.ends
        )
        return landmarks.points | landmarks.vectors, {s: ground[s] for s in self.sides}


@dataclass(frozen=True, eq=False)
class SagittalRefilter:
    """A sagittal leg's points and plate low-passed again at another cut-off as `analyze_sagittal`
    filters them (`at`). **Fields:** the raw points `(T, P, 3)`, their names, the marker rate
    (Hz), the plate's force and moment about the origin at `force_t`, the marker times `t`, the
    side, the ground reaction's own cut-off (Hz; ``None``: the markers'), the filter's `ends`."""

    raw: np.ndarray
    names: tuple[str, ...]
    fs: float
    force: np.ndarray
    moment: np.ndarray
    force_t: np.ndarray
    t: np.ndarray
    side: str
    force_cutoff: float | None
    ends: str = "odd"

    def at(self, fc: float) -> tuple[dict, dict]:
        """``(points, name → (T, 3); ground, side → (force, moment about the origin))`` at `fc` (Hz)."""
        points, _, _, _ = filter_points(self.raw, self.names, self.fs, cutoff=fc, search_range=None, ends=self.ends)
        cutoff = fc if self.force_cutoff is None else self.force_cutoff
        force, moment, _ = filtered_plate(self.force, self.moment, self.force_t, self.t, cutoff=cutoff, ends=self.ends)
        return points, {self.side: (force, moment)}


def hip_centres(marker_map: MarkerMap, lab: MarkerTrial, landmarks, *, static, functional, method) -> dict:
    """For `summary.json`: the hip method of each hip point and how far the estimators' centres lie
    from each other (`compare_hip_centres`), and ``warnings`` for a poorly determined functional
    centre."""
    used = {n: method or r.method for n, r in marker_map.rules.items() if r.kind == "hip"}
    try:
        distances = compare_hip_centres(marker_map, lab, static=static, functional=functional)
    except MarkerError as e:  # a hip whose pelvis markers only the static trial has
        distances = {"unavailable": str(e)}
    warnings = [
        f"{n}: the functional centre is poorly determined by this motion (SCoRE's spread {f.spread:.3f} < "
        f"{WELL_DETERMINED}: mostly flexion), so soft-tissue motion shifts it along the flexion axis; "
        "fit it to a range-of-motion trial (--hip-trial) or use a regression (--hip-centre harrington)"
        for n, f in landmarks.functional.items()
        if f.spread < WELL_DETERMINED
    ]
    return {"method": used, "between_methods": distances, "warnings": warnings}


def check_vertical(points: Mapping[str, np.ndarray], up: str, source: str) -> None:
    """Refuse (`AxesError`) a trial whose hips are not above its ankles along the vertical axis
    `up` it was read with, naming the axis they are above along (a lab's vertical axis that the
    file does not record, or the wrong one given)."""
    sides = [s for s in "rl" if f"hip_{s}" in points and f"ankle_{s}" in points]
    if not sides:
        return
    d = sum(np.nanmean(points[f"hip_{s}"] - points[f"ankle_{s}"], axis=0) for s in sides) / len(sides)
    k = int(np.argmax(np.abs(d)))
    axis = ("+" if d[k] > 0 else "-") + "xyz"[k]
    if axis == up or not np.isfinite(d[k]):
        return
    fix = f"pass --up {axis[1]}" if axis in ("+y", "+z") else f"turn the file's axes so that {axis} is +y or +z"
    along = 1000 * float(d @ axis_vector(up))
    raise AxesError(
        f"{source}: read with the vertical axis {up}, but the hips lie {abs(along):.0f} mm "
        f"{'above' if along > 0 else 'below'} the ankles along it and {1000 * abs(d[k]):.0f} mm above them along "
        f"{axis}: the lab's vertical is {axis}; {fix} (or set up in the marker map)"
    )


def facing_axis(points: Mapping[str, np.ndarray], up: str) -> str:
    """The signed horizontal lab axis (``"+x"``, ``"-y"``, …) nearest to where the feet point:
    the mean heel (or ankle) → toe direction of both feet (or the one given) over the trial
    (overground or treadmill alike)."""
    sides = [s for s in "rl" if f"toe_{s}" in points]
    d = sum(np.nanmean(points[f"toe_{s}"] - points.get(f"heel_{s}", points[f"ankle_{s}"]), axis=0) for s in sides)
    d[np.argmax(np.abs(axis_vector(up)))] = 0.0
    k = int(np.argmax(np.abs(d)))
    return ("+" if d[k] >= 0 else "-") + "xyz"[k]


def analyze_sagittal(
    points: Mapping[str, np.ndarray],
    t,
    forces: Mapping[str, np.ndarray],
    force_t,
    *,
    segments: Mapping[str, Mapping[str, float]],
    side: str = "r",
    rate: float | None = None,
    cutoff: str | float = "auto",
    same_cutoff: bool = True,
    search_range: str | tuple[float, float] = (2.0, 15.0),
    ends: str = "odd",
    resample_times: bool = False,
    progress=None,
) -> Result:
    """Filtered markers and ground reaction → consistent kinematics → inverse dynamics.

    **Arguments:**
    - `points`: `hip_{side}`, `knee_{side}`, `ankle_{side}`, `toe_{side}` → `(T, 3)` (m, lab
      frame, x forward, y up), raw.
    - `t`: `(T,)` marker times (s), uniform (`gaitjax.kinematics.check_times`).
    - `forces`: the plate's outputs at `force_t` (`plate_wrench`): ``force`` `(F, 2|3)` N and
      ``cop`` `(F,)` m (x on the floor), optional ``free_moment``; or ``moment`` about the origin.
    - `force_t`: `(F,)` plate times (s), uniform, covering `t`.
    - `segments`: body name → ``mass`` kg, ``inertia`` kg·m² (about the COM, sagittal),
      ``com`` fraction of ``length`` from the proximal point, ``length`` m.
    - `side`: ``"r"`` or ``"l"``.
    - `rate`: marker rate (Hz); default from `t`.
    - `cutoff`: ``"auto"`` (the default: the cut-off whose residual is closest to white noise,
      `gaitjax.signal.whiteness_cutoff`, over 2 Hz to a quarter of the rate), ``"residual"``
      (Winter's residual analysis over `search_range`; the largest coordinate's cut-off,
      `gaitjax.signal.same_cutoff`) or a cut-off in Hz. Coordinates that do not vary are left
      out of either choice.
    - `same_cutoff`: filter the ground reaction at the markers' cut-off (default, van den
      Bogert & de Koning 1996); if ``False``, by its own residual analysis (``"forces"`` range).
    - `search_range`: band (Hz) for the markers' residual analysis (``cutoff="residual"``). The default 2–15 Hz is
      for running: heel strike puts content above the paper's 8 Hz into the distal markers
      (see `tests/test_signal_isb.py`); pass ``"markers"`` for the paper's 2–8 Hz.
    - `ends`: how the low-pass extends the trial at its ends (`gaitjax.pipeline.condition.ENDS`):
      ``"odd"`` (the default: odd reflection, as other tools filter) or ``"curvature"`` (the
      odd reflection continuing the filtered signal's curvature, so the accelerations are not
      pulled toward zero over the first and last period of the cut-off: docs/method.md §8).
    - `resample_times`: if ``True``, times need not be uniform: the markers and the plate's
      force and moment are each resampled by cubic spline (`gaitjax.signal.resample`) onto as
      many uniform times from their first time to their last (the mean step: within 1 ms/(T − 1)
      of the true step for times rounded to 1 ms, where the median step is off by up to
      0.5 ms), and the result's `t` is that grid. For samples taken at the times given; times
      only rounded on export are better rebuilt from the rate (``t[0] + np.arange(T) / rate``).
    - `progress`: called with each stage's name as it starts (e.g. `print`), or ``None``.

    **Returns:** a `Result`.
    """
    if cutoff == "dynamic":
        raise FilterError(
            "cutoff='dynamic' needs a lab trial with both legs on plates (analyze_trial): use 'auto', 'residual' "
            "or a cut-off in Hz"
        )
    check_ends(ends)
    stage = Stages(progress)
    describe = MODELS["sagittal"]
    topology = describe.topology(side)
    names = topology.point_names
    raw = np.stack([np.asarray(points[n], dtype=np.float64) for n in names], axis=1)  # (T, P, 3)
    force, moment = plate_wrench(forces)
    if resample_times:
        t, raw = on_uniform_times(t, raw, "t (marker times)")
        force_t, wrench = on_uniform_times(force_t, np.stack([force, moment], axis=1), "force_t (plate times)")
        force, moment = wrench[:, 0], wrench[:, 1]
    remedy = ", or pass resample_times=True"
    t = check_times(t, len(raw), name="t (marker times)", remedy=remedy)
    force_t = check_times(force_t, len(force), name="force_t (plate times)", remedy=remedy)
    prepare_programs(topology, side)
    fs = float(rate) if rate is not None else sampling_rate(t)
    filtered, fc, analysis, warnings = stage(
        "filter", filter_points, raw, names, fs, cutoff=cutoff, search_range=search_range, ends=ends
    )
    plate = (force, moment, force_t)
    force, moment, fc_plate = stage(
        "ground_reactions", filtered_plate, force, moment, force_t, t, cutoff=fc if same_cutoff else None, ends=ends
    )
    ground = {side: (force, moment)}
    subject = Subject(topology, filtered, planar_inertia(topology, segments), side, {side: describe.joints(side)}, {})
    solved = solve_variants(subject, t, ground_loads(topology, ground), stage)
    about = {"model": "sagittal", "side": side}
    result = Result.of(t, (fc, fc_plate), analysis, filtered, ground, subject, solved, about, stage, warnings)
    refilter = SagittalRefilter(raw, tuple(names), fs, *plate, t, side, None if same_cutoff else fc_plate, ends)
    return replace(result, ends=ends, refilter=refilter)
