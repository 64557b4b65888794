"""The lower-body model through the pipeline.

- The bundled walking trial through the lower-body and the whole-body models with the same map,
  static trial and cut-off: the legs are leaves of both trees, so every leg moment agrees.
- gait-raw.c3d (Plug-in-Gait markers, no heel markers tracked) through the default command:
  the lower-body model picked and said, heels by the map's fallback, plates on the feet the
  file's own foot markers say, the push-off plantarflexor peak an adult's (1.2–2.0 N·m/kg;
  Winter 2009) and equal to the ground reaction's moment about the ankle axis computed here.
- A CGM-style copy of it (PSIS markers instead of SACR, a PROCESSING group with mass, height and
  joint widths) runs with no --mass, --height or map; its knee and ankle centres lie half the
  widths from the lateral markers.
- Bad input named: a fallback that cannot be built, a lower-body map without the pelvis's
  points, a trial without its pelvis markers.
"""

import json
from dataclasses import replace
from importlib import resources

import ezc3d
import numpy as np
import pytest

from gaitjax.cli import main
from gaitjax.examples import c3d_walking, walking_example
from gaitjax.io import read_c3d
from gaitjax.landmarks import MarkerMapError, anatomical_points, builtin_map, load_marker_map
from gaitjax.pipeline import VARIANTS, analyze_trial, default_model

pytestmark = pytest.mark.slow

GAIT_RAW = resources.files("gaitjax.examples") / "data" / "c3d" / "gait-raw.c3d"
WIDTHS = {"RKneeWidth": 105.0, "LKneeWidth": 103.0, "RAnkleWidth": 72.0, "LAnkleWidth": 70.0}


def test_leg_moments_equal_the_whole_body_on_the_walking_trial():
    """Same map, static trial, cut-off (6 Hz) and de Leva legs at the same measured lengths: the
    leg moments of the two trees agree to rounding in the three variants whose leg kinematics
    are the same by construction, and to 1e-4 of their peak in the mass-orthogonal one, whose
    projection also weighs the pelvis by what it carries (the whole body's trunk moves)."""
    ex = walking_example()
    m = load_marker_map(ex.marker_map)
    run = {
        model: analyze_trial(
            ex.markers,
            ex.plates,
            marker_map=m,
            static=ex.static,
            mass=ex.mass,
            height=ex.height,
            model=model,
            cutoff=6.0,
        )
        for model in ("lower-body", "whole-body")
    }
    low, whole = run["lower-body"], run["whole-body"]
    legs = [n for n in low.model.topology.driver_names if not n.startswith("pelvis")]
    assert len(legs) == 12 and set(legs) <= set(whole.model.topology.driver_names)
    for seg, L in low.subject["segment_lengths_m"].items():
        assert L == whole.subject["segment_lengths_m"][seg]
    for variant in VARIANTS:
        peak = max(np.abs(whole.dynamics[variant].column(n)).max() for n in legs)
        worst = max(np.abs(low.dynamics[variant].column(n) - whole.dynamics[variant].column(n)).max() for n in legs)
        assert worst <= (1e-4 if variant == "mass_orthogonal" else 1e-10) * peak, (variant, worst, peak)
    assert 1.2 <= min(low.checks["peak_plantarflexor_moment_nm_per_kg"].values())
    # The pelvis carrying the upper body rigidly costs the vertical residual little (measured 23 % vs 23 %).
    a, b = (r.checks["vertical_residual_force"]["peak_body_weight"] for r in (low, whole))
    assert abs(a - b) < 0.05


