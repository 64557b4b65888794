"""Step 1, condition: the frames every needed marker is seen in, gaps filled, markers low-passed
at one cut-off, chosen from the data by default (docs/method.md §8)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..io import MarkerTrial
from ..kinematics import MissingDataError, check_times
from ..signal import (
    FilterError,
    GapError,
    butterworth_lowpass,
    fill_gaps,
    residual_analysis,
    resample,
    whiteness_cutoff,
)
from ..signal import same_cutoff as largest_cutoff
from ..signal.residual import SEARCH_RANGES
from ..signal.whiteness import varying
from .plausibility import marker_defects, spectrum_frequency

__all__ = [
    "CUTOFF_METHODS",
    "ENDS",
    "check_ends",
    "condition_markers",
    "filter_markers",
    "filter_points",
    "marker_cutoff",
    "on_uniform_times",
    "sampling_rate",
    "trim_to_seen",
]


def sampling_rate(t) -> float:
    """Sampling rate (Hz) of the times `t`: one over their median step."""
    return float(1.0 / np.median(np.diff(np.asarray(t, dtype=np.float64))))


def on_uniform_times(t, x, name: str):
    """`x` `(N, …)` sampled at the increasing times `t` (called `name`), resampled by cubic
    spline onto N uniform times from ``t[0]`` to ``t[-1]``. **Returns:** ``(times, samples)``."""
    t = check_times(t, len(x), name=name, uniform=False)
    grid = np.linspace(t[0], t[-1], len(t))
    return grid, resample(t, x, grid)


def trim_to_seen(trial: MarkerTrial, needed, max_gap: int):
    """The frames where every `needed` marker (file names) is seen, first to last, with gaps of
    up to `max_gap` frames filled. **Returns:** ``(trial, first frame kept, frames dropped)``."""
    cols = [trial.index(n) for n in needed]
    seen = np.isfinite(trial.positions[:, cols]).all(axis=2)
    never = [n for n, s in zip(needed, seen.T, strict=True) if not s.any()]
    if never:
        raise MissingDataError(
            f"{trial.source}: marker(s) {', '.join(never)} are in no frame; the marker map needs "
            "them (give a map without them, or a trial where they were tracked)"
        )
    every = seen.all(axis=1)
    if not every.any():
        raise MissingDataError(
            f"{trial.source}: no frame shows all the {len(cols)} markers the marker map needs at once; "
            "fill or trim the trial"
        )
    first, last = np.flatnonzero(every)[[0, -1]]
    positions = trial.positions[first : last + 1].copy()
    t = trial.t[first : last + 1]
    try:
        positions[:, cols], _ = fill_gaps(positions[:, cols], t, max_gap=max_gap, names=list(needed))
    except GapError as e:
        runs = "; ".join(
            f"{g.name} at file frames {g.first + first}–{g.last + first} "
            f"({g.t_first:.3f}–{g.t_last:.3f} s, {g.length} frames)"
            for g in e.gaps
        )
        raise GapError(
            f"{trial.source}: gaps longer than max_gap = {max_gap} frames: {runs}. Raise max_gap, or trim the trial",
            e.gaps,
        ) from None
    return replace(trial, positions=positions, t=t), int(first), len(trial.t) - len(t)


CUTOFF_METHODS = ("auto", "residual", "dynamic")
"""The cut-off choices besides a number (Hz): ``auto`` the residual closest to white noise
(`gaitjax.signal.whiteness_cutoff`), ``residual`` Winter's residual analysis, ``dynamic`` the
least on-plate base residual force (`analyze_trial`; docs/method.md §8)."""


ENDS = ("odd", "curvature")
"""How the low-pass extends a trial at its ends (`gaitjax.signal.butterworth_lowpass`'s ``pad``):
``odd`` the odd reflection (value and slope continued, as other tools filter: the default),
``curvature`` the odd reflection continuing the filtered signal's curvature too (docs/method.md §8)."""


def check_ends(ends) -> None:
    """Refuse an `ends` that is not one of `ENDS`."""
    if ends not in ENDS:
        raise FilterError(f"ends must be one of {', '.join(map(repr, ENDS))}, got {ends!r}.")


def marker_cutoff(x, fs: float, cutoff, search_range, channels, ends: str = "odd"):
    """The markers' cut-off (Hz), the analysis behind it (`WhitenessAnalysis` for ``"auto"``,
    `ResidualAnalysis` for ``"residual"``, ``None`` if given) and the warnings it calls for.
    `channels`: the names of `x`'s coordinates; constant ones (z of planar data) are left out of
    the choice and its warnings. `ends`: the filter's ``pad`` (`gaitjax.signal.butterworth_lowpass`)."""
    if cutoff == "auto":
        analysis = whiteness_cutoff(x, fs, channels=channels, pad=ends)
        return analysis.cutoff, analysis, whiteness_warnings(analysis)
    if cutoff != "residual":
        return float(cutoff), None, ()
    top = SEARCH_RANGES[search_range][1] if isinstance(search_range, str) else search_range[1]
    # Where the default noise region (2·top to fs/4) is narrower than 1 Hz (or empty): top + 1 to fs/4,
    # 16–25 Hz at 100 Hz, 16–30 Hz at 120 Hz, 9–15 Hz at 60 Hz.
    noise = (top + 1.0, fs / 4) if 2.0 * top > fs / 4 - 1.0 else None
    flat = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    used = varying(flat)
    if not used.any():
        raise FilterError("every marker coordinate is constant: there is nothing to analyse; give the cut-off in Hz.")
    names = [c for c, u in zip(channels, used, strict=True) if u]
    analysis = residual_analysis(
        flat[:, used], fs, search_range=search_range, noise_region=noise, channels=names, pad=ends
    )
    return largest_cutoff(analysis), analysis, edge_warnings(analysis)


def whiteness_warnings(analysis) -> tuple[str, ...]:
    """A warning if the whiteness minimum is at an end of its grid (`WhitenessAnalysis.at_edge`)."""
    if analysis.at_edge is None:
        return ()
    lo, hi = analysis.fc_grid[[0, -1]]
    return (
        f"cut-off auto: the residual is closest to white at the {analysis.at_edge} of the grid {lo:g}–{hi:g} Hz "
        f"({analysis.cutoff:g} Hz): set by the grid, not by the data. Give the cut-off yourself (cutoff= in Hz; "
        "gaitjax analyze --cutoff HZ) or try --cutoff residual.",
    )


def edge_warnings(analysis) -> tuple[str, ...]:
    """A warning for the marker coordinates whose residual-analysis cut-off lies at the bottom,
    and one for those at the top, of the search band (`ResidualAnalysis.edge_channels`)."""
    lo, hi = analysis.search_range
    out = []
    for names, end, wider in zip(
        analysis.edge_channels(), ("bottom", "top"), ((lo / 2, hi), (lo, 1.5 * hi)), strict=True
    ):
        if names:
            listed = ", ".join(names[:8]) + (f" and {len(names) - 8} more" if len(names) > 8 else "")
            which = f"cut-offs of {listed} are" if len(names) > 1 else f"cut-off of {listed} is"
            out.append(
                f"residual analysis: the {which} at the {end} of the search band {lo:g}–{hi:g} Hz: set by the "
                f"band, not by the data. Widen the band (e.g. search_range=({wider[0]:g}, {wider[1]:g}) of "
                "analyze_trial / analyze_sagittal) or give the cut-off yourself (cutoff= in Hz; gaitjax analyze "
                "--cutoff HZ)."
            )
    return tuple(out)


def condition_markers(trial: MarkerTrial, needed, *, max_gap: float, cutoff, search_range, ends: str = "odd"):
    """A lab trial's `needed` markers with the frames that cannot be data made gaps
    (`marker_defects`: at the origin, or jumping), trimmed (`trim_to_seen`, gaps up to `max_gap`
    s filled) and low-passed in all three file axes at one cut-off (`marker_cutoff`), the trial
    extended at its `ends` as the filter's ``pad`` says.
    **Returns:** ``(trial, (first frame, frames dropped), cut-off, analysis, warnings, conditioning,
    unfiltered)``, `conditioning` the defects found and the frequency below which 99 % of the
    markers' power lies (`spectrum_frequency`), for `plausibility_checks`; `unfiltered` the trial
    before the low-pass (`filter_markers` filters it)."""
    cols = [trial.index(n) for n in needed]
    positions = trial.positions.copy()
    gap = max(1, int(round(max_gap * trial.rate)))
    positions[:, cols], conditioning = marker_defects(positions[:, cols], trial.rate, needed, gap)
    lab, first, dropped = trim_to_seen(replace(trial, positions=positions), needed, gap)
    cols = [lab.index(n) for n in needed]
    coordinates = [f"{n} {axis}" for n in needed for axis in "xyz"]  # the file's axes
    conditioning |= {"spectrum_99_hz": spectrum_frequency(lab.positions[:, cols], lab.rate), "rate_hz": lab.rate}
    fc, analysis, warnings = marker_cutoff(lab.positions[:, cols], lab.rate, cutoff, search_range, coordinates, ends)
    filtered = filter_markers(lab, needed, fc, ends)
    return filtered, (first, dropped), fc, analysis, warnings, conditioning, lab


def filter_markers(trial: MarkerTrial, needed, fc: float, ends: str = "odd") -> MarkerTrial:
    """`trial` with its `needed` markers low-passed at `fc` (Hz), in all three file axes, the
    trial extended at its `ends` as the filter's ``pad`` says."""
    cols = [trial.index(n) for n in needed]
    positions = trial.positions.copy()
    positions[:, cols] = butterworth_lowpass(positions[:, cols], trial.rate, fc, pad=ends)
    return replace(trial, positions=positions)


def filter_points(raw: np.ndarray, names, fs: float, *, cutoff, search_range, ends: str = "odd"):
    """Planar points `raw` `(T, P, 3)` (x forward, y up) low-passed in x and y at one cut-off
    (`marker_cutoff`), extended at their `ends` as the filter's ``pad`` says; z is kept.
    **Returns:** ``(name → (T, 3), cut-off, analysis, warnings)``."""
    planar = raw[:, :, :2]
    coordinates = [f"{n} {axis}" for n in names for axis in "xy"]
    fc, analysis, warnings = marker_cutoff(planar, fs, cutoff, search_range, coordinates, ends)
    filtered = raw.copy()
    filtered[:, :, :2] = butterworth_lowpass(planar, fs, fc, pad=ends)
    return {n: filtered[:, i] for i, n in enumerate(names)}, fc, analysis, warnings
