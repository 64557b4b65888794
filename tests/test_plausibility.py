"""Physical plausibility (docs/method.md §16): the defects real lab files carry, each made from a
bundled trial, are repaired, flagged or refused — never a quiet result — and the untouched
bundled trials pass every check, so that a flag means something.

Independent truth is the clean run of the same trial: a repaired trial's moments stay within
20 % of its peaks, and a defect the checks let through unflagged must do the same (the
property tests, over random dropouts, spikes, swapped markers and plate gains)."""

import re
import tomllib
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaitjax.examples import walking_example
from gaitjax.io import read_c3d
from gaitjax.io.errors import AxesError, ForcePlateError
from gaitjax.landmarks import builtin_map, load_marker_map
from gaitjax.pipeline import analyze_trial
from gaitjax.pipeline.plausibility import marker_defects, spectrum_frequency

MAPS = resources.files("gaitjax.landmarks") / "maps"
GAIT_RAW = resources.files("gaitjax.examples") / "data" / "c3d" / "gait-raw.c3d"
BMC = resources.files("gaitjax.examples") / "data" / "c3d" / "BMC_Gait.c3d"


# ---- fast: the detectors on arrays with known answers ------------------------------------------


def test_zeros_and_a_jump_become_gaps_and_smooth_motion_does_not():
    """A marker moving at 2 m/s with 9.81 m/s² (far above gait's accelerations at the ends of a
    step, far below 150 m/s²) and 0.5 mm noise, at 100 Hz: nothing is touched; frames at the
    origin and a 5 cm spike are, and nothing else."""
    rng = np.random.default_rng(0)
    t = np.arange(200) / 100.0
    x = np.stack([2.0 * t, 1.0 - 0.5 * 9.81 * (t - 1.0) ** 2, 0.1 * np.sin(2 * np.pi * t)], axis=1)
    x = (x + 5e-4 * rng.standard_normal(x.shape))[:, None]
    clean, found = marker_defects(x, 100.0, ["M"], 20)
    assert np.array_equal(clean, x) and found["markers_at_origin"]["frames"] == 0
    assert found["marker_jumps"]["frames"] == 0
    # the limit: 150 m/s² · (0.01 s)² / 2 = 7.5 mm, plus ten times the noise's median deviation
    assert 7.5 < found["marker_jumps"]["limit_mm"] < 7.5 + 10 * 2.0
    bad = x.copy()
    bad[50:53] = 0.0
    bad[120, 0, 1] += 0.05
    cleaned, found = marker_defects(bad, 100.0, ["M"], 20)
    assert found["markers_at_origin"]["markers"] == {"M": "50–52"}
    assert found["marker_jumps"]["markers"] == {"M": "120"}
    assert np.flatnonzero(np.isnan(cleaned[:, 0, 0])).tolist() == [50, 51, 52, 120]
    # a plateau: frames 150–154 moved 10 cm (a marker swapped with another and back): those five
    bad = x.copy()
    bad[150:155, 0, 0] += 0.1
    cleaned, found = marker_defects(bad, 100.0, ["M"], 20)
    assert found["marker_jumps"]["markers"] == {"M": "150–154"} and not found["marker_jumps"]["steps"]
    # a jump that never comes back: kept, and named
    bad = x.copy()
    bad[150:, 0, 0] += 0.1
    cleaned, found = marker_defects(bad, 100.0, ["M"], 20)
    assert found["marker_jumps"]["steps"] == {"M": "149–150"} and np.isfinite(cleaned).all()


def test_spectrum_frequency_of_a_known_signal():
    """Two sines at 1 and 4 Hz of equal power: 99 % of it lies below 4 Hz (within a bin)."""
    t = np.arange(1000) / 100.0
    x = np.sin(2 * np.pi * 1.0 * t) + np.sin(2 * np.pi * 4.0 * t)
    assert abs(spectrum_frequency(x[:, None], 100.0) - 4.0) <= 0.2
    assert abs(spectrum_frequency(x[:, None], 1000.0) - 40.0) <= 2.0  # the same samples at 10× the rate


# ---- end to end, on the bundled trials ---------------------------------------------------------


@pytest.fixture(scope="module")
def walking():
    ex = walking_example()
    return ex, ex.analyze()


def _run(ex, *, markers=None, plates=None, marker_map=None, mass=None):
    return analyze_trial(
        ex.markers if markers is None else markers,
        ex.plates if plates is None else plates,
        marker_map=marker_map or load_marker_map(ex.marker_map),
        static=ex.static,
        mass=ex.mass if mass is None else mass,
        height=ex.height,
    )


def _status(result) -> dict:
    return {n: c["status"] for n, c in result.checks["plausibility"].items()}


def _flagged(result) -> set:
    return {n for n, s in _status(result).items() if s == "flagged"}


