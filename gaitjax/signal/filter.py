"""Zero-phase low-pass Butterworth filtering (Winter 2009, §3.4).

A Butterworth filter run forward and then backward over a trial has zero phase lag, but the
signal passes through it twice, so the double pass attenuates more than one pass does: at the
design cut-off its gain is 1/2 (−6 dB) instead of 1/√2 (−3 dB). Winter's correction raises the
design cut-off so that the *double pass* is −3 dB at the requested cut-off `fc`.

**Winter's correction.** A digital Butterworth filter of order `N` designed by the bilinear
transform at cut-off `f_d` has

    |H(f)|² = 1 / (1 + (tan(π f / f_s) / tan(π f_d / f_s))^(2N)).

Running it `n` times multiplies the magnitude `n` times, so the gain is
`(1 + u^(2N))^(−n/2)` with `u = tan(π f / f_s) / tan(π f_d / f_s)`. Setting the gain at `fc`
to 1/√2 gives `u(fc)^(2N) = 2^(1/n) − 1`, that is

    tan(π f_d / f_s) = tan(π fc / f_s) / C,    C = (2^(1/n) − 1)^(1/(2N)).

For Winter's case (second order, forward and backward: N = 2, n = 2) `C = 0.8022`, the familiar
`f_d ≈ fc / 0.802 = 1.247 fc` when `fc ≪ f_s`. The correction is applied, as Winter does, to the
pre-warped frequency `tan(π f / f_s)`, which makes the double pass exactly −3 dB at `fc` at any
sampling rate and keeps `f_d` below Nyquist for every `fc` below Nyquist. The double pass is
then a zero-phase filter with real frequency response `|H(f)|²`.

**Ends of a trial.** Before filtering, the trial is extended at both ends (by default with an
odd reflection about the end sample, which continues the value and slope), the recursion is
started in the steady state of the first (last) extended sample, and the extension is cut off
again — the scheme of `scipy.signal.sosfiltfilt`. The odd reflection reverses the curvature:
the filtered second derivative is pulled toward zero over about a period of the cut-off at each
end. ``pad="curvature"`` adds to the odd extension the parabola ``2 c k²`` (``k`` samples beyond
the end) whose ``c`` is half the *filtered* signal's second difference at that end: the filter is
linear, so the output's end curvatures are affine in the two ``c``, and three odd runs (the
trial's, and a zero channel's bent at either end) give the fixed point exactly. It continues
value, slope and curvature (a parabola passes unchanged, to the start-up transient), and its
``c`` is as smooth as the filter makes the signal: no window to choose. Both ends of each
channel are solved together.

The filter is computed here in NumPy (`butterworth_lowpass`, and `residual_rms` for a bank of
cut-offs at once) and in JAX (`butterworth_lowpass_jax`, jit-able, differentiable in `x`).
SciPy's signal package is not imported: it costs more than a second at start-up, longer than a
whole trial takes to filter.

**Design.** `butterworth_sos` gives the bilinear-transform Butterworth filter of order `N` as
second-order sections ``[b₀, b₁, b₂, 1, a₁, a₂]``: with ``K = tan(π f_d / f_s)``, the analog
pole pair ``s² + s/Q_k + 1``, ``1/Q_k = 2 sin((2k+1)π / 2N)``, maps to

    b = K² (1, 2, 1) / d,   a = (1, 2(K² − 1), 1 − K/Q_k + K²) / d,   d = 1 + K/Q_k + K²,

and an odd order adds the first-order section ``b = K (1, 1) / (1 + K)``,
``a = (1, (K − 1)/(1 + K))``. Every section has unit gain at DC.
"""

import functools
import math
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

Pad = Literal["odd", "curvature", "even", "constant"] | None

_PASSES = 2  # forward and backward
_BANK_ELEMENTS = 1 << 19  # samples × channels × cut-offs per pass of a bank: cache-sized blocks
_BLOCK = 32  # samples per block of `_section`


class FilterError(ValueError):
    """Raised when a signal cannot be filtered as asked (bad cut-off, too short, NaN)."""


