"""Zero-phase Butterworth filter: analytic response, zero lag, ends, SciPy as the oracle, JAX =
NumPy, the bank of residual analysis, bad input."""

import subprocess
import sys

import gaitjax  # noqa: F401  (float64 in JAX)
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gaitjax.signal.filter import (
    FilterError,
    butterworth_lowpass,
    butterworth_lowpass_jax,
    butterworth_sos,
    design_cutoff,
    lowpass_residuals,
    min_samples,
    residual_rms,
)
from gaitjax.signal.whiteness import whiteness_cutoff

FILTERS = [butterworth_lowpass, butterworth_lowpass_jax]


def zero_phase_response(f, fs, fc, corrected=True):
    """Analytic |H(f)|² of a 2nd-order bilinear Butterworth whose double pass is −3 dB at fc.

    Derived here, not taken from the module: |H|² = 1/(1 + (tan(πf/fs)/tan(πf_d/fs))⁴) for one
    pass; two passes give (1 + u⁴)⁻¹, and −3 dB at fc needs u(fc)⁴ = √2 − 1.
    """
    warp_d = np.tan(np.pi * fc / fs)
    if corrected:
        warp_d /= (np.sqrt(2) - 1) ** 0.25
    return 1 / (1 + (np.tan(np.pi * f / fs) / warp_d) ** 4)


@pytest.mark.parametrize("lowpass", FILTERS)
@pytest.mark.parametrize("fs, fc, corrected", [(100, 6, True), (100, 40, True), (1000, 6, True), (100, 6, False)])
def test_frequency_response_is_analytic_squared_butterworth(lowpass, fs, fc, corrected):
    # Impulse in the middle of zeros: the output is the zero-phase impulse response; its DFT
    # (it has decayed to nothing long before the ends) is the frequency response.
    n = 8001
    x = np.zeros(n)
    x[n // 2] = 1.0
    h = np.asarray(lowpass(x, fs, fc, corrected=corrected))
    response = np.fft.rfft(np.roll(h, -(n // 2)))
    f = np.fft.rfftfreq(n, 1 / fs)
    np.testing.assert_allclose(response.imag, 0, atol=1e-10)  # zero phase
    np.testing.assert_allclose(response.real, zero_phase_response(f, fs, fc, corrected), atol=1e-6)


@pytest.mark.parametrize("lowpass", FILTERS)
@pytest.mark.parametrize("f_sine", [3.0, 6.0, 12.0])
def test_sine_returns_with_analytic_gain_and_zero_lag(lowpass, f_sine):
    fs, fc = 100.0, 6.0
    t = np.arange(2000) / fs
    x = np.sin(2 * np.pi * f_sine * t + 0.4)
    y = np.asarray(lowpass(x, fs, fc))
    interior = slice(300, -300)
    gain = zero_phase_response(f_sine, fs, fc)
    np.testing.assert_allclose(y[interior], gain * x[interior], atol=1e-9)
    if f_sine == fc:
        assert gain == pytest.approx(1 / np.sqrt(2), rel=1e-12)  # −3 dB at the cut-off


def test_design_cutoff_is_winters_correction_at_low_frequency():
    # Winter: C = (2^(1/2) − 1)^(1/4) = 0.802 for two passes of a 2nd-order filter, f_d = fc/C.
    assert design_cutoff(1e6, 5.0) == pytest.approx(5.0 / 0.80225, rel=1e-5)
    # Four passes of a 2nd-order filter: C = (2^(1/4) − 1)^(1/4).
    assert design_cutoff(1e6, 5.0, passes=4) == pytest.approx(5.0 / (2**0.25 - 1) ** 0.25, rel=1e-9)


@pytest.mark.parametrize("lowpass", FILTERS)
def test_odd_padding_reproduces_a_line_to_the_ends(lowpass):
    # A zero-phase filter with unit DC gain maps a line to itself; odd reflection continues the
    # line, so nothing rings at the ends once the start-up transient (from starting the
    # recursion in the steady state of a constant) has died out within the extension.
    # Without the extension the ends are visibly wrong.
    fs, fc = 100.0, 4.0
    x = 0.3 + 2.0 * np.arange(200) / fs
    np.testing.assert_allclose(np.asarray(lowpass(x, fs, fc)), x, atol=1e-6)
    np.testing.assert_allclose(np.asarray(lowpass(x, fs, fc, padlen=150)), x, atol=1e-12)
    unpadded = np.asarray(lowpass(x, fs, fc, pad=None))
    assert np.abs(unpadded - x).max() > 1e-3


@pytest.mark.parametrize("lowpass", FILTERS)
def test_curvature_ends_reproduce_a_parabola_to_the_ends(lowpass):
    # The odd reflection continues value and slope but reverses the curvature: a parabola comes
    # back bent at both ends. With the parabola added to the extension at the filtered output's
    # own end curvature, a parabola maps to itself, up to the start-up transient that a long
    # extension lets die out.
    fs, fc = 100.0, 4.0
    t = np.arange(200) / fs
    x = 0.3 + 2.0 * t - 1.5 * t**2
    assert np.abs(np.asarray(lowpass(x, fs, fc)) - x).max() > 5e-4
    np.testing.assert_allclose(np.asarray(lowpass(x, fs, fc, pad="curvature")), x, atol=1e-6)
    np.testing.assert_allclose(np.asarray(lowpass(x, fs, fc, pad="curvature", padlen=150)), x, atol=1e-12)


def test_curvature_ends_halve_the_end_accelerations_error_of_a_sine():
    # A sine well inside the pass band: its analytic second derivative against the filtered
    # signal's (central differences) over the first and last 15 samples; the interior is the
    # same filter whatever the ends.
    fs = 100.0
    t = np.arange(200) / fs
    w = 2 * np.pi * 1.3
    x = np.sin(w * t + 0.4)

    def acceleration_error(pad):
        y = butterworth_lowpass(x, fs, 6.0, pad=pad)
        error = np.abs(np.gradient(np.gradient(y, 1 / fs), 1 / fs) + w**2 * x)
        return error[2:15].max(), error[-15:-2].max(), error[60:140].max()

    odd, curvature = acceleration_error("odd"), acceleration_error("curvature")
    assert curvature[0] < 0.6 * odd[0] and curvature[1] < 0.6 * odd[1]
    assert curvature[2] == pytest.approx(odd[2], rel=1e-6)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 8])
def test_design_is_scipys_butterworth(order):
    # The same transfer function as scipy.signal.butter (an independent implementation): the
    # sections may be ordered or paired differently, so compare the frequency responses.
    scipy_signal = pytest.importorskip("scipy.signal")
    w = np.linspace(0, np.pi, 200)
    mine = scipy_signal.sosfreqz(butterworth_sos(order, 7.3, 100.0), w)[1]
    ref = scipy_signal.sosfreqz(scipy_signal.butter(order, 7.3, fs=100.0, output="sos"), w)[1]
    np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-13)


@pytest.mark.parametrize("pad", ["odd", "even", "constant", None])
@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("padlen", [None, 10])
def test_numpy_filter_is_scipys_sosfiltfilt(pad, order, padlen):
    scipy_signal = pytest.importorskip("scipy.signal")
    x = np.random.default_rng(3).normal(size=(151, 4, 3)).cumsum(axis=0)
    fs, fc = 60.0, 6.0
    fd = design_cutoff(fs, fc, order=order)
    n_pad = 0 if pad is None else padlen if padlen is not None else min(int(np.ceil(3 * fs / fd)), 150)
    sos = scipy_signal.butter(order, fd, fs=fs, output="sos")
    expected = scipy_signal.sosfiltfilt(sos, x, axis=0, padtype=pad, padlen=n_pad)
    got = butterworth_lowpass(x, fs, fc, order=order, pad=pad, padlen=padlen)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13 * np.abs(x).max())