def _moment_error(result, clean) -> float:
    """Largest difference of the hip, knee and ankle moments of both sides from the clean run's,
    over their common frames but the first and last two, relative to the clean moment's peak.
    (At the trial's first frame a plate's force crosses the 20 N contact threshold: a gain of
    0.95 moves that one frame's moments by half their peak, the next frame's by 3 %.)"""
    common, a, b = np.intersect1d(np.round(result.t, 6), np.round(clean.t, 6), return_indices=True)
    a, b = a[2:-2], b[2:-2]
    worst = 0.0
    for s in clean.sides:
        m, m0 = result.joint_moments("mass_orthogonal", s), clean.joint_moments("mass_orthogonal", s)
        for j in ("hip", "knee", "ankle"):
            worst = max(worst, float(np.max(np.abs(m[j][a] - m0[j][b])) / np.max(np.abs(m0[j]))))
    return worst


def _with_plates(plates, gain=1.0, vertical_gain=None):
    """Each plate's force and free moment times `gain`, the vertical force (y) times
    `vertical_gain` (default `gain`); the centre of pressure unchanged."""
    out = []
    for p in plates:
        f = p.force * gain
        f[:, 1] = p.force[:, 1] * (gain if vertical_gain is None else vertical_gain)
        out.append(replace(p, force=f, free_moment=p.free_moment * gain))
    return out


@pytest.mark.slow
def test_the_untouched_walking_trial_passes_every_check(walking):
    _, clean = walking
    assert clean.status == "ok" and not _flagged(clean)
    assert set(_status(clean).values()) == {"ok", "not applicable"}  # nothing repaired either
    assert _status(clean)["longest_fill_ms"] == "not applicable"
    assert clean.summary()["status"] == "ok"


@pytest.mark.slow
def test_the_untouched_c3d_trials_pass_every_check():
    """gait-raw (lower body) at the mass its plates carry (63 kg: the mean vertical residual
    then vanishes, −0.1 % of body weight), BMC_Gait (sagittal leg) at 70 kg."""
    for path, model, mass in ((GAIT_RAW, "lower-body", 63.0), (BMC, "sagittal", 70.0)):
        trial = read_c3d(str(path))
        r = analyze_trial(
            trial.markers,
            [p.reactions for p in trial.plates],
            marker_map=builtin_map("plug-in-gait-lower"),
            model=model,
            mass=mass,
            height=1.6,
        )
        assert r.status == "ok" and set(_status(r).values()) <= {"ok", "not applicable"}, (path, _status(r))


@pytest.mark.slow
def test_a_wrong_mass_is_flagged_with_the_mass_the_plates_carry():
    """gait-raw at 56 kg: the plates carry ≈ 63 kg (the mean residual −12 % of body weight)."""
    trial = read_c3d(str(GAIT_RAW))
    r = analyze_trial(
        trial.markers,
        [p.reactions for p in trial.plates],
        marker_map=builtin_map("plug-in-gait-lower"),
        model="lower-body",
        mass=56.0,
        height=1.6,
    )
    assert _flagged(r) == {"residual_mean_bw"}
    said = re.search(r"a body of ≈ (\d+) kg", r.checks["plausibility"]["residual_mean_bw"]["detail"])
    assert 60 <= float(said[1]) <= 65


@pytest.mark.slow
def test_zero_filled_dropouts_are_filled_as_gaps(walking):
    """Five frames of R.ASIS at the origin: repaired (said, with the file frames), moments within
    2 % of the clean run's; flagged as a fill longer than a quarter period of the markers'
    cut-off (83 ms); one frame (17 ms) is not."""
    ex, clean = walking
    pos = ex.markers.positions.copy()
    pos[60:65, ex.markers.index("R.ASIS")] = 0.0
    r = _run(ex, markers=replace(ex.markers, positions=pos))
    assert _status(r)["markers_at_origin"] == "repaired" and _flagged(r) == {"longest_fill_ms"}
    assert "R.ASIS at file frames 60–64" in r.checks["plausibility"]["markers_at_origin"]["detail"]
    assert any(w.startswith("markers_at_origin repaired") for w in r.warnings)
    assert _moment_error(r, clean) < 0.02
    pos[61:65, ex.markers.index("R.ASIS")] = ex.markers.positions[61:65, ex.markers.index("R.ASIS")]
    r = _run(ex, markers=replace(ex.markers, positions=pos))
    assert _status(r)["markers_at_origin"] == "repaired" and not _flagged(r)


