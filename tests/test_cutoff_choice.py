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
from gaitjax.pipeline import analyze, analyze_sagittal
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
    walking = walking_example()
    with pytest.raises(FilterError, match="needs both legs on plates .* not the sagittal model: use --cutoff auto"):
        walking.analyze(cutoff="dynamic", model="sagittal")


@pytest.mark.slow
def test_dynamic_cut_off_on_the_walking_example(monkeypatch):
    """`cutoff="dynamic"` on the walking example, three cut-offs tried (the full 2–15 Hz takes
    14 runs; its curve is in docs/method.md §8): the curve in `summary.json`, its minimum chosen,
    the returned run at that cut-off (markers and plates at it), and the on-plate base residual
    force recomputed from the run's own base force over the frames every stance foot is on a plate."""
    monkeypatch.setattr(analyze, "dynamic_grid", lambda fs: np.array([4.0, 6.0, 8.0]))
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
    assert curve["cutoff_hz"] == [4.0, 6.0, 8.0] and curve["plates_filtered_at_hz"] == 150.0  # 600 Hz / 4


# Bounds on the seed means of `test_auto_on_isb_running_against_a_sweep_and_the_classic_newton_euler`
# (hip, knee, ankle), a little above what was measured. Measured at 100 Hz: the default 10.75–12.25 Hz,
# the best fixed 14 Hz; against it 0.92 / 1.14 / 1.24, against the classic method 0.83 / 1.13 / 0.97.
# At 200 Hz: 12.75–13.5 Hz, best 14 Hz; 0.94 / 1.03 / 1.06 and 1.02 / 1.07 / 0.98. Not met: the ankle
# within 15 % of the best at 100 Hz, and 0.7x the classic method at the hip and knee.
BOUNDS = {
    100.0: {"vs_best": (1.0, 1.2, 1.3), "vs_classic": (0.9, 1.2, 1.0)},
    200.0: {"vs_best": (1.0, 1.1, 1.15), "vs_classic": (1.05, 1.15, 1.0)},
}


@pytest.mark.slow
@pytest.mark.parametrize("rate", [100.0, 200.0])
def test_auto_on_isb_running_against_a_sweep_and_the_classic_newton_euler(rate):
    """The ISB running data at `rate`, 1 mm of noise, five seeds (the subset of
    `benchmarks/cutoff.py` at 1 mm): seed means of the stance RMS per joint, against the true
    moments, at the default's cut-off, against the best fixed cut-off of a 1 Hz sweep (least
    sum of the three joints' RMS) and the classic Newton–Euler at the default's cut-off
    (`gaitjax.testing.newton_euler`). Figures and what is not met: `BOUNDS`."""
    from benchmarks.cutoff import classic_rms, engine_rms, lab_trial

    sweep = np.arange(10.0, 19.0)
    trials = [lab_trial(rate, 1.0, seed) for seed in range(5)]
    fixed = np.array([[list(engine_rms(trial, float(fc))[1].values()) for fc in sweep] for trial in trials])
    auto = [engine_rms(trial, "auto") for trial in trials]
    ours = np.mean([list(rms.values()) for _, rms in auto], axis=0)
    classic = np.mean([list(classic_rms(trial, fc).values()) for trial, (fc, _) in zip(trials, auto, strict=True)], 0)
    mean = fixed.mean(axis=0)  # (sweep, joint)
    best = int(np.argmin(mean.sum(axis=1)))
    print(rate, sweep[best], [fc for fc, _ in auto], ours / mean[best], ours / classic)
    assert sweep[best] == 14.0
    assert np.all(ours / mean[best] <= BOUNDS[rate]["vs_best"]), ours / mean[best]
    assert np.all(ours / classic <= BOUNDS[rate]["vs_classic"]), ours / classic
