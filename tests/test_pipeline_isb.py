"""The sagittal ISB example end to end.

Van den Bogert's simulated running sampled like a lab: markers at 100 Hz with 1 mm of white
noise (seed 0), the plate at 1000 Hz (every 10th of the 10 kHz samples). Truth: the data's
hip, knee and ankle moments. Baseline: a classic 2D Newton–Euler (Winter, distal to proximal,
central differences of the filtered marker positions and angles), its markers and forces
filtered at the same cut-off; it is checked exact on the noise-free 10 kHz data first.

Found at the residual-analysis cut-off (11.42 Hz), RMS over stance (N·m), hip / knee / ankle:
consistent (mass-orthogonal) 6.30 / 3.83 / 7.81; the paper's drivers' splines 7.24 / 4.06 /
7.82; non-consistent 6.35 / 3.85 / 7.88; consistent positions with spline derivatives 7.31 /
4.12 / 7.82; the classic Newton–Euler 9.04 / 3.64 / 8.05. The targets 14 / 7.5 / 6 are met at
the hip and knee; the ankle's 6 is below the filter's own floor at that cut-off (7.21), and is
met at 15 Hz (see test docstrings).
"""

import csv
import json
import os

import numpy as np
import pytest

from gaitjax.cli import main
from gaitjax.examples.isb import SEGMENTS, isb_running
from gaitjax.pipeline import VARIANTS, analyze_sagittal
from gaitjax.pipeline.ground import plate_wrench
from gaitjax.signal import FilterError, butterworth_lowpass
from gaitjax.testing.newton_euler import classic_newton_euler

TARGET_RMS = {"hip": 14.0, "knee": 7.5, "ankle": 6.0}  # stance RMS error a good method reaches here, N·m
JOINTS = ("hip", "knee", "ankle")


def _rms(m, truth, stance):
    return {j: float(np.sqrt(np.mean((m[j][stance] - truth[:, k][stance]) ** 2))) for k, j in enumerate(JOINTS)}


@pytest.fixture(scope="module")
def lab():
    data = isb_running()
    rng = np.random.default_rng(0)
    t = data.t[::100]
    points = {}
    for name, xyz in data.points.items():
        noisy = xyz[::100].copy()
        noisy[:, :2] += 1e-3 * rng.standard_normal((len(t), 2))
        points[name] = noisy
    forces = {"force": data.force[::10], "cop": data.cop_x[::10]}
    result = analyze_sagittal(points, t, forces, data.t[::10], segments=SEGMENTS, cutoff="residual")
    stance = data.force[::100, 1] > 0
    return data, points, t, forces, result, stance


def test_classic_newton_euler_is_exact_on_the_clean_data():
    data = isb_running()
    f, m = plate_wrench({"force": data.force, "cop": data.cop_x})
    ms = classic_newton_euler(data.points, data.t, f, m[:, 2], 1e4, None, data.t, 1e4, SEGMENTS)
    stance = data.force[:, 1] > 0
    rms = _rms(ms, data.moments, stance)
    assert max(rms.values()) < 0.5, rms  # N·m: ~1% of the hip's stance peak (central differences)


def test_pipeline_stages(lab):
    data, points, t, forces, result, stance = lab
    assert result.force_cutoff == result.cutoff  # van den Bogert & de Koning: one cut-off
    assert 6.0 <= result.cutoff <= 15.0
    s = result.summary()
    assert s["max_constraint_violation"]["before_projection"] > 1e-4
    assert s["max_constraint_violation"]["after_projection"] <= 1e-12
    assert s["convergence"]["all_converged"]
    assert not any(s["flagged_frames"].values())  # no solve flagged a frame (docs/method.md §12)
    assert max(s["dynamics_residual_max"].values()) < 1e-9
    # The plate was filtered at its own rate and then resampled: its impulse is kept.
    fy = result.ground["r"][0][:, 1]
    assert np.trapezoid(fy, t) == pytest.approx(np.trapezoid(data.force[:, 1], data.t), rel=0.02)