@pytest.mark.parametrize("pad", ["odd", "curvature", "constant"])
def test_residual_bank_is_the_filter_at_each_cutoff(pad):
    # One pass over time for all cut-offs, each with its own extension length (long at low
    # cut-offs, capped by the trial), gives each cut-off's own filter.
    x = np.random.default_rng(4).normal(size=(120, 2, 3)).cumsum(axis=0)
    cutoffs = np.array([0.3, 1.0, 2.5, 6.0, 20.0])
    got = residual_rms(x, 100.0, cutoffs, pad=pad)
    expected = [np.sqrt(np.mean((x - butterworth_lowpass(x, 100.0, fc, pad=pad)) ** 2, axis=0)) for fc in cutoffs]
    np.testing.assert_allclose(got, np.stack(expected), rtol=1e-12, atol=1e-14)


def test_residuals_in_banks_are_scipys_filter_at_each_cutoff_and_give_the_whiteness_statistic():
    # Long enough, with enough channels, that the cut-offs run in several banks.
    scipy_signal = pytest.importorskip("scipy.signal")
    fs, x = 100.0, np.random.default_rng(5).normal(size=(900, 200)).cumsum(axis=0)
    cutoffs = np.array([1.5, 4.0, 6.0, 9.0, 15.0])
    banks, residuals = 0, []
    for k, r in lowpass_residuals(x, fs, cutoffs):
        assert k == len(residuals)
        banks += 1
        residuals.extend(r)
    assert banks > 1 and len(residuals) == len(cutoffs)
    for fc, r in zip(cutoffs, residuals, strict=True):
        fd = design_cutoff(fs, fc)
        sos = scipy_signal.butter(2, fd, fs=fs, output="sos")
        expected = x - scipy_signal.sosfiltfilt(
            sos, x, axis=0, padtype="odd", padlen=min(int(np.ceil(3 * fs / fd)), 899)
        )
        np.testing.assert_allclose(r, expected, rtol=0, atol=1e-12 * np.abs(x).max())
    # The whiteness statistic written out from SciPy's residuals, lag by lag (Σ_j ρ_j², mean over channels).
    statistic = []
    for r in residuals:
        r = r - r.mean(axis=0)
        rho = [np.sum(r[j:] * r[:-j], axis=0) / np.sum(r**2, axis=0) for j in range(1, 11)]
        statistic.append(np.mean(np.sum(np.square(rho), axis=0)))
    np.testing.assert_allclose(whiteness_cutoff(x, fs, fc_grid=cutoffs, lags=10).statistic, statistic, rtol=1e-9)


