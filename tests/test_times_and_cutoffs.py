"""No silent wrong answers from times or cut-offs.

Times: the filters and the splines assume uniform sampling. A time column rounded to 1 ms at
a rate with a non-integer number of ms per frame is refused by every array entry point, naming
the frame; `analyze_sagittal(resample_times=True)` resamples instead. Measured without the
check, with van den Bogert's running data at 120 Hz (plate at 400 Hz): rounded
times gave hip / knee / ankle moments 116 / 15 / 6.9 N·m RMS from the truth over stance
(uniform times: 8.2 / 4.4 / 7.4), silently.

Cut-offs: a residual-analysis cut-off (``cutoff="residual"``) at an end of its search band was
chosen by the band, not by the data; the channels are named in `Result.warnings`,
`summary.json` and on stdout.
"""

import json
from dataclasses import replace
from functools import partial

import numpy as np
import pytest

import gaitjax
from gaitjax import pipeline
from gaitjax.cli import main
from gaitjax.examples import walking_example
from gaitjax.examples.isb import SEGMENTS, isb_running
from gaitjax.fitting import make_trial
from gaitjax.kinematics import MissingDataError, check_times
from gaitjax.landmarks import load_marker_map
from gaitjax.models import sagittal_leg
from gaitjax.pipeline import analyze_sagittal, analyze_trial
from gaitjax.signal import resample
from gaitjax.signal.residual import residual_analysis

JOINTS = ("hip", "knee", "ankle")


def in_ms(t):
    """`t` rounded to 1 ms, as many exported tables hold it."""
    return np.round(np.asarray(t) * 1000.0) / 1000.0


def sampled(rate: float, seed: int = 0):
    """The ISB running trial at `rate` with 1 mm of noise (seed `seed`) on the in-plane
    coordinates: times, points, and the true moments `(T, 3)` and stance mask at those times.
    Neither 120 nor 150 Hz divides the data's 10 kHz: the samples are the 10 kHz data's cubic
    spline at ``k / rate`` (`gaitjax.signal.resample`), which leaves them as exact as the data."""
    data = isb_running()
    t = np.arange(int(data.t[-1] * rate) + 1) / rate
    rng = np.random.default_rng(seed)
    points = {}
    for name, xyz in data.points.items():
        p = resample(data.t, xyz, t)
        p[:, :2] += 1e-3 * rng.standard_normal((len(t), 2))
        points[name] = p
    return t, points, resample(data.t, data.moments, t), resample(data.t, data.force[:, 1], t) > 0


# ---------------------------------------------------------------------- uniform times


@pytest.mark.parametrize("rate, step_ms, median_ms", [(60.0, 16, 17), (120.0, 9, 8), (150.0, 6, 7)])
def test_times_rounded_to_milliseconds_are_refused_by_every_entry_point(rate, step_ms, median_ms):
    """At 60, 120 and 150 Hz a frame is 16.67, 8.33 and 6.67 ms: rounded, the steps alternate
    between two whole ms, and frame 2 is the first whose step is not the median."""
    t, points, _, _ = sampled(rate)
    t, points = t[:30], {n: p[:30] for n, p in points.items()}
    topology = sagittal_leg("r")
    model = gaitjax.calibrate(topology, points, t)
    message = (
        rf"t is not uniform: frame 2 is {step_ms} ms after frame 1, the median step being {median_ms} ms "
        r"\(a deviation of 1 ms.*rebuild the times from the rate: t = t\[0\] \+ np\.arange\(30\) / rate; "
        r"otherwise resample the data onto uniform times \(gaitjax\.signal\.resample\)"
    )
    for call in (
        lambda: gaitjax.calibrate(topology, points, in_ms(t)),
        lambda: gaitjax.consistent_kinematics(model, points, in_ms(t)),
        lambda: gaitjax.spline_kinematics(topology, points, in_ms(t)),
        lambda: make_trial(topology, points, in_ms(t)),
    ):
        with pytest.raises(MissingDataError, match=message):
            call()


