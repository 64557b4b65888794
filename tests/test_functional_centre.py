"""SCoRE (Ehrig et al. 2006): the functional hip centre of synthetic motion about a known centre —
a pelvis cluster moving freely and a thigh cluster turning about a point fixed in the pelvis."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gaitjax.io.trial import MarkerTrial
from gaitjax.landmarks import (
    Cluster,
    FunctionalCentreError,
    MarkerMapError,
    anatomical_points,
    compare_hip_centres,
    functional_centre,
    hip_centre,
    load_marker_map,
    pelvis_frame,
)
from gaitjax.testing import cardan_matrix

CENTRE = np.array([-0.05, -0.08, 0.09])  # the hip in the pelvis cluster's reference (m)
PELVIS = np.array([[0.02, 0.03, 0.128], [0.02, 0.03, -0.128], [-0.16, 0.04, 0.0]])  # ASIS r, l, sacrum
THIGH = np.array([[0.05, -0.15, 0.12], [0.09, -0.25, 0.08], [0.02, -0.32, 0.14]])  # on the thigh, near the hip


def _rotations(angles):
    """``R_z(α) R_x(β) R_y(γ)`` of each row of `angles` `(T, 3)`, one vmapped call."""
    return np.asarray(jax.vmap(lambda a: cardan_matrix(a, (2, 0, 1)))(jnp.asarray(angles)))


def _motion(flexion, adduction, rotation, T=200, seed=0):
    """Markers `(T, 3, 3)` of both clusters: the pelvis walking and swaying, the thigh turning by
    the given amplitudes (rad) about ``CENTRE`` in the pelvis."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 2.0, T)
    sway = np.stack([0.05 * np.sin(2 * np.pi * s + p) for p in rng.uniform(0, 2 * np.pi, 3)], axis=1)
    P = _rotations(sway)
    d = np.stack([1.2 * s, 0.9 + 0.02 * np.sin(4 * np.pi * s), 0.01 * s], axis=1)
    joint = np.stack(
        [
            flexion * np.sin(2 * np.pi * s),
            adduction * np.sin(2 * np.pi * s + 1.0),
            rotation * np.sin(4 * np.pi * s + 2.0),
        ],
        axis=1,
    )
    J = _rotations(joint)
    pelvis = np.einsum("tij,mj->tmi", P, PELVIS) + d[:, None]
    thigh_local = CENTRE + np.einsum("tij,mj->tmi", J, THIGH - CENTRE)  # in the pelvis
    thigh = np.einsum("tij,tmj->tmi", P, thigh_local) + d[:, None]
    centre = np.einsum("tij,j->ti", P, CENTRE) + d
    return pelvis, thigh, centre


@pytest.mark.parametrize("rom", [(0.6, 0.4, 0.3), (0.35, 0.07, 0.08)], ids=["star-arc", "walking"])
def test_recovers_a_known_centre_without_noise(rom):
    pelvis, thigh, centre = _motion(*rom)
    fc = functional_centre(pelvis[0], pelvis, thigh[0], thigh, what="the right hip")
    assert np.abs(fc.centre - centre).max() < 1e-9  # within 1 mm, and to rounding
    np.testing.assert_allclose(fc.local_a, centre[0], atol=1e-9)  # the reference is frame 0
    assert fc.rms < 1e-9
    # The pelvis estimate carried by its cluster through another trial is the same centre.
    other_p, _, other_c = _motion(*rom, seed=3)
    tracked, _ = Cluster(("R.ASIS", "L.ASIS", "V.Sacral"), pelvis[0], fc.local_a).track(other_p)
    assert np.abs(tracked - other_c).max() < 1e-9


def test_noise_of_one_millimetre():
    pelvis, thigh, centre = _motion(0.6, 0.4, 0.3)
    rng = np.random.default_rng(7)
    fc = functional_centre(
        pelvis[0], pelvis + rng.normal(0, 1e-3, pelvis.shape), thigh[0], thigh + rng.normal(0, 1e-3, thigh.shape)
    )
    assert np.sqrt(np.mean(np.sum((fc.centre - centre) ** 2, axis=1))) < 3e-3