@pytest.mark.slow
def test_a_c3d_frame_jumped_by_metres_is_filled():
    """gait-raw with one frame of every marker moved 2.7 m along x (hip adduction 6.7 kN·m
    without the check): that frame alone is a gap, filled by spline; moments within 5 % of the
    clean run's peaks (measured 2.0 %: a frame of swing at 50 Hz interpolated)."""
    trial = read_c3d(str(GAIT_RAW))
    plates = [p.reactions for p in trial.plates]
    run = lambda m: analyze_trial(  # noqa: E731
        m, plates, marker_map=builtin_map("plug-in-gait-lower"), model="lower-body", mass=63.0, height=1.6
    )
    clean = run(trial.markers)
    pos = trial.markers.positions.copy()
    pos[70, :, 0] += 2.7
    r = run(replace(trial.markers, positions=pos))
    c = r.checks["plausibility"]["marker_jumps"]
    assert c["status"] == "repaired" and c["value"] > 2000 and not _flagged(r)
    assert "RASI at file frames 70;" in c["detail"]
    assert _moment_error(r, clean) < 0.05


@pytest.mark.slow
def test_negated_vertical_forces_are_refused(walking):
    ex, _ = walking
    with pytest.raises(ForcePlateError, match=r"vertical force is negative .* force on the plate, not on the body"):
        _run(ex, plates=_with_plates(ex.plates, vertical_gain=-1.0))


@pytest.mark.slow
@pytest.mark.parametrize(
    "gain, flagged",
    [(1e-3, {"stance_force_bw"}), (10.0, {"stance_force_bw", "residual_mean_bw", "peak_moment_nm_per_kg"})],
)
def test_forces_in_kn_or_ten_times_are_flagged(walking, gain, flagged):
    """kN read as N: no plate reaches 20 N; ×10: 7.8 body weights over stance, 10+ N·m/kg."""
    ex, _ = walking
    r = _run(ex, plates=_with_plates(ex.plates, gain))
    assert flagged <= _flagged(r) and r.status == "flagged"


@pytest.mark.slow
def test_a_mass_in_pounds_is_flagged(walking):
    ex, _ = walking
    r = _run(ex, mass=160.0)
    assert {"stance_force_bw", "residual_mean_bw"} <= _flagged(r)
    said = re.search(r"a body of ≈ (\d+) kg", r.checks["plausibility"]["residual_mean_bw"]["detail"])
    assert abs(float(said[1]) - ex.mass) <= 0.05 * ex.mass  # the subject's 72.6 kg: measured 75


@pytest.mark.slow
def test_a_map_pointing_at_the_other_foot_is_flagged(walking):
    """toe_r defined by L.Toe.Tip: the point is 244 mm RMS off its marker."""
    ex, _ = walking
    rules = tomllib.loads((MAPS / "opensim_gait2354.toml").read_text())
    rules["points"]["toe_r"] = "L.Toe.Tip"
    r = _run(ex, marker_map=load_marker_map(rules))
    assert "point_fit_rms_mm" in _flagged(r)
    assert "toe_r" in r.checks["plausibility"]["point_fit_rms_mm"]["detail"]


@pytest.mark.slow
def test_swapped_y_and_z_are_refused_naming_the_axis(walking):
    """The movement trial's y and z columns exchanged (the static trial's not): its hips then lie
    above its ankles along z, not the y it is read with, and it is refused before any work."""
    ex, _ = walking
    with pytest.raises(AxesError, match=r"pass --up z"):
        _run(ex, markers=replace(ex.markers, positions=ex.markers.positions[:, :, [0, 2, 1]]))


@pytest.mark.slow
def test_a_trial_at_another_scale_than_its_static_trial_is_flagged(walking):
    """The movement trial's markers 10 % larger about their centroid than the static trial's (a
    camera calibration off by 10 %): the thighs are ~40 mm longer than the static trial's, far
    past 25 mm."""
    ex, _ = walking
    x = ex.markers.positions
    centre = np.nanmean(x, axis=(0, 1))
    r = _run(ex, markers=replace(ex.markers, positions=centre + 1.1 * (x - centre)))
    assert "segment_length_vs_static_mm" in _flagged(r)


@pytest.mark.slow
def test_a_wrong_marker_rate_is_flagged(walking):
    """The markers' times a tenth of the real ones (600 Hz for 60 Hz): 99 % of their power lies
    near 20 Hz, beyond gait's; the plates' contacts then fall where the feet swing."""
    ex, _ = walking
    r = _run(ex, markers=replace(ex.markers, t=ex.markers.t / 10, rate=ex.markers.rate * 10))
    assert "spectrum_99_hz" in _flagged(r)


# ---- properties: no defect passes unflagged with moments more than 20 % off -------------------

