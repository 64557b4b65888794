"""The ground reaction: plates filtered at the markers' cut-off (van den Bogert & de Koning
1996), resampled to the marker frames, assigned to the feet and turned into `Loads`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..dynamics import Load, make_loads
from ..io import GroundReactions, assign_plates, resample_reactions
from ..signal import butterworth_lowpass, resample, residual_analysis

__all__ = ["filtered_plate", "ground_loads", "lab_ground", "plate_wrench"]

_FEET = (("right", "r"), ("left", "l"))


def plate_wrench(forces) -> tuple[np.ndarray, np.ndarray]:
    """Ground reaction as force `(F, 3)` and moment about the lab origin `(F, 3)`.

    `forces`: a mapping with ``force`` `(F, 2|3)` and either ``cop`` (`(F,)` x on the floor, or
    `(F, 3)`) and an optional ``free_moment`` `(F,)` about the vertical, or ``moment`` `(F, 3)`
    about the origin."""
    f = np.asarray(forces["force"], dtype=np.float64)
    f = np.column_stack([f, np.zeros((len(f), 3 - f.shape[1]))]) if f.shape[1] < 3 else f
    if "moment" in forces:
        return f, np.asarray(forces["moment"], dtype=np.float64)
    cop = np.asarray(forces["cop"], dtype=np.float64)
    if cop.ndim == 1:
        cop = np.column_stack([cop, np.zeros((len(cop), 2))])
    m = np.cross(cop, f)
    if "free_moment" in forces:
        m[:, 1] += np.asarray(forces["free_moment"], dtype=np.float64)
    return f, m


def filtered_plate(force, moment, force_t, t, *, cutoff: float | None, ends: str = "odd"):
    """One plate's force and moment `(F, 3)` at `force_t`, low-passed at `cutoff` (Hz; ``None``:
    the force's own residual analysis, ``"forces"`` range) with the trial's `ends` (the filter's
    ``pad``) and resampled to the times `t`. **Returns:** ``(force (T, 3), moment (T, 3), cut-off)``."""
    fs = float(1.0 / np.median(np.diff(force_t)))
    if cutoff is None:
        cutoff = float(np.max(residual_analysis(force[:, :2], fs, search_range="forces", pad=ends).cutoff))
    return (
        resample(force_t, butterworth_lowpass(force, fs, cutoff, pad=ends), t),
        resample(force_t, butterworth_lowpass(moment, fs, cutoff, pad=ends), t),
        cutoff,
    )


def lab_ground(
    plates: Sequence[GroundReactions],
    t,
    points: Mapping[str, np.ndarray],
    feet_points,
    *,
    cutoff: float,
    source: str,
    ends: str = "odd",
):
    """The plates low-passed at `cutoff` (Hz) with the trial's `ends`, at the marker times `t`,
    each assigned to the foot standing on it (`gaitjax.io.assign_plates`; a foot is its
    `feet_points`, ``…_r``/``…_l``; a side without any is not a foot).
    **Returns:** ``(side → (force (T, 3), moment about the origin (T, 3)), the assignment)``."""
    at_frames = [resample_reactions(p, t, cutoff=cutoff, what=source, pad=ends) for p in plates]
    names = {name: [p for p in feet_points if p.endswith(f"_{s}")] for name, s in _FEET}
    names = {name: ps for name, ps in names.items() if ps}
    feet = {name: np.stack([points[p] for p in ps], axis=1) for name, ps in names.items()}
    reactions = assign_plates(at_frames, feet, names=names)
    return {s: (reactions[name].force, reactions[name].moment()) for name, s in _FEET if name in names}, reactions


def ground_loads(topology, ground: Mapping[str, tuple[np.ndarray, np.ndarray]]):
    """`Loads` of each side's ground reaction on ``foot_<side>``: force `(T, 3)` at the lab
    origin plus its moment `(T, 3)` about the origin."""
    return make_loads(
        topology,
        {f"ground_{s}": Load(f"foot_{s}", force=f, point=np.zeros_like(f), moment=m) for s, (f, m) in ground.items()},
    )