def test_gait_raw_through_the_default_command(tmp_path, capsys):
    gait_raw = tmp_path / "out"
    assert (
        main(
            [
                "analyze",
                "--markers",
                str(GAIT_RAW),
                "--forces",
                str(GAIT_RAW),
                "--mass",
                "56",
                "--height",
                "1.60",
                "--out",
                str(gait_raw),
            ]
        )
        == 0
    )
    said = capsys.readouterr().out
    assert "model: lower-body (bundled map 'plug-in-gait-lower' has pelvis and leg points but no trunk or arms" in said
    assert "heel_r: RHEE, in no frame (0–141) of" in said and "placed by its fallback" in said
    s = json.loads((gait_raw / "summary.json").read_text())
    assert s["subject"]["model"] == "lower-body" and s["convergence"]["all_converged"]
    assert s["max_constraint_violation"]["after_projection"] <= 1e-9 and not any(s["flagged_frames"].values())
    by_markers = {(c.plate, c.side) for c in c3d_walking("gait-raw").reactions.contacts}
    assert (
        {(p["plate"], p["foot"]) for p in s["checks"]["plates"]}
        == by_markers
        == {("plate 1", "left"), ("plate 2", "right")}
    )
    head = (gait_raw / "moments.csv").read_text().splitlines()[0]
    for side in "rl":
        for dof in (
            "hip_{}_adduction",
            "hip_{}_flexion",
            "hip_{}_rotation",
            "knee_{}_flexion",
            "knee_{}_rotation",
            "ankle_{}_dorsiflexion",
        ):
            assert dof.format(side) + " [N·m]" in head
    pf = s["checks"]["peak_plantarflexor_moment_nm_per_kg"]
    assert 1.2 <= pf["r"] <= 2.0 and 1.2 <= pf["l"] <= 2.0, pf
    # The residual over the trial holds the steps beside the plates; over the frames where every
    # stance foot is on a plate it is a residual again, and those frames lie within the plates' contacts.
    whole, on = s["checks"]["vertical_residual_force"], s["checks"]["vertical_residual_force_on_plates"]
    assert whole["peak_body_weight"] > 1.0 and on["peak_body_weight"] < 0.35
    first, last = (int(x) for x in on["frames"].split("–"))
    t = np.arange(s["frames"]) / 50.0
    contacts = [(p["t_start"], p["t_end"]) for p in s["checks"]["plates"]]
    assert min(a for a, _ in contacts) <= t[first] < t[last] <= max(b for _, b in contacts) and last - first > 30


def test_gait_raw_plantarflexor_is_the_ground_moment_about_the_ankle_axis():
    """At push-off the foot's own inertia is small: the ankle dorsiflexion driver's moment is
    (minus) the ground reaction's moment about the consistent ankle centre, on the consistent
    ankle axis, computed here with NumPy — within 3 % at each side's peak."""
    trial = read_c3d(GAIT_RAW)
    r = analyze_trial(
        trial.markers,
        [p.reactions for p in trial.plates],
        marker_map=builtin_map("plug-in-gait-lower"),
        mass=56.0,
        height=1.60,
        model="lower-body",
    )
    k = r.kinematics
    for s in "rl":
        force, moment = r.ground[s]
        ankle, axis = np.asarray(k.point(f"ankle_{s}")), np.asarray(k.point(f"ankle_axis_{s}"))
        about = np.sum((moment - np.cross(ankle, force)) * axis, axis=1)
        driver = np.asarray(r.dynamics["mass_orthogonal"].column(f"ankle_{s}_dorsiflexion"))
        i = int(np.argmin(driver))
        assert driver[i] < -50.0 and abs(driver[i] + about[i]) < 0.03 * abs(driver[i]), (s, driver[i], about[i])


def _cgm(path, processing):
    """gait-raw.c3d as a CGM-family file: SACR replaced by RPSI and LPSI 4 cm to either side of
    it (their mid-point is SACR), and a PROCESSING group."""
    c = ezc3d.c3d(str(GAIT_RAW))
    pts = c["data"]["points"]
    labels = list(c["parameters"]["POINT"]["LABELS"]["value"])
    i, left = labels.index("SACR"), pts[:3, labels.index("LASI")] - pts[:3, labels.index("RASI")]
    side = 40.0 * left / np.linalg.norm(left, axis=0)
    new = np.concatenate([pts, pts[:, i : i + 1]], axis=1)
    new[:3, i], new[:3, -1] = pts[:3, i] - side, pts[:3, i] + side
    c["data"]["points"] = new
    for key, v in c["data"]["meta_points"].items():
        c["data"]["meta_points"][key] = np.concatenate([v, v[:, i : i + 1]], axis=1)
    c["parameters"]["POINT"]["LABELS"]["value"] = labels[:i] + ["RPSI"] + labels[i + 1 :] + ["LPSI"]
    scale = c["parameters"]["ANALOG"]["SCALE"]["value"]
    scale[scale == 0] = 1.0  # unused channels; ezc3d cannot write a zero scale
    for name, value in processing.items():
        c.add_parameter("PROCESSING", name, value)
    c.write(str(path))
    return path


