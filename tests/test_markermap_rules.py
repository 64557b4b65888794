"""Marker-map fallbacks, `plane` and `medial` points, and the subject measurements of a C3D's
PROCESSING group: each against geometry computed here, and each error
naming the file, the point, the markers and the frames."""

from importlib import resources

import ezc3d
import numpy as np
import pytest

from gaitjax.io import MarkerTrial, read_c3d
from gaitjax.landmarks import MarkerMapError, anatomical_points, builtin_map, guess_marker_map, load_marker_map

C3D = resources.files("gaitjax.examples") / "data" / "c3d"
RNG = np.random.default_rng(15)


def _trial(markers: dict, source="lab.trc", subject=None):
    names = tuple(markers)
    positions = np.stack([markers[n] for n in names], axis=1)
    T = positions.shape[0]
    return MarkerTrial(names, positions, np.arange(T) / 100.0, 100.0, source, "+y", "m", subject=subject or {})


def _random(T=6):
    return {n: RNG.normal(size=(T, 3)) for n in ("A", "B", "C", "D", "E")}


def test_fallback_only_where_the_definition_cannot_be_built():
    m = load_marker_map({"points": {"p": {"markers": "A", "fallback": {"markers": ["B", "C"], "fallback": "D"}}}})
    data = _random()
    both = _trial(data)
    np.testing.assert_array_equal(anatomical_points(m, both).points["p"], data["A"])
    assert m.for_trial(both)[1] == ()
    no_a = _trial({n: v for n, v in data.items() if n != "A"})
    resolved, notes = m.for_trial(no_a)
    np.testing.assert_allclose(anatomical_points(m, no_a).points["p"], (data["B"] + data["C"]) / 2)
    assert resolved.rules["p"].fallback is None and "A, not in lab.trc; placed by its fallback" in notes[0]
    unseen = dict(data, A=np.full((6, 3), np.nan), C=np.full((6, 3), np.nan))  # A and C in no frame: D
    np.testing.assert_array_equal(anatomical_points(m, _trial(unseen)).points["p"], data["D"])
    partly = dict(data, A=np.where(np.arange(6)[:, None] < 3, np.nan, data["A"]))  # A seen: A (gaps are the caller's)
    assert m.for_trial(_trial(partly))[0].rules["p"].markers == ("A",)


def test_fallback_that_cannot_be_built_names_file_markers_and_frames():
    m = load_marker_map({"points": {"heel_r": {"markers": "RHEE", "fallback": ["RTOE", "RANK"]}}})
    trial = _trial({"RHEE": np.full((6, 3), np.nan), "RANK": np.ones((6, 3))}, source="gait.c3d")
    with pytest.raises(
        MarkerMapError,
        match=r"<dict>: point 'heel_r' cannot be built, nor its fallback\(s\): its "
        r"definition needs RHEE, in no frame \(0–5\) of gait\.c3d; fallback 1 needs RTOE, not in "
        r"gait\.c3d\. Add",
    ):
        anatomical_points(m, trial, names=["heel_r"])


def test_plane_point_is_at_its_coordinates_in_the_plane_of_three():
    m = load_marker_map({"points": {"p": {"plane": ["A", "B", ["C", "D"]], "at": [0.3, -0.7]}}})
    data = _random()
    p = anatomical_points(m, _trial(data)).points["p"]
    o, a, c = data["A"], data["B"], (data["C"] + data["D"]) / 2
    x = a - o
    L = np.linalg.norm(x, axis=1)
    rel = p - o
    np.testing.assert_allclose(np.sum(rel * x, axis=1) / L**2, 0.3, rtol=1e-12)  # along o → a
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1) / L, np.hypot(0.3, 0.7), rtol=1e-12)
    normal = np.cross(x, c - o)
    np.testing.assert_allclose(np.sum(rel * normal, axis=1), 0.0, atol=1e-12)  # in the plane
    towards = np.sum(np.cross(x, rel) * normal, axis=1)  # negative v: on the far side of o → a from c
    assert np.all(towards < 0)


