"""The main job end to end: `gaitjax analyze --example walking` (OpenSim subject01 walk1
through the 33-body model), run once, its files and the checks docs/validation.md states.

Independent truth here is anatomical and physical: the static trial's epicondyle and
malleolus markers (joint centres and segment lengths), the plates' own contact intervals, and
the published range of the adult plantarflexor peak at push-off (1.2–2.0 N·m/kg; Winter 2009).
"""

import csv
import json
import os

import numpy as np
import pytest

from gaitjax.cli import main
from gaitjax.io import read_sto
from gaitjax.models import whole_body, whole_body_topology

pytestmark = pytest.mark.slow

FILES = [
    "moments.csv",
    "moments_jcs.csv",
    "moments_nonconsistent.csv",
    "moments_consistent_positions.csv",
    "moments_consistent.csv",
    "reactions.csv",
    "residuals.csv",
    "kinematics.csv",
    "moments.sto",
    "kinematics.sto",
    "summary.json",
    "moments.png",
    "residuals.png",
    "constraints.png",
    "events.csv",
    "cycles.csv",
    "cycles.png",
]


@pytest.fixture(scope="module")
def walking(tmp_path_factory):
    out = tmp_path_factory.mktemp("walking")
    assert main(["analyze", "--example", "--out", str(out)]) == 0  # `--example` alone: walking
    return out, json.loads((out / "summary.json").read_text())


def test_fit_reduces_the_residual_moments(walking, tmp_path):
    """`gaitjax fit --fit segments`: segment masses and centres of mass fitted to the base residuals
    of the same trial (the analysis is compiled already); the objective falls, the bounds
    hold, and the peak residuals before and after are reported."""
    out = tmp_path / "fit"
    assert main(["fit", "--example", "walking", "--fit", "segments", "--fit-steps", "15", "--out", str(out)]) == 0
    fit = json.loads((out / "fit.json").read_text())
    assert fit["objective"]["after"] < 0.9 * fit["objective"]["before"]
    for seg, m in fit["segment_mass_kg"].items():
        assert 0.75 * m["table"] - 1e-9 <= m["fitted"] <= 1.25 * m["table"] + 1e-9, seg
    before, after = fit["base_residuals"]["before"], fit["base_residuals"]["after"]
    assert before == walking[1]["base_residuals"]["mass_orthogonal"]  # the unfitted run's residuals
    assert np.sum(np.square(after["moment_rms_nm"])) < np.sum(np.square(before["moment_rms_nm"]))
    assert (out / "fit.png").is_file()


def test_dynamics_pass_lowers_the_measured_residuals_and_keeps_the_unfitted_tables(walking, tmp_path):
    """`gaitjax analyze --fit`: driver corrections, masses (total held) and centres of mass fitted
    on the frames where every stance foot is on a plate; there the residual forces end within
    10 N peak and 5 N RMS on every axis and the moments within 15 N·m peak and 6 N·m RMS (OpenSim's
    residual reduction on this trial: 4.6 / 19.7 / 3.8 N and 18.5 / 7.7 / 15.0 N·m peak), the
    markers are followed as well as before (+5 mm at most), no joint angle moves by more than 1°
    RMS, the unfitted tables are written unchanged and the fitted ones beside them, with each
    driver's moment change between the two reported."""
    out = tmp_path / "pass"
    assert main(["analyze", "--example", "walking", "--fit", "--out", str(out)]) == 0
    fit = json.loads((out / "fit.json").read_text())
    before, after = fit["base_residuals"]["before"], fit["base_residuals"]["after"]
    for key in ("force_peak_n", "force_rms_n", "moment_rms_nm"):
        assert np.all(np.array(after[key]) < np.array(before[key])), key
    for key, limit in (("force_peak_n", 10.0), ("force_rms_n", 5.0), ("moment_peak_nm", 15.0), ("moment_rms_nm", 6.0)):
        assert np.all(np.array(after[key]) <= limit), (key, after[key])
    assert fit["marker_rmse_mm"]["after"] <= fit["marker_rmse_mm"]["before"] + 5.0
    change = fit["driver_rms_change"]["per_driver"]
    assert max(v for k, v in change.items() if not k.startswith("pelvis_t")) <= 1.0
    assert abs(fit["total_mass_kg"]["fitted"] - 72.6) < 1e-6
    for name in ("moments.csv", "kinematics.csv"):
        assert (out / name).read_bytes() == (walking[0] / name).read_bytes(), name
    names, fitted = _header(out / "moments_fitted.csv")
    _, unfitted = _header(out / "moments_consistent.csv")
    assert names[0] == "time" and fitted.shape == unfitted.shape and not np.allclose(fitted, unfitted)
    # each driver's reported moment change is that of the two tables the user compares
    moved = fit["moment_rms_change"]["per_driver"]
    rms = np.sqrt(np.mean((fitted - unfitted) ** 2, axis=0))
    np.testing.assert_allclose([moved[n] for n in names[1 : 1 + len(moved)]], rms[1 : 1 + len(moved)], rtol=1e-6)
    assert (out / "kinematics_fitted.csv").is_file() and (out / "fit.png").is_file()
    # the fitted masses carried to another analysis of the subject by --segments
    model = whole_body(1.80, 72.6, segments_toml=out / "fit_segments.toml")
    for seg, m in fit["segment_mass_kg"].items():
        assert model.segments[seg].mass == pytest.approx(m["fitted"], abs=1e-6), seg