def design_cutoff(fs: float, fc: float, *, order: int = 2, passes: int = _PASSES) -> float:
    """Design cut-off of one pass so that `passes` passes are −3 dB at `fc` (Winter's correction).

    **Arguments:**
    - `fs`: sampling rate (Hz).
    - `fc`: wanted cut-off of the whole multi-pass filter (Hz), `0 < fc < fs / 2`.
    - `order`: order of the Butterworth filter run in each pass.
    - `passes`: number of passes (2 for forward and backward).

    **Returns:** the cut-off (Hz) to design the single-pass filter at; see the module docstring.
    """
    _check_cutoff(fs, fc)
    c = (2.0 ** (1.0 / passes) - 1.0) ** (1.0 / (2 * order))
    return fs / math.pi * math.atan(math.tan(math.pi * fc / fs) / c)


def min_samples(order: int = 2) -> int:
    """Fewest samples `butterworth_lowpass` accepts for a filter of this order.

    It is one more than SciPy's default extension for the filter (three times its number of
    taps), below which the start-up transient is not separated from the trial.
    """
    return 3 * (2 * _n_sections(order) + 1) + 1


def butterworth_lowpass(
    x,
    fs: float,
    fc: float,
    *,
    order: int = 2,
    axis: int = 0,
    corrected: bool = True,
    pad: Pad = "odd",
    padlen: int | None = None,
) -> np.ndarray:
    """Zero-phase (forward–backward) low-pass Butterworth filter.

    **Arguments:**
    - `x`: samples, time along `axis`, any number of channels on the other axes. No NaN.
    - `fs`: sampling rate (Hz).
    - `fc`: cut-off (Hz) of the zero-phase filter, `0 < fc < fs / 2`.
    - `order`: order of the Butterworth filter run in each direction (2 as in Winter).
    - `axis`: the time axis.
    - `corrected`: apply Winter's double-pass correction, so the zero-phase filter is −3 dB at
      `fc`. If `False`, the single pass is designed at `fc` and the double pass is −6 dB there.
    - `pad`: how the trial is extended at each end: `"odd"` (odd reflection about the end
      sample), `"curvature"` (the odd reflection continuing the filtered signal's curvature
      too: module docstring), `"even"` (mirror), `"constant"` (repeat the end sample) or `None`
      (no extension).
    - `padlen`: samples added at each end; by default three periods of the design cut-off,
      `ceil(3 fs / f_d)` (13 time constants of the second-order filter, so the start-up
      transient has died out before the trial begins), capped at the trial length minus one.

    **Returns:** the filtered array, same shape as `x`, float64.
    """
    x = np.asarray(x, dtype=np.float64)
    sos, padlen = _plan(x.shape, axis, fs, fc, order, corrected, pad, padlen)
    _check_finite(x, axis, "butterworth_lowpass")
    moved = np.moveaxis(x, axis, 0)
    y = _zero_phase(moved.reshape(len(moved), -1), sos[None], np.array([padlen]), pad)[0]
    return np.moveaxis(y.reshape(moved.shape), 0, axis)


def residual_rms(
    x,
    fs: float,
    cutoffs,
    *,
    order: int = 2,
    axis: int = 0,
    corrected: bool = True,
    pad: Pad = "odd",
    padlen: int | None = None,
) -> np.ndarray:
    """RMS over time of ``x − butterworth_lowpass(x, fs, fc)`` for every `fc` in `cutoffs`.

    The residual curve of Winter's residual analysis (`gaitjax.signal.residual_analysis`): the
    same filter as `butterworth_lowpass` (same arguments), run for all cut-offs in one pass over
    time. **Returns:** `(len(cutoffs), *channels)`, the channels being the non-time axes of `x`.
    """
    x = np.asarray(x, dtype=np.float64)
    cutoffs = np.asarray(cutoffs, dtype=np.float64).reshape(-1)
    moved = np.moveaxis(x, axis, 0)
    flat = moved.reshape(len(moved), -1)
    out = np.empty((len(cutoffs), flat.shape[1]))
    options = dict(order=order, corrected=corrected, pad=pad, padlen=padlen)
    for start, r in lowpass_residuals(flat, fs, cutoffs, who="residual_rms", **options):
        out[start : start + len(r)] = np.sqrt(np.mean(r**2, axis=1))
    return out.reshape((len(cutoffs),) + moved.shape[1:])


