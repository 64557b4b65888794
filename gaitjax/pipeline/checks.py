"""Step 6, checks: plain numbers that say how far a run can be trusted (`Result.checks`)."""

from __future__ import annotations

import numpy as np

from ..cycles import gait_events
from ..kinematics.measure import frame_ranges

__all__ = ["dynamic_checks", "lab_checks", "measured_frames", "on_plate_force_rms"]


def lab_checks(result, reactions, mass: float, static_lengths) -> dict:
    """Quality numbers of a lab trial: joint centres of the consistent kinematics against their
    marker estimates, clusters' rigidity, segment lengths against the static trial's
    (`static_lengths`, segment → m; empty: not compared), plates, and `dynamic_checks`."""
    k, lm = result.kinematics, result.landmarks
    names = k.topology.point_names
    dist = {
        n: np.linalg.norm(np.asarray(k.point(n)) - result.variants["nonconsistent"].point(n), axis=1) for n in names
    }
    checks = {
        "consistent_vs_estimated_point_mm": {
            n: {"rms": float(1e3 * np.sqrt(np.mean(d**2))), "max": float(1e3 * d.max())} for n, d in dist.items()
        },
        "cluster_fit_rms_max_mm": {n: float(1e3 * r.max()) for n, r in lm.cluster_rms.items()},
        "plates": [
            {"plate": c.plate, "foot": c.side, "t_start": c.t_start, "t_end": c.t_end} for c in reactions.contacts
        ],
        "plates_untouched": list(reactions.untouched),
    }
    if static_lengths:
        checks["segment_length_trial_minus_static_mm"] = {
            seg: float(1e3 * (result.subject["segment_lengths_m"][seg] - L)) for seg, L in static_lengths.items()
        }
    return checks | dynamic_checks(result, mass)


def dynamic_checks(result, mass: float) -> dict:
    """The plantarflexor peak (N·m/kg) and the vertical base residual of the default variant: over
    the trial, and (both legs) over the frames where every stance foot is on a plate."""
    checks = {}
    m = {s: result.joint_moments("mass_orthogonal", s) for s in result.sides}
    checks["peak_plantarflexor_moment_nm_per_kg"] = {
        s: float(np.max(result.joints[s]["ankle"][1] * m[s]["ankle"]) / mass) for s in m
    }
    fy = np.asarray(result.dynamics["mass_orthogonal"].base_force)[:, 1]
    checks["vertical_residual_force"] = _peak_rms(fy, mass)
    measured = measured_frames(result) if tuple(result.sides) == ("r", "l") else None
    if measured is not None and measured.any():  # both feet, and frames where every stance foot is on a plate
        checks["vertical_residual_force_on_plates"] = _peak_rms(fy[measured], mass) | {
            "frames": frame_ranges(np.flatnonzero(measured))
        }
        checks["residual_force_on_plates_rms_n"] = on_plate_force_rms(result, measured)
    return checks


def on_plate_force_rms(result, measured=None) -> float:
    """RMS over the `measured` frames (default `measured_frames`) of the magnitude of the default
    variant's base residual force (N): there the plates measure the whole ground reaction, so the
    residual is the disagreement of the body's acceleration from the markers with the plates'."""
    measured = measured_frames(result) if measured is None else measured
    f = np.asarray(result.dynamics["mass_orthogonal"].base_force)[measured]
    return float(np.sqrt(np.mean(np.sum(f**2, axis=1))))


def _peak_rms(fy, mass: float) -> dict:
    return {
        "peak_n": float(np.max(np.abs(fy))),
        "rms_n": float(np.sqrt(np.mean(fy**2))),
        "peak_body_weight": float(np.max(np.abs(fy)) / (9.81 * mass)),
    }


def measured_frames(result) -> np.ndarray:
    """`(T,)` bool: the frames in which each foot is in swing or stands on a plate (gait events,
    `gaitjax.cycles.gait_events`), so that the ground reaction on the body is measured whole.
    Elsewhere a foot stands beside the plates and the residual holds its unmeasured load. A
    stance cut by the trial's start or end is measured when its one event comes from a plate
    (the plate carried the foot from the first frame, or to the last)."""
    t = result.t
    events = gait_events(t, result.points, result.ground)
    measured = np.ones(len(t), dtype=bool)
    for s in result.sides:
        mine = [e for e in events if e.side == s]
        if not mine:
            continue
        start = (float(t[0]), mine[0].source) if mine[0].kind == "toe_off" else None
        for e in mine + [None]:
            if e is None or e.kind == "toe_off":
                if start is not None:
                    end = (float(t[-1]), start[1]) if e is None else (e.time, e.source)
                    if "kinematic" in (start[1], end[1]):
                        measured &= ~((t >= start[0] - 1e-9) & (t <= end[0] + 1e-9))
                start = None
            else:
                start = (e.time, e.source)
    return measured
