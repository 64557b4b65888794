"""The default cut-off (``auto``: the residual closest to white noise, Challis 1999), constant
coordinates left out of every choice, and ``dynamic`` (the least on-plate base residual force).

Truth: synthetic signals whose exact accelerations are known; the ISB simulated running with
its true moments (slow, a subset of `benchmarks/cutoff.py`); the walking example's plates.
"""

import numpy as np
import pytest

from gaitjax.batch import manifest
from gaitjax.examples import walking_example
from gaitjax.examples.isb import SEGMENTS
from gaitjax.pipeline import analyze_sagittal
from gaitjax.pipeline.checks import measured_frames, on_plate_force_rms
from gaitjax.pipeline.condition import CUTOFF_METHODS, marker_cutoff
from gaitjax.signal import FilterError, butterworth_lowpass, residual_analysis, whiteness_cutoff

FS = 100.0
T = np.arange(300) / FS  # 3 s


def running_like(seed: int, channels: int = 4):
    """Harmonics of a 1.2 Hz stride to 13 Hz (30/k² mm), 1 mm white noise: (truth, measured)."""
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, 11)
    truth = sum(30.0 / k**2 * np.sin(2 * np.pi * 1.2 * k * T + phase[k - 1]) for k in range(1, 12))
    return truth, truth[:, None] + rng.standard_normal((T.size, channels))


def acceleration_error(truth, measured, fc):
    """RMS error of the second differences (mm/s²) of the filtered signal."""
    acc = lambda x: np.diff(x, 2, axis=0) * FS**2  # noqa: E731
    return float(np.sqrt(np.mean((acc(butterworth_lowpass(measured, FS, fc)) - acc(truth)[:, None]) ** 2)))


@pytest.mark.parametrize("seed", range(2))
def test_whiteness_cut_off_is_near_the_one_that_minimizes_the_acceleration_error(seed):
    """Measured over seeds 0–7: the acceleration-optimal cut-off 9.5–9.75 Hz, the choice
    7.0–8.25 Hz (below it, as for the running data at 100 Hz), its acceleration error 1.06–1.18×
    the least."""
    truth, measured = running_like(seed)
    grid = np.arange(2.0, 16.01, 0.25)
    errors = np.array([acceleration_error(truth, measured, fc) for fc in grid])
    best = grid[np.argmin(errors)]
    choice = whiteness_cutoff(measured, FS)
    assert choice.at_edge is None and choice.excluded == ()
    assert 0.7 * best <= choice.cutoff <= best
    assert acceleration_error(truth, measured, choice.cutoff) <= 1.25 * errors.min()
    # The statistic as defined: mean over channels of Σ ρ_k², k = 1 … 5, at the chosen cut-off.
    r = measured - butterworth_lowpass(measured, FS, choice.cutoff)
    r -= r.mean(axis=0)
    rho = np.array([np.sum(r[k:] * r[:-k], axis=0) / np.sum(r**2, axis=0) for k in range(1, 6)])
    k = int(np.flatnonzero(choice.fc_grid == choice.cutoff)[0])
    assert choice.statistic[k] == pytest.approx(np.mean(np.sum(rho**2, axis=0)), rel=1e-12)


def test_constant_coordinates_are_left_out_of_the_choice_and_its_warnings():
    """Planar data in 3D (a coordinate ≡ 0) and a constant one (0.9): the whiteness statistic is that of the
    varying coordinates alone, and the constant ones are named as excluded; in residual
    analysis they would sit at the bottom of the band (their residual is 0 from the first
    cut-off) and be warned about — `marker_cutoff` leaves them out of both choices."""
    _, measured = running_like(0, channels=2)
    planar = np.stack([measured, np.zeros_like(measured), np.full_like(measured, 0.9)], axis=2)  # (T, 2, 3)
    names = [f"m{i} {a}" for i in range(2) for a in "xyz"]
    alone = whiteness_cutoff(measured, FS)
    with_flat = whiteness_cutoff(planar, FS, channels=names)
    np.testing.assert_allclose(with_flat.statistic, alone.statistic, rtol=1e-12)
    assert with_flat.cutoff == alone.cutoff and with_flat.excluded == ("m0 y", "m0 z", "m1 y", "m1 z")

    raw = residual_analysis(planar, FS, channels=names)
    assert set(raw.edge_channels()[0]) >= {"m0 y", "m1 y"}  # the problem being fixed: zeros at the bottom
    fc, analysis, warnings = marker_cutoff(planar, FS, "residual", "markers", names)
    assert analysis.channels == ("m0 x", "m1 x") and fc == pytest.approx(np.max(analysis.cutoff))
    assert not any("m0 y" in w or "bottom" in w for w in warnings)
    fc, analysis, warnings = marker_cutoff(planar, FS, "auto", "markers", names)
    assert fc == alone.cutoff and warnings == ()
    with pytest.raises(FilterError, match="every coordinate is constant"):
        whiteness_cutoff(np.zeros((100, 3)), FS)


def test_the_choices_are_the_same_everywhere():
    """The manifest accepts what the pipeline does, and defaults to ``auto`` as the pipeline
    and the CLI do; ``dynamic`` is refused for a sagittal leg, saying what to use."""
    assert manifest._CUTOFFS == CUTOFF_METHODS
    assert manifest.TrialSpec.__dataclass_fields__["cutoff"].default == "auto"
    with pytest.raises(FilterError, match="needs a lab trial with both legs on plates"):
        analyze_sagittal({}, np.arange(10) / FS, {}, np.arange(10) / FS, segments=SEGMENTS, cutoff="dynamic")


@pytest.mark.slow
def test_dynamic_cut_off_on_the_walking_example():
    """`--cutoff dynamic` on the walking example: the curve in `summary.json`, its minimum chosen,
    the returned run at that cut-off (markers and plates at it), and the on-plate base residual
    force recomputed from the run's own base force over the frames every stance foot is on a plate."""
    walking = walking_example()
    result = walking.analyze(cutoff="dynamic")
    choice = result.summary()["cutoff_choice"]
    curve = choice["curve"]
    assert choice["method"] == "dynamic" and result.cutoff_method == "dynamic"
    assert result.cutoff == curve["cutoff_hz"][int(np.argmin(curve["on_plate_base_force_rms_n"]))]
    assert result.force_cutoff == result.cutoff
    measured = measured_frames(result)
    f = np.asarray(result.dynamics["mass_orthogonal"].base_force)[measured]
    assert on_plate_force_rms(result) == pytest.approx(float(np.sqrt(np.mean(np.sum(f**2, axis=1)))), rel=1e-12)
    print(result.cutoff, np.round(curve["on_plate_base_force_rms_n"], 1))