def test_a_hinge_motion_is_refused():
    pelvis, thigh, _ = _motion(0.6, 0.0, 0.0)
    with pytest.raises(FunctionalCentreError, match="the right hip turns about one axis only.*star-arc"):
        functional_centre(pelvis[0], pelvis, thigh[0], thigh, what="the right hip")


# ------------------------------------------------------------------ through a marker map
def _trial(markers: dict, source="synthetic.trc"):
    names = tuple(markers)
    positions = np.stack([markers[n] for n in names], axis=1)
    T = positions.shape[0]
    return MarkerTrial(names, positions, np.arange(T) / 100.0, 100.0, source, "+y", "m")


def _lab_trial(rom, seed=0):
    pelvis, thigh, centre = _motion(*rom, seed=seed)
    names = ("RASI", "LASI", "SACR", "T1", "T2", "T3")
    return _trial(dict(zip(names, np.concatenate([pelvis, thigh], axis=1).transpose(1, 0, 2), strict=True))), centre


MAP = {
    "points": {
        "hip_r": {"hip": "harrington", "asis": ["RASI", "LASI"], "sacrum": "SACR"},
        "knee_r": {"markers": ["T3"], "cluster": ["T1", "T2", "T3"]},
    }
}


def test_a_map_point_by_score_and_the_distances_between_estimators():
    trial, centre = _lab_trial((0.6, 0.4, 0.3))
    mm = load_marker_map(MAP)
    lm = anatomical_points(mm, trial, names=["hip_r"], hip_method="score")  # thigh: the knee's cluster
    assert np.abs(lm.points["hip_r"] - centre).max() < 1e-9
    assert lm.functional["hip_r"].rms < 1e-9
    # A range-of-motion trial fits the centre; the movement trial only carries it.
    walk, walk_centre = _lab_trial((0.0, 0.0, 0.0), seed=4)  # the thigh still on the pelvis: no functional fit
    lm = anatomical_points(mm, walk, names=["hip_r"], hip_method="score", functional=trial)
    assert np.abs(lm.points["hip_r"] - walk_centre).max() < 1e-9
    # Distances between estimators, against the estimators evaluated directly.
    d = compare_hip_centres(mm, trial)["hip_r"]
    m = trial.positions
    by = {k: hip_centre(k, "r", m[:, 0], m[:, 1], m[:, 2]) for k in ("harrington", "bell")}
    dist = lambda a, b: 1e3 * np.mean(np.linalg.norm(a - b, axis=1))  # noqa: E731
    assert d["harrington_to_score_mm"] == pytest.approx(dist(centre, by["harrington"]))
    assert d["harrington_to_bell_mm"] == pytest.approx(dist(by["bell"], by["harrington"]))
    R = pelvis_frame(m[:, 0], m[:, 1], m[:, 2])[0]
    local = 1e3 * np.einsum("tji,tj->ti", R, centre - by["bell"]).mean(axis=0)
    np.testing.assert_allclose(d["score_minus_bell_pelvis_mm"], local, atol=1e-6)
    assert d["score_spread"] > 0.1


def test_score_errors_name_the_point_and_the_fix():
    trial, _ = _lab_trial((0.6, 0.0, 0.0))
    with pytest.raises(FunctionalCentreError, match="points.hip_r: the motion of the thigh .T1, T2, T3. on the pelvis"):
        anatomical_points(load_marker_map(MAP), trial, names=["hip_r"], hip_method="score")
    bare = {"points": {"hip_r": MAP["points"]["hip_r"]}}
    with pytest.raises(MarkerMapError, match="hip_r: a functional hip centre .score. needs markers on the thigh"):
        anatomical_points(load_marker_map(bare), trial, names=["hip_r"], hip_method="score")
    wrong = {"points": {"hip_r": MAP["points"]["hip_r"] | {"thigh": ["T1", "T2", "T3"]}}}
    with pytest.raises(MarkerMapError, match="thigh: give at least 3 thigh markers, and only with hip = 'score'"):
        load_marker_map(wrong)
    assert "score_unavailable" in compare_hip_centres(load_marker_map(bare), trial)["hip_r"]