def test_isb_moments_against_truth_and_classic(lab):
    """Ours against the truth, the target errors and a classic Newton–Euler at the same cut-off.

    Asserted: hip and knee within the targets 14 and 7.5 N·m for every variant; the consistent
    variant no worse than the non-consistent one at every joint (6.30 / 3.83 / 7.81 vs 6.35 /
    3.85 / 7.88), no worse than the classic method at the hip and ankle, and within 10% of it at
    the knee (3.83 vs 3.64 N·m: the classic method's central differences of central differences
    smooth more than the paper's cubic-spline derivatives; with spline derivatives the classic
    knee is 4.49 N·m over 10 seeds, with central differences 3.91). Not reached: the target's
    6 N·m at the ankle — at this cut-off the classic method itself gives 8.05 N·m, ours 7.81, and
    the filter alone 7.21 (asserted: no method that filters the force at 11.4 Hz reaches 6; see
    the next test for 15 Hz). The paper's driver-spline derivatives are worse at hip and knee
    (7.24, 4.06): reported.
    """
    data, points, t, forces, result, stance = lab
    truth = data.moments[::100]
    rms = {v: _rms(result.joint_moments(v), truth, stance) for v in VARIANTS}
    f, m = plate_wrench(forces)
    classic = _rms(
        classic_newton_euler(points, t, f, m[:, 2], 100.0, result.cutoff, data.t[::10], 1000.0, SEGMENTS), truth, stance
    )
    print({**rms, "classic": classic})
    for v in VARIANTS:
        for j in ("hip", "knee"):
            assert rms[v][j] <= TARGET_RMS[j], (v, j, rms[v][j])
    ours = rms["mass_orthogonal"]
    for j in JOINTS:
        assert ours[j] <= rms["nonconsistent"][j], (j, ours[j], rms["nonconsistent"][j])
    assert ours["hip"] <= classic["hip"] and ours["ankle"] <= classic["ankle"], (ours, classic)
    assert ours["knee"] <= 1.10 * classic["knee"], (ours, classic)
    # The ankle's floor at this cut-off: the true moment filtered alone (at 10 kHz) is 7.21 N·m
    # RMS from itself over stance, more than the target's 6; ours is within 10% of that floor.
    floor = butterworth_lowpass(data.moments[:, 2], 1e4, result.cutoff)[::100]
    floor_rms = float(np.sqrt(np.mean((floor - truth[:, 2])[stance] ** 2)))
    assert TARGET_RMS["ankle"] < floor_rms <= ours["ankle"] <= 1.10 * floor_rms, (floor_rms, ours["ankle"])


def test_target_errors_at_a_cut_off_that_allows_them(lab):
    """At 15 Hz (residual analysis' 11.4 Hz / 0.75, the ratio of its choice to the
    error-minimising cut-off, `gaitjax.signal.residual`) the ankle's filter floor is 5.2 N·m and
    every target is met: hip, knee, ankle 5.80 / 2.42 / 5.59 N·m against
    14 / 7.5 / 6; non-consistent 5.82 / 2.43 / 5.65; the classic method 8.44 / 2.37 / 6.05."""
    data, points, t, forces, _, stance = lab
    result = analyze_sagittal(points, t, forces, data.t[::10], segments=SEGMENTS, cutoff=15.0)
    truth = data.moments[::100]
    ours, nonconsistent = (_rms(result.joint_moments(v), truth, stance) for v in ("mass_orthogonal", "nonconsistent"))
    f, m = plate_wrench(forces)
    classic = _rms(
        classic_newton_euler(points, t, f, m[:, 2], 100.0, 15.0, data.t[::10], 1000.0, SEGMENTS), truth, stance
    )
    for j in JOINTS:
        assert ours[j] <= TARGET_RMS[j] and ours[j] <= nonconsistent[j], (j, ours, nonconsistent)
    assert ours["hip"] <= classic["hip"] and ours["ankle"] <= classic["ankle"], (ours, classic)
    assert ours["knee"] <= 1.05 * classic["knee"], (ours, classic)