def test_medial_point_is_half_the_width_from_the_lateral_marker():
    spec = {"medial": "KNE", "proximal": "hip", "wand": "THI", "width": "KneeWidth"}
    m = load_marker_map({"points": {"hip": "HJC", "knee": spec}})
    T = 5
    hip = np.tile([0.0, 0.9, 0.08], (T, 1)) + 0.01 * RNG.normal(size=(T, 3))
    kne = np.tile([0.02, 0.5, 0.14], (T, 1))  # right leg, lateral is +z
    thi = np.tile([0.0, 0.7, 0.19], (T, 1))
    data = {"HJC": hip, "KNE": kne, "THI": thi}
    with_width = _trial(data, source="s.c3d", subject={"KneeWidth": 104.0})
    knee = anatomical_points(m, with_width).points["knee"]
    d = knee - kne
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 0.052, rtol=1e-12)  # half the width
    np.testing.assert_allclose(np.sum(d * (kne - hip), axis=1), 0.0, atol=1e-12)  # across the thigh
    np.testing.assert_allclose(np.sum(d * np.cross(kne - hip, thi - hip), axis=1), 0.0, atol=1e-12)  # wand plane
    assert np.all(d[:, 2] < 0)  # medial: away from the lateral wand
    assert "knee: KNE moved 52 mm medially (half KneeWidth, s.c3d)" in m.for_trial(with_width)[1]
    without = _trial(data, source="s.c3d")
    np.testing.assert_array_equal(anatomical_points(m, without).points["knee"], kne)
    assert "no KneeWidth in s.c3d; the lateral marker KNE itself" in m.for_trial(without)[1][0]
    fixed = load_marker_map({"points": {"hip": "HJC", "knee": dict(spec, width=104)}})
    np.testing.assert_allclose(anatomical_points(fixed, without).points["knee"], knee, atol=1e-15)
    radius = load_marker_map({"points": {"hip": "HJC", "knee": dict(spec, diameter="MarkerDiameter")}})
    both = _trial(data, source="s.c3d", subject={"KneeWidth": 104.0, "MarkerDiameter": 14.0})
    d14 = anatomical_points(radius, both).points["knee"] - kne
    np.testing.assert_allclose(d14, d * (104.0 + 14.0) / 104.0, atol=1e-15)  # Plug-in Gait's (width + diameter) / 2
    assert "KNE moved 59 mm medially (half KneeWidth and half MarkerDiameter, s.c3d)" in radius.for_trial(both)[1][0]
    assert "no MarkerDiameter in s.c3d: the marker's radius is not added" in radius.for_trial(with_width)[1][0]
    with pytest.raises(MarkerMapError, match=r"s\.c3d: KneeWidth is 0\.104; a joint width in mm is expected"):
        anatomical_points(m, _trial(data, source="s.c3d", subject={"KneeWidth": 0.104}))
    with pytest.raises(MarkerMapError, match=r"points\.knee\.width: expected a subject measurement's name"):
        load_marker_map({"points": {"hip": "HJC", "knee": dict(spec, width=1e4)}})
    with pytest.raises(MarkerMapError, match=r"points\.knee: a 'medial' point needs .*missing: \['wand'\]"):
        load_marker_map({"points": {"knee": {"medial": "KNE", "proximal": "hip", "width": 100}}})


def test_processing_group_gives_the_subject_measurements(tmp_path):
    """gait-raw.c3d with a PROCESSING group written by ezc3d: the numbers come back by name,
    and the zeros Plug-in Gait writes for what was not measured are left out."""
    c = ezc3d.c3d(str(C3D / "gait-raw.c3d"))
    scale = c["parameters"]["ANALOG"]["SCALE"]["value"]
    scale[scale == 0] = 1.0  # unused channels; ezc3d cannot write a zero scale
    for name, value in (("Bodymass", 61.5), ("Height", 1705.0), ("RKneeWidth", 102.0), ("LKneeWidth", 0.0)):
        c.add_parameter("PROCESSING", name, value)
    c.write(str(tmp_path / "p.c3d"))
    assert read_c3d(tmp_path / "p.c3d").markers.subject == {"Bodymass": 61.5, "Height": 1705.0, "RKneeWidth": 102.0}
    assert read_c3d(C3D / "gait-raw.c3d").markers.subject == {}


def test_psis_instead_of_the_sacrum():
    """The Plug-in-Gait map on gait-raw.c3d and on a copy whose SACR is replaced by PSIS markers
    4 cm to either side of it (the CGM family's): both are guessed, and the hips are the same."""
    trial = read_c3d(C3D / "gait-raw.c3d").markers
    assert guess_marker_map(trial).name == builtin_map("plug-in-gait-lower").name
    i = trial.index("SACR")
    left = trial.marker("LASI") - trial.marker("RASI")
    side = 0.04 * left / np.linalg.norm(left, axis=1, keepdims=True)
    sacr = trial.positions[:, i]
    positions = np.concatenate(
        [np.delete(trial.positions, i, axis=1), (sacr + side)[:, None], (sacr - side)[:, None]], axis=1
    )
    names = tuple(n for n in trial.names if n != "SACR") + ("LPSI", "RPSI")
    cgm = MarkerTrial(names, positions, trial.t, trial.rate, "cgm.c3d", trial.up, trial.units)
    m = guess_marker_map(cgm)
    assert m.name == builtin_map("plug-in-gait-lower").name
    frames = np.isfinite(positions).all(axis=2)[:, [names.index(n) for n in ("RASI", "LASI", "LPSI")]].all(axis=1)
    ok = lambda t: MarkerTrial(t.names, t.positions[frames], t.t[frames], t.rate, t.source, t.up, t.units)  # noqa: E731
    a = anatomical_points(m, ok(trial), names=["hip_r", "hip_l", "lumbosacral"]).points
    b = anatomical_points(m, ok(cgm), names=["hip_r", "hip_l", "lumbosacral"]).points
    for n in a:
        np.testing.assert_allclose(b[n], a[n], atol=1e-12)
    assert "pelvis_back: SACR, not in cgm.c3d; placed by its fallback (centroid of RPSI, LPSI)" in m.for_trial(cgm)[1]
