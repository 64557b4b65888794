"""Resampling between camera and force-plate rates by cubic spline."""

import numpy as np
import pytest

from gaitjax.signal.resample import ResampleError, resample

T_CAMERA = np.arange(61) / 100.0  # 0–0.6 s at 100 Hz
T_PLATE = np.arange(601) / 1000.0  # the same span at 1000 Hz


def test_a_cubic_is_resampled_exactly():
    x = np.stack([2.0 - T_CAMERA + 3 * T_CAMERA**3, 0.5 * T_CAMERA**2], axis=1)
    expected = np.stack([2.0 - T_PLATE + 3 * T_PLATE**3, 0.5 * T_PLATE**2], axis=1)
    np.testing.assert_allclose(resample(T_CAMERA, x, T_PLATE), expected, atol=1e-12)


@pytest.mark.parametrize("f", [1.0, 3.0, 8.0])
def test_a_sine_is_resampled_within_the_spline_error_bound(f):
    # Cubic-spline error bound: (5/384) h⁴ max|x''''|, h = 10 ms, x'''' = ω⁴ sin. It holds away
    # from the ends; in the end intervals the not-a-knot condition (not the data) fixes the third
    # derivative, and the error there is a few times larger.
    w = 2 * np.pi * f
    error = np.abs(resample(T_CAMERA, np.sin(w * T_CAMERA), T_PLATE) - np.sin(w * T_PLATE))
    bound = 5 / 384 * 0.01**4 * w**4
    assert error[20:-20].max() <= bound  # beyond the first and last two camera intervals
    assert error.max() <= 3 * bound


def test_down_to_the_camera_rate_keeps_the_samples_it_lands_on():
    # Force-plate to camera rate: every camera time is a plate sample, which a spline through
    # the plate samples passes through (the times differ only by rounding of k/fs).
    force = 800 * np.sin(np.pi * T_PLATE / 0.6) ** 2
    np.testing.assert_allclose(resample(T_PLATE, force, T_CAMERA), force[::10], atol=1e-9)


@pytest.mark.parametrize("offset", [0.0, 1e-13, 0.25])  # on the samples, within rounding of them, between them
def test_resampled_values_are_scipys_not_a_knot_spline(offset):
    interpolate = pytest.importorskip("scipy.interpolate")
    x = np.random.default_rng(6).normal(size=(601, 3)).cumsum(axis=0)
    t = T_CAMERA[:-1] + offset * (T_PLATE[1] - T_PLATE[0])
    expected = interpolate.CubicSpline(T_PLATE, x, bc_type="not-a-knot")(t)
    np.testing.assert_allclose(resample(T_PLATE, x, t), expected, rtol=0, atol=1e-11 * np.abs(x).max())


def test_time_axis_may_be_any_axis():
    x = np.stack([np.cos(T_CAMERA), T_CAMERA**2])  # (2, 61)
    y = resample(T_CAMERA, x, T_PLATE, axis=1)
    assert y.shape == (2, 601)
    np.testing.assert_allclose(y[1], T_PLATE**2, atol=1e-12)


def test_bad_input_is_refused_clearly():
    x = np.sin(T_CAMERA)
    with pytest.raises(ResampleError, match="outside the source.*share an origin and a unit"):
        resample(T_CAMERA, x, T_PLATE * 1000)  # milliseconds against seconds
    with pytest.raises(ResampleError, match="outside"):
        resample(T_CAMERA, x, T_PLATE + 0.01)
    with pytest.raises(ResampleError, match="60 times"):
        resample(T_CAMERA[:-1], x, T_PLATE)
    with pytest.raises(ResampleError, match="increasing"):
        resample(T_CAMERA[::-1], x, T_PLATE)
    with pytest.raises(ResampleError, match="NaN"):
        resample(T_CAMERA, np.where(T_CAMERA > 0.3, np.nan, x), T_PLATE)
