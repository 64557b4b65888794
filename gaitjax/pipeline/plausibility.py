"""Physical plausibility of a lab trial (docs/method.md §16): defects that look like data —
markers at the origin or jumping, a marker map or axes that put a point on the wrong marker,
plates in the wrong unit or sign, a mass in pounds, a wrong time base — found by what a body in
gait can do, each a named check with its threshold and measured value.

A check is ``ok``, ``repaired`` (marker frames treated as gaps and filled: the run goes on, said
so), ``flagged`` (the result may be wrong: `Result.status` is ``"flagged"``), or ``not
applicable``. Certain defects are refused before any work (`refuse_reversed_plates`).
"""

from __future__ import annotations

import numpy as np

from ..io.errors import ForcePlateError
from ..io.trial import axis_vector
from ..kinematics.measure import frame_ranges
from .checks import measured_frames

__all__ = [
    "LIMITS",
    "marker_defects",
    "plausibility_checks",
    "plausibility_warnings",
    "refuse_reversed_plates",
    "spectrum_frequency",
    "status",
]

G = 9.81

#: The thresholds, with their units; docs/method.md §16 gives the reasons.
LIMITS = {
    "marker_acceleration_m_s2": 150.0,  # ≈ 15 g: the top of the shank's impact peaks in running
    "jump_noise_factor": 10.0,  # × the median second difference: the noise floor of a jump
    "cluster_rigidity_mm": 10.0,  # a cluster's rigid fit, RMS over its markers, in any frame
    "point_fit_rms_mm": 100.0,  # consistent point vs its marker estimate, RMS per point
    # longest_fill_ms: a quarter period of the markers' cut-off, 1 / (4 f_c), set per trial
    "segment_length_mm": 25.0,  # bone segments, trial − static
    "stance_force_bw": (0.5, 3.0),  # mean vertical force over a foot's complete stance / body weight
    "residual_mean_bw": 0.1,  # |mean vertical base residual| where every foot's load is measured
    "residual_rms_bw": 0.25,  # its RMS there
    "peak_moment_nm_per_kg": 6.0,  # |hip, knee, ankle moment| / mass
    "spectrum_99_hz": (0.5, 15.0),  # frequency below which 99 % of the markers' power lies
    "stance_foot_speed_m_s": 0.5,  # median forward speed of the foot during a plate contact
}

#: Segments whose ends are the centres of joints of one bone (their length is the bone's);
#: trunk segments bend with the spine, and the upper arm's glenohumeral centre follows the
#: acromion marker over the scapula, so theirs are not compared.
BONES = ("thigh", "shank", "foot", "forearm", "hand", "head")


def refuse_reversed_plates(plates) -> None:
    """Refuse a plate whose vertical force is negative beyond its contact threshold and never
    reaches it positive: the force of the body on the plate, not of the plate on the body (a
    reaction's vertical component is positive, a foot cannot pull on the floor)."""
    for p in plates:
        fv = np.asarray(p.force) @ axis_vector(p.up)
        if np.max(fv, initial=0.0) < p.threshold and np.min(fv, initial=0.0) <= -p.threshold:
            low = np.flatnonzero(fv <= -p.threshold)
            raise ForcePlateError(
                f"{p.source}: {p.name}'s vertical force is negative (down to {np.min(fv):.0f} N at samples "
                f"{frame_ranges(low)}) and never reaches +{p.threshold:g} N: it is the force on the plate, not on "
                "the body. Negate the plate's force channels (the *force_v* columns of a .mot), or check the "
                "files' up axis"
            )