PROPERTY = settings(
    max_examples=6, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _never_quietly_wrong(result, clean):
    if result.status == "ok":
        err = _moment_error(result, clean)
        assert err <= 0.2, (err, _status(result))


def _damaged(ex, defect):
    """The walking trial with `defect` ``(kind, marker index, first frame, length, size)``."""
    kind, m, first, length, size = defect
    pos = ex.markers.positions.copy()
    frames = slice(first, first + length)
    if kind == "zeros":
        pos[frames, m] = 0.0
    elif kind == "spike":
        pos[frames, m, 1] += size
    else:  # swap marker m with the next one over the frames
        other = (m + 1) % pos.shape[1]
        pos[frames, [m, other]] = pos[frames, [other, m]]
    return replace(ex.markers, positions=pos)


@pytest.mark.slow
@PROPERTY
@given(
    defect=st.tuples(
        st.sampled_from(["zeros", "spike", "swap"]),
        st.integers(0, 40),
        st.integers(1, 140),
        st.integers(1, 8),
        st.floats(0.02, 1.0),
    )
)
def test_damaged_markers_are_never_quietly_wrong(walking, defect):
    ex, clean = walking
    try:
        r = _run(ex, markers=_damaged(ex, defect))
    except ValueError:  # refused with a message (a gap too long, say)
        return
    _never_quietly_wrong(r, clean)


@pytest.mark.slow
@PROPERTY
@given(gain=st.floats(0.3, 3.0), plate=st.sampled_from([None, 0, 1]))
def test_scaled_plates_are_never_quietly_wrong(walking, gain, plate):
    ex, clean = walking
    plates = [_with_plates([p], gain)[0] if plate in (None, i) else p for i, p in enumerate(ex.plates)]
    _never_quietly_wrong(_run(ex, plates=plates), clean)


# ---- what the commands say -------------------------------------------------------------------

DATA = resources.files("gaitjax.examples") / "data" / "opensim_subject01"
COHORT = """\
[subjects.S01]
mass = 72.6
height = 1.8
static = "subject01_static.trc"
marker_map = "opensim-gait2354"
[subjects.S01.trials.walk1]
markers = "subject01_walk1.trc"
forces = "subject01_walk1_grf.mot"

[subjects.S02]
mass = 160.0
height = 1.8
static = "subject01_static.trc"
marker_map = "opensim-gait2354"
[subjects.S02.trials.walk1]
markers = "subject01_walk1.trc"
forces = "subject01_walk1_grf.mot"
"""


@pytest.mark.slow
def test_analyze_and_batch_report_a_flagged_trial(walking, tmp_path, capsys):
    """The walking trial, and the same files with a mass in pounds: ``analyze`` writes the
    outputs, warns in one line per check and says the status; ``batch`` reports the trial
    flagged (exit 0: it was analysed), its flags and check values in ``summary.csv``, and keeps
    its strides out of the cohort's cycles."""
    import csv
    import json
    import shutil

    from gaitjax.cli import main

    assert main(["analyze", "--example", "walking", "--mass", "160", "--out", str(tmp_path / "one")]) == 0
    said = capsys.readouterr().out
    assert re.search(r"\nwarning: stance_force_bw flagged \(0\.3\d* body weight, limit 0\.5–3\): mean vertical", said)
    summary = json.loads((tmp_path / "one" / "summary.json").read_text())
    flags = [n for n, c in summary["checks"]["plausibility"].items() if c["status"] == "flagged"]
    assert {"stance_force_bw", "residual_mean_bw"} <= set(flags) and summary["status"] == "flagged"
    assert f"status: flagged ({', '.join(flags)}): the numbers are written" in said
    assert summary["checks"]["plausibility"]["stance_force_bw"]["limit"] == [0.5, 3.0]

    for name in ("subject01_walk1.trc", "subject01_walk1_grf.mot", "subject01_walk1_grf.xml", "subject01_static.trc"):
        shutil.copy(DATA / name, tmp_path / name)
    (tmp_path / "cohort.toml").write_text(COHORT)
    out = tmp_path / "out"
    assert main(["batch", str(tmp_path / "cohort.toml"), "--out", str(out), "--no-progress"]) == 0
    said = capsys.readouterr().out
    assert f"flagged: S02/walk1: {'; '.join(flags)} (see summary.json" in said
    assert "2 of 2 trials analysed (0 already complete), 1 flagged, 0 failed" in said
    with open(out / "cohort" / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["subject"], r["status"], r["flags"]) for r in rows] == [
        ("S01", "ok", ""),
        ("S02", "flagged", "; ".join(flags)),
    ]
    assert float(rows[1]["check_residual_mean_bw"]) > 0.1 >= abs(float(rows[0]["check_residual_mean_bw"]))
    with open(out / "cohort" / "cycles.csv", newline="") as fh:
        assert {r[0] for r in list(csv.reader(fh))[1:]} == {"S01"}
    assert main(["batch", str(tmp_path / "cohort.toml"), "--out", str(out), "--no-progress"]) == 0
    assert "(2 already complete), 1 flagged" in capsys.readouterr().out  # a flagged trial is complete
