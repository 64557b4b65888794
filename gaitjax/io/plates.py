"""Force plates to feet: resampling to the marker clock and assigning contacts to feet.

Resampling goes through the wrench (force and moment about the lab origin), which is finite in
every frame, rather than the centre of pressure, which is undefined outside contact: both are
low-passed below the new Nyquist frequency, spline-resampled, and the centre of pressure and free
moment are found again on the floor plane. The same wrench sum combines two plates under one foot.

Each contact interval of each plate (a run of frames above the threshold) goes to the foot whose
points are nearest its centre of pressure, horizontally, on average over the interval.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..signal import butterworth_lowpass, min_samples, resample
from .errors import AssignmentError, EdgeWarning, MarkerError, PlateNotTouchedWarning, RateWarning, TimeBaseError
from .trial import GroundReactions, MarkerTrial, axis_vector, reactions_from_wrench

__all__ = [
    "Contact",
    "FootReactions",
    "assign_plates",
    "default_foot_markers",
    "foot_reactions",
    "resample_reactions",
]

_SIDE = re.compile(r"^(?P<side>RIGHT|LEFT|R|L)[._ -]?(?P<part>.+)$", re.IGNORECASE)
_FOOT_PARTS = ("HEE", "TOE", "ANK", "MIDFOOT", "FOO", "MT", "CAL")


def _frames(idx: np.ndarray) -> str:
    return f"{idx[0]}–{idx[-1]}" if idx.size > 1 else f"{idx[0]}"


def resample_reactions(
    gr: GroundReactions, t, *, cutoff: float | None = None, what: str = "the markers", pad: str = "odd"
) -> GroundReactions:
    """Ground reactions at the times `t` (s), e.g. the marker frames.

    **Arguments:**
    - `gr`: reactions at their own rate.
    - `t`: new times `(T,)`, uniformly spaced, within `gr.t` (times less than half a plate
      sample beyond its ends get the end sample, with an `EdgeWarning`: times rounded on export).
    - `cutoff`: low-pass cut-off (Hz) applied before resampling; by default a quarter of the new
      rate (half its Nyquist frequency). Not applied when the new rate is higher.
    - `what`: names the target clock in messages.
    - `pad`: how the filter extends the reactions at their ends (`gaitjax.signal.butterworth_lowpass`).

    **Returns:** `GroundReactions` at `t`, contact threshold and floor unchanged.
    """
    t = np.asarray(t, dtype=np.float64)
    src = gr.t
    rate = (t.size - 1) / (t[-1] - t[0])
    tol, half = 1e-6 / gr.rate, 0.5 / gr.rate
    out = np.flatnonzero((t < src[0] - half) | (t > src[-1] + half))
    if out.size:
        raise TimeBaseError(
            f"{gr.source}: {gr.name} spans {src[0]:.4f}–{src[-1]:.4f} s at {gr.rate:g} Hz, but frames "
            f"{_frames(out)} of {what} ({t[out[0]]:.4f}–{t[out[-1]]:.4f} s) lie outside it. Check that "
            "both files share a time origin and the unit (s), or trim the trial to the force data."
        )
    edge = np.flatnonzero((t < src[0] - tol) | (t > src[-1] + tol))
    if edge.size:  # times rounded on export: hold the edge sample over less than half a sample
        short = 1000 * max(src[0] - t[0], t[-1] - src[-1])
        warnings.warn(
            f"{gr.source}: {gr.name} spans {src[0]:.4f}–{src[-1]:.4f} s, {short:.2g} ms short of frames "
            f"{_frames(edge)} of {what} ({t[edge[0]]:.4f} s): less than half its sample ({1000 * half:.3g} ms), "
            "so its edge sample is held there",
            EdgeWarning,
            stacklevel=2,
        )
        t_plate = np.clip(t, src[0], src[-1])
    else:
        t_plate = t
    ratio = gr.rate / rate
    if abs(ratio - round(ratio)) > 1e-6 * max(ratio, 1.0):
        warnings.warn(
            f"{gr.source}: {gr.name} at {gr.rate:g} Hz is not an integer multiple of {what} at "
            f"{rate:g} Hz (ratio {ratio:.6g}); resampled by spline between the two clocks.",
            RateWarning,
            stacklevel=2,
        )
    force, moment = gr.force, gr.moment()
    fc = cutoff if cutoff is not None else rate / 4
    if fc < gr.rate / 2 and src.size >= min_samples():
        force = butterworth_lowpass(force, gr.rate, fc, pad=pad)
        moment = butterworth_lowpass(moment, gr.rate, fc, pad=pad)
    return reactions_from_wrench(
        gr.name,
        t,
        resample(src, force, t_plate),
        resample(src, moment, t_plate),
        up=gr.up,
        floor=gr.floor,
        threshold=gr.threshold,
        source=gr.source,
        rate=rate,
    )


@dataclass(frozen=True)
class Contact:
    """One contact interval of a plate: frames `start`–`stop − 1`, given to `side`;
    `distances` side → mean horizontal distance (m) of that foot's nearest point to the COP."""

    plate: str
    side: str
    start: int
    stop: int
    t_start: float
    t_end: float
    distances: tuple[tuple[str, float], ...]