def _header(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return [h.split(" [")[0] for h in rows[0]], np.array(rows[1:], dtype=float)


def test_every_file_is_written(walking):
    out, _ = walking
    for name in FILES:
        assert (out / name).is_file() and os.path.getsize(out / name) > 0, name
    head, values = _header(out / "moments.csv")
    drivers = list(whole_body_topology().driver_names)
    assert head == ["time", *drivers, "support_r", "support_l"]
    assert values.shape == (151, 1 + 44 + 2) and np.isfinite(values).all()
    for name in ("moments_nonconsistent.csv", "moments_consistent_positions.csv", "moments_consistent.csv"):
        assert _header(out / name)[0] == head
    for stem in ("moments", "kinematics"):  # the OpenSim storage copies hold the CSVs' numbers
        sto, (names, csv_values) = read_sto(out / f"{stem}.sto"), _header(out / f"{stem}.csv")
        assert list(sto.names) == names
        np.testing.assert_allclose(sto.values, csv_values, rtol=1e-10, atol=1e-12)
    assert ("inDegrees", "yes") in read_sto(out / "kinematics.sto").header


def test_constraints_and_convergence(walking):
    _, s = walking
    assert s["max_constraint_violation"]["after_projection"] <= 1e-9
    assert s["max_constraint_violation"]["before_projection"] > 1e-3  # the markers were not consistent
    assert s["convergence"]["all_converged"]
    assert not any(s["flagged_frames"].values())  # no solve flagged a frame (docs/method.md §12)
    assert 2.0 <= s["cutoff_hz"]["markers"] <= 8.0  # the paper's search range for walking
    assert s["cutoff_hz"]["forces"] == s["cutoff_hz"]["markers"]


def test_joint_centres_against_the_static_calibration(walking):
    """Documented distances (docs/validation.md): the consistent hip and knee centres stay within 15 mm RMS
    of their marker estimates, every cluster moves less than 5 mm from rigid, and the legs'
    segment lengths in walking match the static trial's epicondyle/malleolus centres within
    10 mm."""
    _, s = walking
    c = s["checks"]
    for n in ("hip_r", "hip_l", "knee_r", "knee_l"):
        assert c["consistent_vs_estimated_point_mm"][n]["rms"] <= 15.0, n
    assert max(c["cluster_fit_rms_max_mm"].values()) <= 5.0
    for seg in ("thigh_r", "thigh_l", "shank_r", "shank_l", "foot_r", "foot_l"):
        assert abs(c["segment_length_trial_minus_static_mm"][seg]) <= 10.0, seg


def test_plates_go_to_the_right_feet(walking):
    _, s = walking
    plates = s["checks"]["plates"]
    assert plates and all(p["plate"] == p["foot"] for p in plates)  # the .mot's right/left columns
    assert s["checks"]["plates_untouched"] == []


def test_moments_are_physiological(walking):
    out, s = walking
    pf = s["checks"]["peak_plantarflexor_moment_nm_per_kg"]
    assert 1.2 <= pf["r"] <= 2.0 and 1.2 <= pf["l"] <= 2.0, pf
    v = s["checks"]["vertical_residual_force"]
    assert np.isfinite(v["peak_n"]) and v["peak_n"] > 0.0
    head, m = _header(out / "moments.csv")
    # Winter's support moment is extensor (positive) through most of single support.
    right = m[:, head.index("support_r")]
    assert np.median(right[right != 0]) > 0.0


def test_kinematics_table_angles(walking):
    out, _ = walking
    head, k = _header(out / "kinematics.csv")
    knee = k[:, head.index("knee_r_flexion")]
    assert 50.0 <= knee.max() <= 75.0 and knee.min() >= -15.0  # degrees: swing-phase flexion