def test_exact_times_pass():
    """Times computed in float64 deviate by rounding only; times rounded to 1 ms at a whole
    number of ms per frame (100 Hz, 1 kHz) are still exact."""
    for rate in (60.0, 100.0, 120.0, 150.0, 1000.0, 2000.0):
        n = 100_000
        for t in (np.arange(n) / rate, np.linspace(0.0, (n - 1) / rate, n), 3600.0 + np.arange(n) / rate):
            np.testing.assert_array_equal(check_times(t, n), t)
    for rate in (100.0, 1000.0):
        check_times(in_ms(np.arange(1000) / rate), 1000)
    t, points, _, _ = sampled(150.0)
    topology = sagittal_leg("r")
    grid = np.linspace(t[0], t[-1], len(t))
    gaitjax.calibrate(topology, points, grid)
    assert gaitjax.spline_kinematics(topology, points, grid).q.shape[0] == len(t)
    assert make_trial(topology, points, grid).t.shape == (len(t),)


def test_analyze_sagittal_refuses_rounded_marker_and_plate_times():
    """Both clocks are checked before any work starts; the message offers `resample_times`.
    The plate at 400 Hz (2.5 ms a sample) is not uniform once rounded either; at 1 kHz it is."""
    data = isb_running()
    t, points, _, _ = sampled(120.0)
    forces = {"force": data.force[::25], "cop": data.cop_x[::25]}
    refused = partial(pytest.raises, MissingDataError)
    with refused(match=r"t \(marker times\) is not uniform: frame 2 .*or pass resample_times=True\.$"):
        analyze_sagittal(points, in_ms(t), forces, data.t[::25], segments=SEGMENTS)
    with refused(match=r"force_t \(plate times\) is not uniform: frame 1 .*or pass resample_times=True\.$"):
        analyze_sagittal(points, t, forces, in_ms(data.t[::25]), segments=SEGMENTS)


def test_analyze_trial_refuses_a_rounded_time_column_naming_the_file():
    """The CSV reader accepts a time column within a tenth of a frame of uniform, as 1 ms
    rounding at 60 Hz is; the lab pipeline refuses it before any work, naming the file."""
    walking = walking_example()
    rounded = replace(walking.markers, t=in_ms(walking.markers.t))
    with pytest.raises(MissingDataError, match=r"subject01_walk1\.trc: the time column is not uniform: frame 2 "):
        analyze_trial(
            rounded,
            walking.plates,
            marker_map=load_marker_map(walking.marker_map),
            static=walking.static,
            mass=walking.mass,
            height=walking.height,
        )


def test_resampled_rounded_times_give_the_moments_of_uniform_times():
    """The ISB trial at 120 Hz (plate at 400 Hz), times rounded to 1 ms, `resample_times=True`,
    against the same samples at their exact times.

    Resampling reads each sample at its rounded time, off by up to 1/3 ms (0.5 ms for the
    plate): a foot at 5 m/s moves 1.7 mm in that time, about the marker noise, in a pattern
    that repeats every 3 frames (40 Hz) and that the filter mostly removes. So the resampled
    run should be about as good as the uniform one, not equal to it. Asserted: the same grid;
    the residual analysis' cut-off within 10 % (measured 11.73 against 12.37 Hz); and at each
    joint, the RMS difference over the trial within a quarter of the uniform run's own RMS error
    against the truth over stance. Measured: hip / knee / ankle 1.01 / 0.31 / 0.36 N·m against
    errors of 8.2 / 4.4 / 7.4 N·m (at the uniform run's cut-off: 0.70 / 0.30 / 0.06 N·m); another
    noise seed moves the uniform run's moments by 7.1 / 2.0 / 0.9 N·m. Rounded times without
    resampling were off the truth by 116 / 15 / 6.9 N·m.
    """
    data = isb_running()
    t, points, truth, stance = sampled(120.0)
    forces = {"force": data.force[::25], "cop": data.cop_x[::25]}
    uniform = analyze_sagittal(points, t, forces, data.t[::25], segments=SEGMENTS, cutoff="residual")
    rounded = analyze_sagittal(
        points, in_ms(t), forces, in_ms(data.t[::25]), segments=SEGMENTS, resample_times=True, cutoff="residual"
    )
    np.testing.assert_allclose(rounded.t, t, rtol=0, atol=1e-12)
    assert rounded.cutoff == pytest.approx(uniform.cutoff, rel=0.10)
    mu, mr = uniform.joint_moments(), rounded.joint_moments()
    diff = {j: float(np.sqrt(np.mean((mr[j] - mu[j]) ** 2))) for j in JOINTS}
    error = {j: float(np.sqrt(np.mean((mu[j] - truth[:, k])[stance] ** 2))) for k, j in enumerate(JOINTS)}
    print({"difference": diff, "uniform_error": error, "cutoffs": (uniform.cutoff, rounded.cutoff)})
    for j in JOINTS:
        assert diff[j] <= 0.25 * error[j], (j, diff, error)