@dataclass(frozen=True, eq=False)
class FootReactions:
    """Per-foot ground reactions. **Fields:** `feet` side → `GroundReactions`; `contacts` every
    plate contact and the foot it went to; `untouched` plates never above the threshold."""

    feet: dict[str, GroundReactions]
    contacts: tuple[Contact, ...]
    untouched: tuple[str, ...]

    def __getitem__(self, side: str) -> GroundReactions:
        return self.feet[side]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def assign_plates(
    plates: Sequence[GroundReactions],
    feet: Mapping[str, np.ndarray],
    *,
    max_distance: float = 0.25,
    names: Mapping[str, Sequence[str]] | None = None,
) -> FootReactions:
    """Give each contact interval of each plate to the nearest foot and sum per foot.

    **Arguments:**
    - `plates`: reactions of each plate, all at the same times `(T,)`.
    - `feet`: side → foot points `(T, 3)` or `(T, K, 3)` m at those times (heel, toe, ankle…),
      NaN where missing.
    - `max_distance`: farthest (m) the nearest foot may be from the centre of pressure.
    - `names`: side → marker names, only for messages.

    **Returns:** `FootReactions`; a plate never touched gives a `PlateNotTouchedWarning`.
    """
    if not plates:
        raise AssignmentError("no force plates to assign.")
    ref = plates[0]
    for p in plates[1:]:
        if p.t.shape != ref.t.shape or not np.allclose(p.t, ref.t) or p.up != ref.up:
            raise TimeBaseError(
                f"{p.source}: {p.name} and {ref.name} are on different clocks or axes; resample both "
                "to the marker times (resample_reactions) first."
            )
    pts = {}
    for side, x in feet.items():
        x = np.asarray(x, dtype=np.float64)
        x = x[:, None] if x.ndim == 2 else x
        if x.ndim != 3 or x.shape[0] != ref.t.size or x.shape[2] != 3:
            raise AssignmentError(f"foot points of {side!r} have shape {x.shape}; expected ({ref.t.size}, K, 3).")
        pts[side] = x
    u = axis_vector(ref.up)
    sides = list(pts)
    sums = {s: [np.zeros((ref.t.size, 3)), np.zeros((ref.t.size, 3)), []] for s in sides}
    contacts, untouched = [], []
    for p in plates:
        on = p.contact
        if not on.any():
            untouched.append(p.name)
            warnings.warn(
                f"{p.source}: {p.name} never reaches {p.threshold:g} N over frames 0–{on.size - 1} "
                f"({p.t[0]:.3f}–{p.t[-1]:.3f} s): never touched, left out.",
                PlateNotTouchedWarning,
                stacklevel=2,
            )
            continue
        force, moment = p.force, p.moment()
        for a, b in _runs(on):
            d = {}
            for s in sides:
                r = pts[s][a:b] - p.cop[a:b, None]
                r = r - (r @ u)[..., None] * u
                dist = np.linalg.norm(r, axis=-1)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    d[s] = float(np.nanmean(np.nanmin(dist, axis=1)))
            seen = {s: v for s, v in d.items() if np.isfinite(v)}
            where = f"{p.source}: {p.name}, frames {a}–{b - 1} ({p.t[a]:.3f}–{p.t[b - 1]:.3f} s)"
            if not seen:
                listed = {s: list(names[s]) for s in sides} if names else sides
                raise AssignmentError(
                    f"{where}: no foot point is visible ({listed}); fill the gaps or pass other markers."
                )
            side = min(seen, key=seen.get)
            if seen[side] > max_distance:
                feet_said = "; ".join(
                    f"{s} foot ({', '.join(names[s])}) {v:.3f} m" if names else f"{s} {v:.3f} m"
                    for s, v in seen.items()
                )
                only = f" (only the {sides[0]} foot was given; another may stand there)" if len(sides) == 1 else ""
                raise AssignmentError(
                    f"{where}: the plate is on neither foot: the nearest foot ({side}) is {seen[side]:.3f} m from "
                    f"the centre of pressure (> {max_distance} m; {feet_said}){only}; check the foot markers, units "
                    "and axes, or trim the trial to the frames without this contact."
                )
            sums[side][0][a:b] += force[a:b]
            sums[side][1][a:b] += moment[a:b]
            sums[side][2].append(p.floor)
            contacts.append(Contact(p.name, side, int(a), int(b), float(p.t[a]), float(p.t[b - 1]), tuple(d.items())))
    floor_all = float(np.mean([p.floor for p in plates]))
    out = {
        s: reactions_from_wrench(
            s,
            ref.t,
            f,
            m,
            up=ref.up,
            floor=float(np.mean(fl)) if fl else floor_all,
            threshold=ref.threshold,
            source=ref.source,
            rate=ref.rate,
        )
        for s, (f, m, fl) in sums.items()
    }
    return FootReactions(out, tuple(contacts), tuple(untouched))