def test_importing_gaitjax_does_not_import_scipy_signal():
    # SciPy's signal package takes ~1 s to import, longer than filtering a trial: a run of the
    # CLI should not pay for it.
    code = "import sys, gaitjax.cli, gaitjax.pipeline, gaitjax.report; print('scipy.signal' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("pad", ["odd", "curvature", "even", "constant", None])
@pytest.mark.parametrize("order", [2, 3])
def test_jax_matches_numpy_on_multichannel_arrays(pad, order):
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3, 150, 2))
    options = dict(order=order, axis=1, pad=pad, padlen=20)
    expected = butterworth_lowpass(x, 120.0, 9.0, **options)
    got = jax.jit(lambda v: butterworth_lowpass_jax(v, 120.0, 9.0, **options))(x)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("pad", ["odd", "curvature"])
def test_jax_derivatives_are_the_linear_filter_and_its_adjoint(pad):
    # The filter is linear in x (the curvature ends too: their parabola is linear in x): its JVP
    # along v is the (NumPy) filter of v, and its VJP is the adjoint, <vjp(w), v> = <w, filter(v)>.
    rng = np.random.default_rng(2)
    x, v, w = rng.normal(size=(3, 120, 2))
    fn = lambda a: butterworth_lowpass_jax(a, 100.0, 6.0, pad=pad)  # noqa: E731
    _, tangent = jax.jvp(fn, (jnp.asarray(x),), (jnp.asarray(v),))
    np.testing.assert_allclose(tangent, butterworth_lowpass(v, 100.0, 6.0, pad=pad), atol=1e-12)
    (cotangent,) = jax.vjp(fn, jnp.asarray(x))[1](jnp.asarray(w))
    adjoint = np.vdot(w, butterworth_lowpass(v, 100.0, 6.0, pad=pad))
    assert np.vdot(cotangent, v) == pytest.approx(adjoint, rel=1e-12)


@pytest.mark.parametrize("lowpass", FILTERS)
@pytest.mark.parametrize("fc", [50.0, 80.0, 0.0, -1.0])
def test_cutoff_outside_zero_to_nyquist_is_refused(lowpass, fc):
    with pytest.raises(FilterError, match="Nyquist frequency fs/2 = 50.0 Hz"):
        lowpass(np.zeros(100), 100.0, fc)


@pytest.mark.parametrize("lowpass", FILTERS)
def test_too_short_a_trial_states_the_minimum(lowpass):
    assert min_samples(2) == 10
    with pytest.raises(FilterError, match="at least 10 samples along axis 0.*got 9"):
        lowpass(np.zeros((9, 3)), 100.0, 6.0)
    with pytest.raises(FilterError, match="at least 31 samples.*padlen 30.*got 20"):
        lowpass(np.zeros(20), 100.0, 6.0, padlen=30)
    assert np.asarray(lowpass(np.ones(10), 100.0, 6.0)) == pytest.approx(np.ones(10))


def test_nan_input_names_the_channel():
    x = np.zeros((50, 2, 3))
    x[10:14, 1, 2] = np.nan
    with pytest.raises(FilterError, match=r"channel \(1, 2\).*4 non-finite samples.*index 10"):
        butterworth_lowpass(x, 100.0, 6.0)
    x[:, 0, 1] = np.nan
    with pytest.raises(FilterError, match=r"channel \(0, 1\).*entirely NaN.*2 channel"):
        butterworth_lowpass(x, 100.0, 6.0)


def test_jax_refuses_float32():
    with pytest.raises(FilterError, match="float64"):
        butterworth_lowpass_jax(jnp.zeros(50, dtype=jnp.float32), 100.0, 6.0)