# ---------------------------------------------------------------------- band edges


def test_cut_offs_at_the_edges_of_the_band_are_named():
    """Two channels at 100 Hz with 1 mm of noise: walking-like content to 2.7 Hz (crossing
    3.4 Hz) and content to 14 Hz (crossing 9.5 Hz). In the markers' 2–8 Hz the second is
    clipped to the top; in 5–12 Hz the first is clipped to the bottom; alone in 2–8 Hz the
    first is inside and nothing is named."""
    fs = 100.0
    t = np.arange(1000) / fs
    rng = np.random.default_rng(4)
    slow = sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in ((25.0, 0.9, 0.3), (6.0, 1.8, 1.1), (1.5, 2.7, 2.0)))
    fast = sum(8.0 / (1 + k) * np.sin(2 * np.pi * k * t + k) for k in range(1, 15))
    x = np.column_stack([slow, fast]) + rng.standard_normal((t.size, 2))
    markers = residual_analysis(x, fs, channels=("heel y", "toe y"))
    assert markers.channels == ("heel y", "toe y")
    assert 3.0 < markers.crossing[0] < 4.0 and 9.0 < markers.crossing[1] < 10.0
    assert markers.edge_channels() == ((), ("toe y",))
    higher = residual_analysis(x, fs, search_range=(5.0, 12.0), noise_region=(16.0, 25.0), channels=("heel y", "toe y"))
    assert higher.edge_channels() == (("heel y",), ())
    inside = residual_analysis(x[:, :1], fs)
    assert inside.channels == ("[0]",) and inside.edge_channels() == ((), ())
    assert residual_analysis(x[:, 0], fs).channels == ("x",)


def test_pipeline_and_cli_report_a_cut_off_at_the_top_of_the_band(tmp_path, monkeypatch, capsys):
    """The ISB running example with its band cut to 2–6 Hz: every coordinate's crossing (6.7 to
    11.5 Hz) is above it, all eight are clipped to 6 Hz and named; with the default 2–15 Hz the
    example prints no warning (its cut-off is 11.4 Hz)."""
    residual = ["--cutoff", "residual"]
    assert main(["analyze", "--example", "isb-running", *residual, "--out", str(tmp_path / "default")]) == 0
    assert "warning" not in capsys.readouterr().out
    assert json.loads((tmp_path / "default" / "summary.json").read_text())["warnings"] == []

    monkeypatch.setattr(pipeline, "analyze_sagittal", partial(pipeline.analyze_sagittal, search_range=(2.0, 6.0)))
    assert main(["analyze", "--example", "isb-running", *residual, "--out", str(tmp_path / "narrow")]) == 0
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "narrow" / "summary.json").read_text())
    analysis = summary["residual_analysis"]
    at_top = [
        c for c, fc in zip(analysis["coordinates"], analysis["cutoff_per_coordinate_hz"], strict=True) if fc == 6.0
    ]
    assert len(at_top) == 8 and "toe_r y" in at_top and summary["cutoff_hz"]["markers"] == 6.0
    (warning,) = summary["warnings"]
    assert warning.startswith(f"residual analysis: the cut-offs of {', '.join(at_top)} are at the top")
    assert "at the top of the search band 2–6 Hz" in warning and "search_range=(2, 9)" in warning
    assert "--cutoff" in warning
    assert f"warning: {warning}" in out
