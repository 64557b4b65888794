"""Resampling between camera and force-plate rates by cubic spline.

The not-a-knot cubic spline through the source samples is evaluated at the new times. Going
up in rate (markers to the force-plate clock) this interpolates; going down it only picks
values (the samples themselves where the new times land on them), so low-pass the signal
below the new Nyquist frequency first (`butterworth_lowpass`) or its higher frequencies alias.
"""

import numpy as np

from .spline import evaluate, not_a_knot

_ON_KNOT = 1e-9  # a time within this fraction of a source interval of a sample is that sample


class ResampleError(ValueError):
    """Raised when a signal cannot be resampled as asked."""


def resample(t_src, x, t_dst, *, axis: int = 0) -> np.ndarray:
    """Values of `x`, sampled at `t_src`, at the times `t_dst`, by not-a-knot cubic spline.

    **Arguments:**
    - `t_src`: source sample times `(N,)` (s), increasing.
    - `x`: samples, `N` along `axis`, any channels on the other axes. No NaN (fill gaps first).
    - `t_dst`: times to evaluate at `(K,)` (s), within `[t_src[0], t_src[-1]]`.
    - `axis`: the time axis of `x`.

    **Returns:** float64 array like `x` with `K` samples along `axis`.
    """
    t_src = np.asarray(t_src, dtype=np.float64)
    t_dst = np.asarray(t_dst, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if t_src.ndim != 1 or t_src.size < 2 or np.any(np.diff(t_src) <= 0):
        raise ResampleError("t_src must be a 1-D array of at least 2 increasing times.")
    if x.ndim == 0 or x.shape[axis] != t_src.size:
        raise ResampleError(
            f"x has {x.shape[axis] if x.ndim else 0} samples along axis {axis} but t_src has {t_src.size} times."
        )
    if not np.all(np.isfinite(x)):
        raise ResampleError("x contains NaN or inf: fill gaps first (gaitjax.signal.fill_gaps).")
    if t_dst.ndim != 1 or not np.all(np.isfinite(t_dst)):
        raise ResampleError("t_dst must be a 1-D array of finite times.")
    # A tolerance of a millionth of a source interval absorbs rounding in t = k / fs.
    tol = 1e-6 * np.min(np.diff(t_src))
    if t_dst.size and (t_dst.min() < t_src[0] - tol or t_dst.max() > t_src[-1] + tol):
        raise ResampleError(
            f"t_dst spans {t_dst.min():.6g}–{t_dst.max():.6g} s, outside the source samples' "
            f"{t_src[0]:.6g}–{t_src[-1]:.6g} s; a spline would extrapolate. Check that both "
            "clocks share an origin and a unit (s), and trim t_dst to the source span."
        )
    moved = np.moveaxis(x, axis, 0)
    # At its knots the spline is the samples: a clock that lands on source samples (plates at an
    # integer multiple of the camera rate) takes them, without solving for the spline.
    nearest = np.clip(np.searchsorted(t_src, t_dst), 1, t_src.size - 1)
    nearest -= t_dst - t_src[nearest - 1] < t_src[nearest] - t_dst
    if np.all(np.abs(t_src[nearest] - t_dst) <= _ON_KNOT * np.min(np.diff(t_src))):
        return np.moveaxis(moved[nearest], 0, axis)
    values = evaluate(t_src, not_a_knot(t_src, moved), np.clip(t_dst, t_src[0], t_src[-1]))
    return np.moveaxis(values, 0, axis)