def test_cgm_style_c3d_needs_no_mass_height_or_map(tmp_path, capsys):
    path = _cgm(tmp_path / "cgm.c3d", {"Bodymass": 56.0, "Height": 1600.0} | WIDTHS)
    assert main(["analyze", "--markers", str(path), "--forces", str(path), "--out", str(tmp_path / "out")]) == 0
    said = capsys.readouterr().out
    assert "mass 56 kg from" in said and "height 1.6 m from" in said
    assert "pelvis_back: SACR, not in" in said and "knee_r: RKNE moved 52.5 mm medially (half RKneeWidth" in said
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (s["subject"]["mass_kg"], s["subject"]["height_m"], s["subject"]["model"]) == (56.0, 1.6, "lower-body")
    assert 1.2 <= min(s["checks"]["peak_plantarflexor_moment_nm_per_kg"].values()) <= 2.0
    # The knee and ankle centres half the widths from the lateral markers (the file without widths: the markers).
    trial = read_c3d(path).markers
    frames = (
        np.isfinite(trial.positions)
        .all(axis=2)[
            :,
            [
                trial.index(n)
                for n in (
                    "RASI",
                    "LASI",
                    "RPSI",
                    "LPSI",
                    "RKNE",
                    "LKNE",
                    "RANK",
                    "LANK",
                    "RTHI",
                    "LTHI",
                    "RTIB",
                    "LTIB",
                )
            ],
        ]
        .all(axis=1)
    )
    trial = replace(trial, positions=trial.positions[frames], t=trial.t[frames])
    m = builtin_map("plug-in-gait-lower")
    names = ["knee_r", "knee_l", "ankle_r", "ankle_l"]
    given = anatomical_points(m, trial, names=names).points
    lateral = anatomical_points(m, replace(trial, subject={}), names=names).points
    for n, width in zip(names, WIDTHS.values(), strict=True):
        np.testing.assert_array_equal(lateral[n], trial.marker(_marker(n)))
        np.testing.assert_allclose(np.linalg.norm(given[n] - lateral[n], axis=1), width / 2000.0, rtol=1e-12)


def _marker(point: str) -> str:
    joint, side = point.split("_")
    return side.upper() + {"knee": "KNE", "ankle": "ANK"}[joint]


def test_bad_input_is_named(tmp_path, capsys):
    """A fallback that cannot be built, a lower-body map without the pelvis's third point, a
    trial with neither SACR nor PSIS markers: each refused before any computing, naming the
    file, the point and the markers (and the frames where they are in none)."""
    raw = read_c3d(GAIT_RAW)
    plates = [p.reactions for p in raw.plates]
    pig = builtin_map("plug-in-gait-lower")
    rules = dict(pig.rules)
    no_foot = replace(rules["heel_r"].fallback, operands=(("RANK",), ("RFOO",), ("RKNE",)))  # RFOO: no such marker
    rules["heel_r"] = replace(rules["heel_r"], fallback=no_foot)
    with pytest.raises(
        MarkerMapError,
        match=r"point 'heel_r' cannot be built, nor its fallback\(s\): its definition "
        r"needs RHEE, in no frame \(0–141\) of .*gait-raw\.c3d; fallback 1 needs RFOO, not in ",
    ):
        analyze_trial(
            raw.markers, plates, marker_map=replace(pig, rules=rules), mass=56, height=1.6, model="lower-body"
        )
    no_lumbosacral = replace(pig, rules={n: r for n, r in pig.rules.items() if n != "lumbosacral"})
    with pytest.raises(MarkerMapError, match=r"does not define the lower-body model's point\(s\) lumbosacral"):
        analyze_trial(raw.markers, plates, marker_map=no_lumbosacral, mass=56, height=1.6, model="lower-body")
    no_back = replace(raw.markers, names=tuple("XXXX" if n == "SACR" else n for n in raw.markers.names))
    with pytest.raises(
        MarkerMapError,
        match=r"point 'pelvis_back' cannot be built, nor its fallback\(s\): its "
        r"definition needs SACR, not in .*gait-raw\.c3d; fallback 1 needs RPSI, LPSI, not in ",
    ):
        analyze_trial(no_back, plates, marker_map=pig, mass=56, height=1.6, model="lower-body")


def test_bmc_gait_through_the_lower_body():
    """BMC_Gait.c3d (Helen Hayes markers, repeated labels, wands in front of the segments, heel
    markers tracked): the lower-body model picked from the map, the plates where the file's foot
    markers put them, an adult's plantarflexor peak at the README's 70 kg."""
    trial = read_c3d(resources.files("gaitjax.examples") / "data" / "c3d" / "BMC_Gait.c3d")
    m = builtin_map("plug-in-gait-lower")
    assert default_model(m)[0] == "lower-body"
    r = analyze_trial(
        trial.markers, [p.reactions for p in trial.plates], marker_map=m, mass=70.0, height=1.75, model="lower-body"
    )
    s = r.summary()
    assert s["convergence"]["all_converged"] and not any(s["flagged_frames"].values())
    by_markers = {(c.plate, c.side) for c in c3d_walking("BMC_Gait").reactions.contacts}
    assert {(p["plate"], p["foot"]) for p in s["checks"]["plates"]} <= by_markers
    pf = s["checks"]["peak_plantarflexor_moment_nm_per_kg"]
    assert 1.2 <= pf["r"] <= 2.0 and 1.2 <= pf["l"] <= 2.0, pf