def marker_defects(positions: np.ndarray, rate: float, names, max_gap: int) -> tuple[np.ndarray, dict]:
    """Marker frames that cannot be data, set to NaN so that gap filling treats them: a marker
    exactly at the lab origin (the 0, 0, 0 many exporters write for a lost marker), and frames
    that jumped. A frame's deviation ``|x_i − (x_{i−1} + x_{i+1})/2| = |a| Δt²/2`` is suspect
    above `LIMITS` ``marker_acceleration_m_s2`` plus `jump_noise_factor` × the trial's median
    deviation (the noise floor). Suspect frames of a marker less than `max_gap` frames apart
    form one event: one frame alone is a spike (made a gap); a run from a jump to the jump back
    (a spike's neighbours, or a plateau's first and last frames and theirs) has its inner frames
    made gaps; two adjacent suspects are a jump that does not come back, which of its sides is
    right cannot be told (kept, and flagged). A run of these frames with fewer frames between it
    and an end of the trial than its own length is made a gap to that end, and so trimmed with it
    (a spline across it would extrapolate).

    **Arguments:** `positions` `(T, M, 3)` m (NaN: missing); `rate` Hz; `names` the `M` markers;
    `max_gap` frames. **Returns:** ``(positions with those frames NaN, {"markers_at_origin": …,
    "marker_jumps": …})``, each with the file's frames per marker."""
    x = np.array(positions, dtype=np.float64)
    origin = np.all(x == 0.0, axis=2)
    x[origin] = np.nan
    dev = _deviation(x)
    finite = dev[np.isfinite(dev)]
    floor = float(np.median(finite)) if finite.size else 0.0
    largest = float(np.max(finite, initial=0.0))
    limit = LIMITS["marker_acceleration_m_s2"] / (2.0 * rate**2) + LIMITS["jump_noise_factor"] * floor
    suspect = np.nan_to_num(dev, nan=0.0) > limit
    jumped = np.zeros(origin.shape, dtype=bool)
    steps = np.zeros(origin.shape, dtype=bool)
    for m in np.flatnonzero(suspect.any(axis=0)):
        frames = np.flatnonzero(suspect[:, m])
        for run in np.split(frames, np.flatnonzero(np.diff(frames) > max_gap) + 1):
            first, last = run[0], run[-1]
            if first == last:
                jumped[first, m] = True
            elif last - first == 1:
                steps[first : last + 1, m] = True
            else:
                jumped[first + 1 : last, m] = True
    x[jumped] = np.nan
    bad = origin | jumped
    for m in np.flatnonzero(bad.any(axis=0)):  # too near an end for a spline to span: dropped with it
        for first, last in _runs(bad[:, m]):
            if first < last - first + 1:
                x[: last + 1, m] = np.nan
            if len(x) - 1 - last < last - first + 1:
                x[first:, m] = np.nan
    runs = [last - first + 1 for m in range(bad.shape[1]) for first, last in _runs(bad[:, m])]
    per = lambda mask: {n: frame_ranges(np.flatnonzero(mask[:, i])) for i, n in enumerate(names) if mask[:, i].any()}  # noqa: E731
    return x, {
        "longest_run_frames": max(runs, default=0),
        "markers_at_origin": {"frames": int(origin.sum()), "markers": per(origin)},
        "marker_jumps": {
            "frames": int(jumped.sum()),
            "largest_mm": 1e3 * largest,
            "limit_mm": float(1e3 * limit),
            "markers": per(jumped),
            "steps": per(steps),
        },
    }


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` of each run of `True` in a 1-D bool array, inclusive."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def _deviation(x: np.ndarray) -> np.ndarray:
    """`(T, M)` each frame's distance (m) from the mean of its two neighbours (NaN at the ends and
    next to a missing frame)."""
    dev = np.full(x.shape[:2], np.nan)
    dev[1:-1] = np.linalg.norm(x[1:-1] - 0.5 * (x[:-2] + x[2:]), axis=2)
    return dev


def spectrum_frequency(x: np.ndarray, rate: float, share: float = 0.99) -> float:
    """The frequency (Hz) below which `share` of the power of the coordinates `x` `(T, …)` lies,
    each linearly detrended (overground progression) and Hann-windowed (a trial is not periodic)."""
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    n = np.arange(len(x))
    a = np.polynomial.polynomial.polyfit(n, x, 1)
    x = (x - a[0] - np.outer(n, a[1])) * np.hanning(len(x))[:, None]
    power = np.sum(np.abs(np.fft.rfft(x, axis=0)) ** 2, axis=1)
    cumulative = np.cumsum(power[1:]) / max(np.sum(power[1:]), np.finfo(float).tiny)
    return float(np.fft.rfftfreq(len(x), 1.0 / rate)[1 + np.searchsorted(cumulative, share)])


def _check(value, limit, unit: str, failed: bool, detail: str, what: str = "flagged") -> dict:
    return {"value": value, "limit": limit, "unit": unit, "status": what if failed else "ok", "detail": detail}


def _na(limit, unit: str, why: str) -> dict:
    return {"value": None, "limit": limit, "unit": unit, "status": "not applicable", "detail": why}


def plausibility_checks(result, reactions, plates, conditioning: dict, mass: float, static_lengths) -> dict:
    """Every check of a lab trial, name → ``value``, ``limit``, ``unit``, ``status``, ``detail``
    (a sentence: what was measured where, and what to do when it fails)."""
    weight = G * mass
    checks = {}
    origin, jumps = conditioning["markers_at_origin"], conditioning["marker_jumps"]
    listed = lambda d: "; ".join(f"{n} at file frames {f}" for n, f in d.items())  # noqa: E731
    checks["markers_at_origin"] = _check(
        origin["frames"],
        0,
        "frames",
        origin["frames"] > 0,
        f"markers at the lab origin (0, 0, 0), an exporter's mark of a lost marker, treated as gaps and filled "
        f"(or trimmed at the ends): {listed(origin['markers'])}",
        "repaired",
    )
    steps = jumps["steps"]
    checks["marker_jumps"] = _check(
        round(jumps["largest_mm"], 1),
        round(jumps["limit_mm"], 1),
        "mm",
        jumps["frames"] > 0 or bool(steps),
        (
            f"marker frames farther from their neighbours' mean than {LIMITS['marker_acceleration_m_s2']:g} m/s² "
            f"allows, treated as gaps and filled: {listed(jumps['markers']) or 'none'}"
        )
        + (
            f"; jumps that do not come back (which side is right cannot be told): {listed(steps)}: check these "
            "markers' labels, or trim the trial"
            if steps
            else ""
        ),
        "flagged" if steps else "repaired",
    )
    limit = 1e3 / (4.0 * result.cutoff)
    longest = 1e3 * conditioning["longest_run_frames"] / conditioning["rate_hz"]
    if longest > 0:
        checks["longest_fill_ms"] = _check(
            round(longest, 1),
            round(limit, 1),
            "ms",
            longest > limit,
            "the longest run of marker frames above made a gap and filled by spline"
            + (
                f", longer than a quarter period of the markers' cut-off ({result.cutoff:.2f} Hz), over which a spline "
                "no longer follows their motion: the moments near those frames may be wrong; fill them in your "
                "tracking software, or trim the trial"
                if longest > limit
                else ""
            ),
        )
    else:
        checks["longest_fill_ms"] = _na(round(limit, 1), "ms", "no marker frame made a gap")
    f99 = conditioning["spectrum_99_hz"]
    lo, hi = LIMITS["spectrum_99_hz"]
    checks["spectrum_99_hz"] = _check(
        round(f99, 2),
        [lo, hi],
        "Hz",
        not lo <= f99 <= hi,
        f"99 % of the markers' power lies below {f99:.2f} Hz at the file's rate {conditioning['rate_hz']:g} Hz; "
        "gait's lies within 0.5–15 Hz: check the rate or the time column's unit",
    )
    checks |= _cluster_check(result.landmarks)
    checks |= _fit_checks(result, static_lengths)
    checks |= _plate_checks(result, reactions, plates, weight)
    checks |= _dynamics_checks(result, mass, weight)
    return checks


def _cluster_check(landmarks) -> dict:
    """How far each technical cluster is from rigid (its markers' RMS distance from the rigid
    fit of the static trial's, per frame)."""
    limit = LIMITS["cluster_rigidity_mm"]
    rms = {n: 1e3 * np.asarray(r) for n, r in landmarks.cluster_rms.items()}
    if not rms:
        return {"cluster_rigidity_mm": _na(limit, "mm", "no marker cluster in the map")}
    worst = max(rms, key=lambda n: np.nanmax(rms[n]))
    bad = [f"{n} at frames {frame_ranges(np.flatnonzero(r > limit))}" for n, r in rms.items() if np.any(r > limit)]
    return {
        "cluster_rigidity_mm": _check(
            round(float(np.nanmax(rms[worst])), 2),
            limit,
            "mm",
            bool(bad),
            f"the marker clusters' RMS distance from a rigid fit, worst frame: {worst}"
            + (
                f"; beyond the limit: {'; '.join(bad)}: a marker of the cluster moved on the segment or is "
                "mislabelled there"
                if bad
                else ""
            ),
        )
    }


def _fit_checks(result, static_lengths) -> dict:
    out = {}
    k = result.kinematics
    off = {n: np.asarray(k.point(n)) - result.variants["nonconsistent"].point(n) for n in k.topology.point_names}
    rms = {n: float(1e3 * np.sqrt(np.mean(np.sum(d**2, axis=1)))) for n, d in off.items()}
    worst = max(rms, key=rms.get)
    limit = LIMITS["point_fit_rms_mm"]
    bad = [f"{n} {v:.0f} mm" for n, v in rms.items() if v > limit]
    out["point_fit_rms_mm"] = _check(
        round(rms[worst], 1),
        limit,
        "mm",
        bool(bad),
        f"the consistent model's points against their marker estimates, RMS over the trial: worst {worst}"
        + (
            f"; beyond the limit: {', '.join(bad)}: check the marker map's definition of these points and the "
            "files' axes (--up)"
            if bad
            else ""
        ),
    )
    lengths = result.subject.get("segment_lengths_m", {})
    bones = {s: L for s, L in (static_lengths or {}).items() if s.rsplit("_", 1)[0] in BONES and s in lengths}
    limit = LIMITS["segment_length_mm"]
    if not bones:
        out["segment_length_vs_static_mm"] = _na(limit, "mm", "no static trial")
        return out
    diff = {s: 1e3 * (lengths[s] - L) for s, L in bones.items()}
    worst = max(diff, key=lambda s: abs(diff[s]))
    bad = [f"{s} {d:+.0f} mm" for s, d in diff.items() if abs(d) > limit]
    out["segment_length_vs_static_mm"] = _check(
        round(abs(diff[worst]), 1),
        limit,
        "mm",
        bool(bad),
        f"bone lengths of the trial against the static trial's: worst {worst}"
        + (
            f"; beyond the limit: {', '.join(bad)}: check that both trials share their axes and units and the map "
            "is the same"
            if bad
            else ""
        ),
    )
    return out


def _plate_checks(result, reactions, plates, weight: float) -> dict:
    """The vertical force on each foot over its complete contacts against body weight, and whether
    the foot stands still during each contact (the plates' timing against the markers'). `plates`:
    the plates at their own rates, in the model's axes (y up)."""
    out = {}
    lo, hi = LIMITS["stance_force_bw"]
    t = result.t
    if not plates:
        return out
    if not reactions.contacts:
        peak = max(float(np.max(np.asarray(p.force)[:, 1])) for p in plates)
        out["stance_force_bw"] = _check(
            round(peak / weight, 4),
            [lo, hi],
            "body weight",
            True,
            f"no plate reaches its contact threshold (largest vertical force {peak:.3g} N, {100 * peak / weight:.2g} % "
            "of body weight): no ground reaction enters the moments. Check the plates' units (N, not kN) and sign",
        )
        return out
    means, speeds = {}, {}
    for c in reactions.contacts:
        key = f"{c.plate} → {c.side} {c.t_start:.2f}–{c.t_end:.2f} s"
        if c.start > 0 and c.stop < len(t):  # a whole stance: from heel strike to toe off within the trial
            means[key] = float(np.mean(np.asarray(reactions[c.side].force)[c.start : c.stop, 1])) / weight
        side = c.side[0]
        feet = [n for n in result.points if n.endswith(f"_{side}") and n.split("_")[0] in ("heel", "toe", "ankle")]
        if feet and c.stop - c.start >= 3:
            frames = slice(c.start, c.stop)
            speeds[key] = float(min(np.median(np.gradient(result.points[n][frames, 0], t[frames])) for n in feet))
    if means:
        low, high = min(means, key=means.get), max(means, key=means.get)
        bad = [f"{k}: {v:.2f}" for k, v in means.items() if not lo <= v <= hi]
        value = means[low] if means[low] < lo or not bad else means[high]
        out["stance_force_bw"] = _check(
            round(value, 3),
            [lo, hi],
            "body weight",
            bool(bad),
            f"mean vertical plate force over each complete stance / body weight ({weight:.0f} N): "
            + ", ".join(f"{k}: {v:.2f}" for k, v in means.items())
            + (". Outside gait's range: check the subject's mass (kg) and the plates' units and gain" if bad else ""),
        )
    else:
        out["stance_force_bw"] = _na([lo, hi], "body weight", "no complete stance on a plate within the trial")
    limit = LIMITS["stance_foot_speed_m_s"]
    if speeds:
        worst = max(speeds, key=speeds.get)
        bad = [f"{k}: {v:.2f} m/s" for k, v in speeds.items() if v > limit]
        out["stance_foot_speed_m_s"] = _check(
            round(speeds[worst], 3),
            limit,
            "m/s",
            bool(bad),
            "median forward speed during each plate contact of the foot's point moving least forward (0 "
            "overground, the belt's backward speed on a treadmill)"
            + (
                f": {', '.join(bad)}: the foot swings while the plate says it stands; check the two files' time "
                "bases (rates, time origin)"
                if bad
                else ""
            ),
        )
    return out


def _dynamics_checks(result, mass: float, weight: float) -> dict:
    out = {}
    fy = np.asarray(result.dynamics["mass_orthogonal"].base_force)[:, 1]
    measured = measured_frames(result) if tuple(result.sides) == ("r", "l") else None
    if measured is not None and measured.sum() >= 3:
        where = f"frames {frame_ranges(np.flatnonzero(measured))}, where every stance foot is on a plate"
        mean, rms = float(np.mean(fy[measured])) / weight, float(np.sqrt(np.mean(fy[measured] ** 2))) / weight
        limit = LIMITS["residual_mean_bw"]
        out["residual_mean_bw"] = _check(
            round(mean, 4),
            limit,
            "body weight",
            abs(mean) > limit,
            f"mean vertical base residual force / body weight over {where}"
            + (
                f"; the model's weight and the plates disagree (they carry a body of ≈ {mass * (1 - mean):.0f} kg): "
                "check the mass (kg) and the plates' units and gain"
                if abs(mean) > limit
                else ""
            ),
        )
        limit = LIMITS["residual_rms_bw"]
        out["residual_rms_bw"] = _check(
            round(rms, 4),
            limit,
            "body weight",
            rms > limit,
            f"RMS vertical base residual force / body weight over {where}",
        )
    else:
        both = tuple(result.sides) == ("r", "l")
        why = "no frame where every stance foot is on a plate" if both else "one leg's model"
        out["residual_mean_bw"] = _na(LIMITS["residual_mean_bw"], "body weight", why)
        out["residual_rms_bw"] = _na(LIMITS["residual_rms_bw"], "body weight", why)
    peaks = {}
    for s in result.sides:
        m = result.joint_moments("mass_orthogonal", s)
        for j in ("hip", "knee", "ankle"):
            peaks[f"{j}_{s}"] = float(np.max(np.abs(m[j]))) / mass
    worst = max(peaks, key=peaks.get)
    limit = LIMITS["peak_moment_nm_per_kg"]
    bad = [f"{k} {v:.1f}" for k, v in peaks.items() if v > limit]
    out["peak_moment_nm_per_kg"] = _check(
        round(peaks[worst], 3),
        limit,
        "N·m/kg",
        bool(bad),
        f"largest sagittal joint moment / mass: {worst}"
        + (f"; beyond any reported in gait: {', '.join(bad)} N·m/kg" if bad else ""),
    )
    return out


def plausibility_warnings(checks: dict) -> tuple[str, ...]:
    """One line per check that flagged or repaired: its name, value against limit, and detail."""
    out = []
    for name, c in checks.items():
        if c["status"] in ("flagged", "repaired"):
            limit = "–".join(f"{v:g}" for v in c["limit"]) if isinstance(c["limit"], list) else f"{c['limit']:g}"
            out.append(f"{name} {c['status']} ({c['value']:g} {c['unit']}, limit {limit}): {c['detail']}")
    return tuple(out)


def status(checks: dict) -> str:
    """``"flagged"`` if any check is, else ``"ok"``."""
    return "flagged" if any(c["status"] == "flagged" for c in checks.values()) else "ok"