def test_curvature_ends_take_the_odd_reflections_error_out_of_the_first_and_last_frames():
    """Noise-free markers at the residual-analysis cut-off: the odd reflection bends the filtered
    accelerations toward zero over the first and last period of the cut-off, and the hip, whose
    moment carries the whole leg's accelerations, is 10.0 N·m RMS off the truth over the first and
    last 10 frames; continuing the curvature takes it to 2.5 (knee 2.65 → 1.31; the ankle, whose
    load is the foot's alone, 2.99 → 3.30). Stance lies inside the trial: unchanged."""
    data = isb_running()
    t, stance = data.t[::100], data.force[::100, 1] > 0
    points = {name: xyz[::100] for name, xyz in data.points.items()}
    forces = {"force": data.force[::10], "cop": data.cop_x[::10]}
    ends = np.r_[np.arange(10), np.arange(len(t) - 10, len(t))]
    rms = {}
    for pad in ("odd", "curvature"):
        result = analyze_sagittal(points, t, forces, data.t[::10], segments=SEGMENTS, cutoff=11.42, ends=pad)
        assert result.summary()["cutoff_choice"]["ends"] == pad
        m = result.joint_moments("mass_orthogonal")
        truth = data.moments[::100]
        rms[pad] = {"ends": _rms({j: m[j][ends] for j in JOINTS}, truth[ends], slice(None))}
        rms[pad]["stance"] = _rms(m, truth, stance)
    print(rms)
    odd, curvature = rms["odd"], rms["curvature"]
    assert curvature["ends"]["hip"] <= 0.3 * odd["ends"]["hip"]
    assert curvature["ends"]["knee"] <= 0.6 * odd["ends"]["knee"]
    assert curvature["ends"]["ankle"] <= 1.2 * odd["ends"]["ankle"]
    for j in JOINTS:
        assert curvature["stance"][j] == pytest.approx(odd["stance"][j], rel=0.01)


def test_cli_analyze_writes_everything(tmp_path):
    out = tmp_path / "isb"
    assert main(["analyze", "--example", "isb-running", "--out", str(out)]) == 0
    expected = [
        "moments.csv",
        "moments_nonconsistent.csv",
        "moments_consistent_positions.csv",
        "moments_consistent.csv",
        "reactions.csv",
        "residuals.csv",
        "kinematics.csv",
        "summary.json",
        "moments.png",
        "cutoff.png",
        "constraints.png",
    ]
    for name in expected:
        assert (out / name).is_file() and os.path.getsize(out / name) > 0, name
    with open(out / "moments.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    head = [h.split(" [")[0] for h in rows[0]]
    assert head[0] == "time"
    for name in ("hip_r_flexion", "knee_r_flexion", "ankle_r_dorsiflexion", "support_r"):
        assert name in head
    assert len(rows) == 1 + 61
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cutoff_hz"]["markers"] == summary["cutoff_hz"]["forces"]
    choice = summary["cutoff_choice"]  # the default: the residual closest to white noise
    assert choice["method"] == "auto" and choice["cutoff_hz"] == summary["cutoff_hz"]["markers"]
    assert choice["cutoff_hz"] == choice["fc_grid_hz"][int(np.argmin(choice["whiteness"]))]
    assert summary["max_constraint_violation"]["after_projection"] <= 1e-12
    assert set(summary["timings_s"]) >= {"filter", "consistent_kinematics", "inverse_dynamics_consistent"}


def test_cli_ends_are_the_filters_and_change_only_the_trials_ends(tmp_path, capsys):
    """``--ends`` reaches the command line's run: the curvature ends are printed and recorded in
    summary.json, and the moments agree with the odd extension's inside the trial and differ at
    its ends (their error against the truth: the test above)."""
    moments = {}
    for pad in ("odd", "curvature"):
        out = tmp_path / pad
        assert main(["analyze", "--example", "isb-running", "--cutoff", "11.42", "--ends", pad, "--out", str(out)]) == 0
        assert ("curvature ends" in capsys.readouterr().out) == (pad == "curvature")
        assert json.loads((out / "summary.json").read_text())["cutoff_choice"]["ends"] == pad
        with open(out / "moments.csv", newline="") as fh:
            rows = list(csv.reader(fh))
        hip = [h.split(" [")[0] for h in rows[0]].index("hip_r_flexion")
        moments[pad] = np.array([float(r[hip]) for r in rows[1:]])
    change = np.abs(moments["curvature"] - moments["odd"])
    assert change[20:-20].max() < 2e-4 * np.abs(moments["odd"]).max()  # the parabola dies out inside
    assert change[:3].max() > 1.0 and change[-3:].max() > 1.0  # N·m


def test_other_ends_are_refused_before_any_work(lab):
    data, points, t, forces, _, _ = lab
    with pytest.raises(FilterError, match=r"ends must be one of 'odd', 'curvature', got 'even'"):
        analyze_sagittal(points, t, forces, data.t[::10], segments=SEGMENTS, ends="even")