def lowpass_residuals(
    x,
    fs: float,
    cutoffs,
    *,
    order: int = 2,
    corrected: bool = True,
    pad: Pad = "odd",
    padlen: int | None = None,
    who: str = "lowpass_residuals",
):
    """``x − butterworth_lowpass(x, fs, fc)`` of `x` `(T, C)` (time first) for every `fc` in
    `cutoffs`, run as banks of filters in one pass over time each, a bank of bounded size at a
    time: yields ``(k, r)``, `r` `(n, T, C)` the residuals of ``cutoffs[k : k + n]``. Same
    arguments as `butterworth_lowpass`; `who` names the caller in errors."""
    x = np.asarray(x, dtype=np.float64)
    cutoffs = np.asarray(cutoffs, dtype=np.float64).reshape(-1)
    plans = [_plan(x.shape, 0, fs, float(fc), order, corrected, pad, padlen) for fc in cutoffs]
    _check_finite(x, 0, who)
    sos = np.stack([p[0] for p in plans])
    padlens = np.array([p[1] for p in plans])
    # Cut-offs in banks of bounded size: the forward pass of a bank is kept for the backward one.
    size = max(1, _BANK_ELEMENTS // ((len(x) + 2 * int(padlens.max())) * x.shape[1]))
    for k in range(0, len(cutoffs), size):
        yield k, x - _zero_phase(x, sos[k : k + size], padlens[k : k + size], pad)


def butterworth_sos(order: int, fd: float, fs: float) -> np.ndarray:
    """Digital low-pass Butterworth filter of `order`, cut-off `fd` (Hz) at rate `fs`, by the
    bilinear transform, as second-order sections `(⌈order/2⌉, 6)` (module docstring)."""
    K = math.tan(math.pi * fd / fs)
    sections = []
    for k in range(order // 2):
        inv_q = 2 * math.sin((2 * k + 1) * math.pi / (2 * order))
        d = 1 + K * inv_q + K * K
        b0 = K * K / d
        sections.append([b0, 2 * b0, b0, 1.0, 2 * (K * K - 1) / d, (1 - K * inv_q + K * K) / d])
    if order % 2:
        sections.append([K / (1 + K), K / (1 + K), 0.0, 1.0, (K - 1) / (1 + K), 0.0])
    return np.array(sections)


def steady_state(sos: np.ndarray) -> np.ndarray:
    """State `(n_sections, 2)` of the cascade (transposed direct form II) in steady state for a
    unit input; every section has unit DC gain, so each one's input and output are 1."""
    b, a = sos[:, :3], sos[:, 4:]
    z1 = b[:, 2] - a[:, 1]
    return np.stack([b[:, 1] - a[:, 0] + z1, z1], axis=1)


def butterworth_lowpass_jax(
    x,
    fs: float,
    fc: float,
    *,
    order: int = 2,
    axis: int = 0,
    corrected: bool = True,
    pad: Pad = "odd",
    padlen: int | None = None,
) -> jax.Array:
    """Zero-phase low-pass Butterworth filter in JAX: `butterworth_lowpass` as a pure function.

    Same arguments and result as `butterworth_lowpass`. `fs`, `fc`, `order`, `pad` and `padlen`
    are static (Python numbers, they shape the filter); `x` may be traced, and the function can
    be jitted and differentiated with respect to `x`. The recursion is a `lax.scan` over time in
    transposed direct form II, section by section, as `scipy.signal.sosfilt` computes it.

    Unlike the NumPy version, this one cannot check the values of a traced `x`: NaN in `x`
    propagates to the output instead of raising.
    """
    x = jnp.asarray(x)
    if x.dtype != jnp.float64:
        raise FilterError(
            f"butterworth_lowpass_jax needs float64 input, got {x.dtype}: import gaitjax "
            "(it enables jax_enable_x64) and keep x64 on."
        )
    sos, padlen = _plan(x.shape, axis, fs, fc, order, corrected, pad, padlen)
    zi = steady_state(sos)
    y = _filtfilt(jnp.moveaxis(x, axis, 0), _static(sos), _static(zi), pad, padlen)
    return jnp.moveaxis(y, 0, axis)


def _n_sections(order: int) -> int:
    return (order + 1) // 2


def _check_cutoff(fs: float, fc: float) -> None:
    if not fs > 0:
        raise FilterError(f"sampling rate fs must be positive, got {fs}.")
    nyquist = fs / 2
    if not 0 < fc < nyquist:
        raise FilterError(
            f"cut-off fc = {fc} Hz must lie strictly between 0 and the Nyquist frequency "
            f"fs/2 = {nyquist} Hz; choose a lower cut-off or sample faster."
        )


def _plan(shape, axis, fs, fc, order, corrected, pad, padlen):
    """Check the static arguments; return the SOS coefficients and the extension length."""
    if not (isinstance(order, int) and order >= 1):
        raise FilterError(f"order must be a positive integer, got {order!r}.")
    if pad not in ("odd", "curvature", "even", "constant", None):
        raise FilterError(f"pad must be 'odd', 'curvature', 'even', 'constant' or None, got {pad!r}.")
    if not -len(shape) <= axis < len(shape):
        raise FilterError(f"axis {axis} is out of range for an array of shape {shape}.")
    _check_cutoff(fs, fc)
    fd = design_cutoff(fs, fc, order=order) if corrected else fc
    n = shape[axis]
    needed = min_samples(order)  # ≥ 10: the curvature ends' three end samples included
    if padlen is not None and pad is not None:
        needed = max(needed, padlen + 1)
    if n < needed:
        raise FilterError(
            f"the filter needs at least {needed} samples along axis {axis} (order {order}"
            f"{'' if padlen is None else f', padlen {padlen}'}), got {n}: use a longer trial"
            f"{'' if padlen is None else ' or a shorter padlen'}."
        )
    if pad is None:
        padlen = 0
    elif padlen is None:
        padlen = min(math.ceil(3 * fs / fd), n - 1)
    return butterworth_sos(order, fd, fs), padlen


def _check_finite(x: np.ndarray, axis: int, who: str) -> None:
    bad = ~np.isfinite(x)
    if not bad.any():
        return
    per_channel = np.moveaxis(bad, axis, -1)
    channel = np.argwhere(per_channel.any(axis=-1))[0]
    samples = np.flatnonzero(per_channel[tuple(channel)])
    where = (
        "is entirely NaN/inf"
        if samples.size == x.shape[axis]
        else f"has {samples.size} non-finite samples, the first at index {samples[0]}"
    )
    n_channels = int(per_channel.any(axis=-1).sum())
    raise FilterError(
        f"{who}: channel {tuple(int(i) for i in channel)} (index over the non-time axes) {where}"
        f"; {n_channels} channel(s) affected in all. Fill short gaps first "
        "(gaitjax.signal.fill_gaps) and drop channels with no data."
    )


def _zero_phase(x: np.ndarray, sos: np.ndarray, padlens: np.ndarray, pad: Pad, bend=(0.0, 0.0)) -> np.ndarray:
    """Forward–backward runs of a bank of cascades over axis 0 of `x` `(T, C)`: `sos`
    `(F, n_sections, 6)` and extension lengths `padlens` `(F,)`, one per filter; `(F, T, C)`.

    All filters step through one common time axis, extended by the longest extension ``P`` at
    each end. A filter with a shorter extension ``p`` sees its first (last) extended sample held
    constant beyond ``p`` and starts from the steady state there: a filter in steady state stays
    in it, so each one computes exactly its own extension's run. `bend`: the ``c`` of the odd
    extension's parabola ``2 c k²`` at the start and at the end (`_curvature_continued`)."""
    if pad == "curvature":
        return _curvature_continued(x, sos, padlens)
    T, C = x.shape
    F = len(sos)
    P = int(padlens.max())
    L = T + 2 * P
    j = np.arange(L) - P  # the sample of x at each step
    p = padlens[:, None]
    if pad == "constant":
        source = np.broadcast_to(np.clip(j, 0, T - 1), (F, L))
    else:  # reflected about the end sample, held beyond the filter's own extension
        source = np.where(j < 0, np.minimum(-j, p), np.where(j >= T, T - 1 - np.minimum(j - (T - 1), p), j))
    odd = (pad == "odd") & ((j < 0) | (j >= T))
    anchor = np.where(j < 0, 0, T - 1)
    extended = x[source.T]  # (L, F, C)
    extended[odd] = 2 * x[anchor[odd]][:, None] - extended[odd]
    if pad == "odd" and any(bend):
        beyond = np.abs(source - anchor[None]).T  # (L, F): k, held beyond the filter's own extension
        c = np.where(j < 0, bend[0], np.where(j >= T, bend[1], 0.0))[:, None]
        extended += (2.0 * c * beyond**2)[:, :, None]
    forward = _cascade(sos, extended)
    # Backward, from the end of each filter's own extension (held beyond it).
    last = P + T - 1 + padlens  # (F,)
    rows = np.minimum(np.arange(L)[::-1, None], last[None])  # (L, F): backward step → forward row
    backward = _cascade(sos, forward[rows, np.arange(F)])
    return backward[::-1][P : P + T].transpose(1, 0, 2)


def _curvature_combined(flat, start, end):
    """``flat + c₀ start + c₁ end`` (time on axis 0, NumPy or JAX arrays): `flat` the odd run,
    `start` and `end` the responses to a unit parabola at each end; ``c = (I − B)⁻¹ a``, with
    ``a`` the odd run's end curvatures (half the second difference at the first and the last
    sample) and ``B`` the responses' (module docstring)."""

    def curvatures(y):
        return (y[0] - 2 * y[1] + y[2]) / 2, (y[-1] - 2 * y[-2] + y[-3]) / 2

    a0, a1 = curvatures(flat)
    (b00, b10), (b01, b11) = curvatures(start), curvatures(end)
    det = (1 - b00) * (1 - b11) - b01 * b10
    c0 = ((1 - b11) * a0 + b01 * a1) / det
    c1 = (b10 * a0 + (1 - b00) * a1) / det
    return flat + c0 * start + c1 * end


def _curvature_continued(x: np.ndarray, sos: np.ndarray, padlens: np.ndarray) -> np.ndarray:
    """`_zero_phase` with ``pad="curvature"``: the odd run and the responses to a unit parabola
    at each end (the filter is linear: the odd runs of a zero channel bent at one end), combined
    by `_curvature_combined`."""
    zero = np.zeros((len(x), 1))
    flat = _zero_phase(x, sos, padlens, "odd")
    start = _zero_phase(zero, sos, padlens, "odd", bend=(1.0, 0.0))
    end = _zero_phase(zero, sos, padlens, "odd", bend=(0.0, 1.0))
    runs = (r.swapaxes(0, 1) for r in (flat, start, end))  # time first
    return _curvature_combined(*runs).swapaxes(0, 1)


def _cascade(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Run each filter's cascade over axis 0 of `x` `(L, F, C)`, section after section, each
    starting in the steady state of its first input sample: `sos` `(F, n_sections, 6)`."""
    for s in range(sos.shape[1]):
        x = _section(sos[:, s], x)
    return x


def _section(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One second-order section per filter, `sos` `(F, 6)`, over `x` `(L, F, C)`, in blocks of
    `_BLOCK` samples.

    In transposed direct form II the state ``z = (z₀, z₁)`` evolves as ``z ← A z + g v`` with
    ``A = [[−a₁, 1], [−a₂, 0]]``, ``g = (b₁ − a₁ b₀, b₂ − a₂ b₀)``, and ``y = z₀ + b₀ v``. Over a
    block of ``n`` samples that is linear in the block's input and its starting state:
    ``y = O z + H v`` (``O`` rows ``e₀ᵀ Aᵏ``, ``H`` lower triangular Toeplitz of the impulse
    response) and ``z ← Aⁿ z + R v`` (``R`` columns ``A^(n−1−j) g``) — a few matrix products per
    block instead of a Python step per sample."""
    L, F, C = x.shape
    n = min(_BLOCK, L)
    b0, b1, b2, _, a1, a2 = sos.T
    A = np.zeros((F, 2, 2))
    A[:, 0, 0], A[:, 0, 1], A[:, 1, 0] = -a1, 1.0, -a2
    g = np.stack([b1 - a1 * b0, b2 - a2 * b0], axis=1)  # (F, 2)
    powers = [np.broadcast_to(np.eye(2), (F, 2, 2))]  # Aᵏ, k = 0 … n
    for _ in range(n):
        powers.append(A @ powers[-1])
    observe = np.stack([p[:, 0, :] for p in powers[:n]], axis=1)  # (F, n, 2): e₀ᵀ Aᵏ
    impulse = np.concatenate([b0[:, None], np.einsum("fki,fi->fk", observe[:, : n - 1], g)], axis=1)  # (F, n)
    lag = np.arange(n)[:, None] - np.arange(n)[None]
    toeplitz = np.where(lag >= 0, impulse[:, np.clip(lag, 0, None)], 0.0)  # (F, n, n)
    reach = np.stack([np.einsum("fij,fj->fi", powers[n - 1 - j], g) for j in range(n)], axis=2)  # (F, 2, n)
    z = steady_state(sos)[..., None] * x[0][:, None, :]  # (F, 2, C)
    v = x.transpose(1, 0, 2)  # (F, L, C)
    y = np.empty_like(v)
    for start in range(0, L, n):
        block = v[:, start : start + n]
        m = block.shape[1]
        y[:, start : start + m] = observe[:, :m] @ z + toeplitz[:, :m, :m] @ block
        if start + n < L:
            z = powers[n] @ z + reach @ block
    return y.transpose(1, 0, 2)


def _static(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    """Coefficients as nested tuples: hashable, so they can be static arguments of `jit`."""
    return tuple(tuple(float(v) for v in row) for row in a)


@functools.partial(jax.jit, static_argnames=("sos", "zi", "pad", "padlen"))
def _filtfilt(x: jax.Array, sos, zi, pad: Pad, padlen: int) -> jax.Array:
    """Forward–backward run of the cascade `sos` over axis 0 of `x`, as `sosfiltfilt` does
    (``pad="curvature"``: three odd runs, `_curvature_combined`)."""
    sos, zi = np.array(sos), np.array(zi)

    def run(x, bend=(0.0, 0.0)):
        y = _sosfilt_scan(sos, zi, _extend(x, "odd" if pad == "curvature" else pad, padlen, bend))
        y = _sosfilt_scan(sos, zi, y[::-1])[::-1]
        return y[padlen : y.shape[0] - padlen]

    if pad != "curvature":
        return run(x)
    zero = jnp.zeros((x.shape[0],) + (1,) * (x.ndim - 1), x.dtype)  # the filter is linear
    return _curvature_combined(run(x), run(zero, (1.0, 0.0)), run(zero, (0.0, 1.0)))


def _extend(x: jax.Array, pad: Pad, padlen: int, bend=(0.0, 0.0)) -> jax.Array:
    """Extend `x` along axis 0 by `padlen` samples at each end, as `scipy.signal` does; the odd
    extension plus ``2 c k²`` with `bend` the ``c`` at the start and at the end."""
    if not padlen:
        return x
    first, last = x[:1], x[-1:]
    if pad == "constant":
        left = jnp.repeat(first, padlen, axis=0)
        right = jnp.repeat(last, padlen, axis=0)
    else:
        left = x[padlen:0:-1]
        right = x[-2 : -padlen - 2 : -1]
        if pad == "odd":
            k = jnp.arange(1, padlen + 1, dtype=x.dtype).reshape((-1,) + (1,) * (x.ndim - 1))
            left = 2 * first - left + 2 * bend[0] * k[::-1] ** 2
            right = 2 * last - right + 2 * bend[1] * k**2
    return jnp.concatenate([left, x, right], axis=0)


def _sosfilt_scan(sos: np.ndarray, zi: np.ndarray, x: jax.Array) -> jax.Array:
    """Run the cascade `sos` over axis 0 of `x`, starting in the steady state for `x[0]`."""
    b = jnp.asarray(sos[:, :3])
    a = jnp.asarray(sos[:, 4:])
    z0 = jnp.asarray(zi).reshape(zi.shape + (1,) * (x.ndim - 1)) * x[0]

    def step(z, xn):
        zs = []
        for s in range(sos.shape[0]):
            y = b[s, 0] * xn + z[s, 0]
            zs.append(jnp.stack([b[s, 1] * xn - a[s, 0] * y + z[s, 1], b[s, 2] * xn - a[s, 1] * y]))
            xn = y
        return jnp.stack(zs), xn

    _, y = lax.scan(step, z0, x)
    return y