def default_foot_markers(markers: MarkerTrial) -> dict[str, list[str]]:
    """Right and left foot markers by name: a side prefix (`R`, `L`, `Right`, `Left`, optionally
    followed by `.`, `_`, `-` or space) and a foot part (heel, toe, ankle, midfoot, foot,
    metatarsal, calcaneus: `RHEE`, `L.Toe.Tip`, `RANK`)."""
    found: dict[str, list[str]] = {"right": [], "left": []}
    for n in dict.fromkeys(markers.names):
        m = _SIDE.match(n)
        if m and m["part"].upper().startswith(_FOOT_PARTS):
            found["right" if m["side"].upper().startswith("R") else "left"].append(n)
    missing = [s for s, v in found.items() if not v]
    if missing:
        raise MarkerError(
            f"{markers.source}: unknown marker set, no {' or '.join(missing)} foot markers recognised "
            f"among {', '.join(markers.names)}; pass feet={{'right': [...], 'left': [...]}} naming heel, "
            "toe or ankle markers."
        )
    return found


def foot_reactions(
    markers: MarkerTrial,
    plates: Sequence[GroundReactions],
    *,
    feet: Mapping[str, Sequence[str]] | None = None,
    cutoff: float | None = None,
    max_distance: float = 0.25,
) -> FootReactions:
    """Plates resampled to the marker frames and assigned to the feet.

    **Arguments:**
    - `markers`: the trial, in the plates' lab axes.
    - `plates`: each plate's reactions at its own rate (e.g. `[p.reactions for p in c3d.plates]`).
    - `feet`: side → marker names on that foot; by default `default_foot_markers(markers)`.
    - `cutoff`, `max_distance`: as in `resample_reactions` and `assign_plates`.
    """
    feet = dict(feet) if feet is not None else default_foot_markers(markers)
    for p in plates:
        if p.up != markers.up:
            raise TimeBaseError(
                f"{p.source}: {p.name} has up axis {p.up} but {markers.source} has {markers.up}; "
                "convert both with to_lab()."
            )
    cols = {}
    for s, ns in feet.items():
        for n in ns:
            if n not in markers.names:
                markers.index(n)  # raises, naming the file and its markers
        cols[s] = [j for n in dict.fromkeys(ns) for j, m in enumerate(markers.names) if m == n]
        if not cols[s]:
            raise MarkerError(f"{markers.source}: no markers given for the {s} foot.")
    at_markers = [resample_reactions(p, markers.t, cutoff=cutoff, what=markers.source) for p in plates]
    points = {s: markers.positions[:, c] for s, c in cols.items()}
    return assign_plates(at_markers, points, max_distance=max_distance, names=feet)
