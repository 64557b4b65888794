"""The default cut-off: the one that leaves a residual closest to white noise (Challis 1999;
docs/method.md §8).

Low-passing `y = x + e` at `fc` leaves the residual `y − ŷ_fc`. Below the signal's bandwidth
the residual holds signal, which is smooth: its samples are strongly correlated. Far above it
the residual is only the top of the noise band, whose autocorrelation oscillates. In between,
where the filter has removed the noise and kept the signal, the residual is closest to white.
The statistic at each candidate is the mean over coordinates of

    W(fc) = Σ_{k=1}^{L} ρ_k²,    ρ_k = Σ_n r_n r_{n+k} / Σ_n r_n²   (r the residual, demeaned),

the squared autocorrelation at lags 1 … `L` (5 samples); the cut-off is its minimum on the
grid. One cut-off for all coordinates, as the pipeline filters them.

Challis reported the choice near the cut-off that minimizes the error of accelerations, what
joint moments need. Measured on simulated running (`benchmarks/cutoff.py`), it is 1–2 Hz below
the cut-off that minimizes the moments' error at 100 Hz, on it at 200 Hz; Winter's residual
analysis chooses lower at 100 Hz, and the minimum of an unbiased estimate of the markers'
acceleration error (Stein's, summed over the coordinates) far higher: it is set by the foot's
impact, which the moments barely feel.

**Left out.** A coordinate that does not vary (z of planar data, a constant column) carries
nothing to choose by: it is excluded (`WhitenessAnalysis.excluded`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .filter import FilterError, lowpass_residuals

LAGS = 5
"""Lags (samples) of the residual's autocorrelation that the statistic sums."""

FLAT = 1e-9
"""A coordinate whose range is below this fraction of the largest coordinate's range (or
exactly zero) is constant and left out."""

_GRID_STEP = 0.25  # Hz


@dataclass(frozen=True)
class WhitenessAnalysis:
    """The cut-off whose residual is closest to white, and the curve behind it.

    **Fields:**
    - `cutoff`: the chosen cut-off (Hz).
    - `fc_grid`: the candidate cut-offs (Hz), shape `(K,)`.
    - `statistic`: `W(fc)` at each candidate, the mean over the coordinates used (`(K,)`).
    - `lags`: `L` of the statistic.
    - `channels`: a name per coordinate; `excluded`: those left out (constant).
    - `at_edge`: ``"bottom"`` or ``"top"`` if the minimum is the grid's first or last point (the
      grid set the cut-off, not the data), else ``None``.
    """

    cutoff: float
    fc_grid: np.ndarray
    statistic: np.ndarray
    lags: int
    channels: tuple[str, ...]
    excluded: tuple[str, ...]
    at_edge: str | None


def varying(x, *, axis: int = 0) -> np.ndarray:
    """Per channel of `x` (time along `axis`): whether it varies (see `FLAT`)."""
    span = np.ptp(np.asarray(x, dtype=np.float64), axis=axis)
    return span > FLAT * float(np.max(span, initial=0.0))


def whiteness_cutoff(
    x, fs: float, *, fc_grid=None, lags: int = LAGS, axis: int = 0, channels=None, **filter_options
) -> WhitenessAnalysis:
    """One cut-off for all channels of `x`: the minimum over `fc_grid` of the residual's squared
    autocorrelation at lags 1 … `lags` (module docstring).

    **Arguments:**
    - `x`: samples, time along `axis`, channels on the other axes. No NaN.
    - `fs`: sampling rate (Hz).
    - `fc_grid`: increasing candidate cut-offs (Hz); default every 0.25 Hz from 2 Hz to fs/4.
    - `lags`: `L`, the autocorrelation lags summed.
    - `channels`: a name per channel, in the C order of the channel axes (default their indices).
    - `filter_options`: the filter's, as for `butterworth_lowpass` (`order`, `pad`, ...).

    **Returns:** a `WhitenessAnalysis`.
    """
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, 0)
    flat = x.reshape(len(x), -1)
    if channels is None:
        names = tuple(str(list(i)) if i else "x" for i in np.ndindex(x.shape[1:]))
    else:
        names = tuple(map(str, channels))
    if len(names) != flat.shape[1]:
        raise FilterError(f"channels has {len(names)} names but x has {flat.shape[1]} channels: give one per channel.")
    if len(flat) < 4 * lags:
        raise FilterError(
            f"the whiteness test needs at least {4 * lags} samples, got {len(flat)}: give the cut-off in Hz."
        )
    if fc_grid is None:
        fc_grid = np.arange(2.0, fs / 4 + 1e-9, _GRID_STEP)
    fc_grid = np.asarray(fc_grid, dtype=np.float64)
    if fc_grid.ndim != 1 or fc_grid.size < 3 or np.any(np.diff(fc_grid) <= 0):
        raise FilterError("fc_grid must be a 1-D array of at least three increasing cut-offs (Hz).")
    used = varying(flat)
    if not used.any():
        raise FilterError("every coordinate is constant: there is nothing to choose a cut-off by; give it in Hz.")
    statistic = np.empty(fc_grid.size)
    for k, r in lowpass_residuals(flat[:, used], fs, fc_grid, who="whiteness_cutoff", **filter_options):
        r = r - r.mean(axis=1, keepdims=True)  # (cut-offs, T, C)
        power = np.maximum(np.sum(r**2, axis=1), np.finfo(float).tiny)
        rho = np.stack([np.sum(r[:, j:] * r[:, :-j], axis=1) for j in range(1, lags + 1)]) / power
        statistic[k : k + len(r)] = np.mean(np.sum(rho**2, axis=0), axis=-1)
    best = int(np.argmin(statistic))
    return WhitenessAnalysis(
        cutoff=float(fc_grid[best]),
        fc_grid=fc_grid,
        statistic=statistic,
        lags=int(lags),
        channels=names,
        excluded=tuple(c for c, u in zip(names, used, strict=True) if not u),
        at_edge="bottom" if best == 0 else "top" if best == fc_grid.size - 1 else None,
    )
