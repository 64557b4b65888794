"""The hip moment of the bundled walking trial against an independent bottom-up Newton–Euler of
each leg, written here in NumPy from the same consistent kinematics, inertia and ground
reactions: segment angular velocities and accelerations from the rigid-body relations of each
body's points (``ḋ = ω × d``, ``d̈ = ω̇ × d + ω × (ω × d)``), then foot → shank → thigh."""

import json

import numpy as np
import pytest

from gaitjax.dynamics.jcs import leg_joint_moments
from gaitjax.examples import walking_example

GRAVITY = np.array([0.0, -9.81, 0.0])
VARIANT = "mass_orthogonal"


@pytest.fixture(scope="module")
def walking():
    return walking_example().analyze()


def _skew(v):
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], -1),
            np.stack([v[..., 2], z, -v[..., 0]], -1),
            np.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _body_motion(result, body):
    """Frame `(T, 3, 3)`, origin, ``ω``, ``ω̇`` `(T, 3)` of a body of the whole-body model."""
    k, topo = result.variants[VARIANT], result.model.topology
    b = topo.bodies[[x.name for x in topo.bodies].index(body)]
    pts = [[np.asarray(k.point(topo.slot_names[s], d)) for d in range(3)] for s in b.points]
    vec = [np.asarray(k.point(topo.slot_names[b.vector], d)) for d in range(3)]
    second = [p - q for p, q in zip(pts[2], pts[0], strict=True)] if b.kind == "3p1v" else vec
    d = [p - q for p, q in zip(pts[1], pts[0], strict=True)]
    A = -np.concatenate([_skew(d[0]), _skew(second[0])], axis=1)  # ḋ = ω × d = −[d]× ω
    AtA = np.einsum("tki,tkj->tij", A, A)

    def solve(rhs):  # the least-squares ω (or ω̇) of the two relations, exact for rigid bodies
        return np.linalg.solve(AtA, np.einsum("tki,tk->ti", A, rhs)[..., None])[..., 0]

    w = solve(np.concatenate([d[1], second[1]], axis=1))
    cent = lambda x: np.cross(w, np.cross(w, x))  # noqa: E731
    wd = solve(np.concatenate([d[2] - cent(d[0]), second[2] - cent(second[0])], axis=1))
    ex = _unit(d[0])
    ez = _unit(np.cross(d[0], second[0]))
    R = np.stack([ex, np.cross(ez, ex), ez], axis=-1)  # the body frame of gaitjax.dynamics.inertia
    return R, pts[0][0], w, wd


def _bottom_up(result, side):
    """Net moments `(T, 3)` of the proximal on the distal segment about the ankle, knee and hip."""
    k, topo = result.variants[VARIANT], result.model.topology
    names = [x.name for x in topo.bodies]
    F_grf, N_grf = (np.asarray(a) for a in result.ground[side])  # force, its moment about the lab origin
    F, M, at = -F_grf, -N_grf, np.zeros(3)  # what the distal part needs, minus what the ground gives
    out = {}
    for joint, bodies in (
        ("ankle", ["foot"]),
        ("knee", ["shank_{s}_2", "shank_{s}_1"]),
        ("hip", ["thigh_{s}_2", "thigh_{s}_1"]),
    ):
        for body in (n.format(s=side) if "{s}" in n else f"{n}_{side}" for n in bodies):
            i = names.index(body)
            R, o, w, wd = _body_motion(result, body)
            r = o + np.einsum("tij,j->ti", R, np.asarray(result.inertia.com[i]))
            a0 = np.asarray(k.point(topo.slot_names[topo.bodies[i].points[0]], 2))
            aG = a0 + np.cross(wd, r - o) + np.cross(w, np.cross(w, r - o))
            I = np.einsum("tij,jk,tlk->til", R, np.asarray(result.inertia.inertia[i]), R)
            m = float(result.inertia.mass[i])
            Fi = m * (aG - GRAVITY)
            F = F + Fi
            M = M + np.cross(r - at, Fi) + np.einsum("tij,tj->ti", I, wd) + np.cross(w, np.einsum("tij,tj->ti", I, w))
        c = np.asarray(k.point(f"{joint}_{side}"))
        out[joint] = M - np.cross(c - at, F)  # moments about the lab origin so far → about the joint
    return out


@pytest.mark.slow
@pytest.mark.parametrize("side", ["r", "l"])
def test_hip_knee_ankle_moments_against_a_numpy_newton_euler(walking, side):
    ne = _bottom_up(walking, side)
    d = walking.dynamics[VARIANT]
    for joint, M in ne.items():
        ours = np.stack([d.column(f"reaction_moment/{joint}_{side}/{a}") for a in "xyz"], axis=1)
        np.testing.assert_allclose(ours, M, rtol=0, atol=1e-6 * np.abs(M).max())
    # The hip's JCS flexion is about the pelvis's z (OpenSim's hip_flexion axis) ...
    k = walking.variants[VARIANT]
    points = {n: np.asarray(k.point(n)) for n in k.topology.slot_names}
    pelvis_z = points["hip_r"] - points["hip_l"]
    pelvis_z /= np.linalg.norm(pelvis_z, axis=1, keepdims=True)
    jcs = leg_joint_moments(points, ne, side)
    np.testing.assert_allclose(jcs[f"hip_{side}_flexion_jcs"], np.sum(ne["hip"] * pelvis_z, axis=1), atol=1e-9)
    # ... and every JCS column has the sense of the model's own driver about a nearby axis (the
    # universal hip's floating flexion axis, the thigh's axis, the hinges' axes): the signs agree.
    for column, driver in (
        ("hip_{s}_flexion", "hip_{s}_flexion"),
        ("hip_{s}_adduction", "hip_{s}_adduction"),
        ("hip_{s}_internal_rotation", "hip_{s}_rotation"),
        ("knee_{s}_flexion", "knee_{s}_flexion"),
        ("ankle_{s}_dorsiflexion", "ankle_{s}_dorsiflexion"),
    ):
        a, b = jcs[column.format(s=side) + "_jcs"], d.column(driver.format(s=side))
        assert np.sqrt(np.mean((a - b) ** 2)) < 0.05 * np.abs(a).max(), column


@pytest.mark.slow
def test_moments_jcs_csv_and_the_hip_centres_in_the_summary(walking, tmp_path):
    from gaitjax.io import read_csv
    from gaitjax.report import write_outputs

    write_outputs(walking, tmp_path)
    table = read_csv(tmp_path / "moments_jcs.csv")
    col = {n: table.values[:, i] for i, n in enumerate(table.names)}
    assert table.units[table.names.index("hip_r_flexion_jcs")] == "N·m"
    assert table.units[table.names.index("hip_r_flexion_jcs_per_kg")] == "N·m/kg"
    k = walking.variants[VARIANT]
    points = {n: np.asarray(k.point(n)) for n in k.topology.slot_names}
    for side in "rl":
        expected = leg_joint_moments(points, _bottom_up(walking, side), side, mass=72.6)
        for name, v in expected.items():
            np.testing.assert_allclose(col[name], v, rtol=1e-9, atol=1e-6 * np.abs(v).max(), err_msg=name)
    hips = json.loads((tmp_path / "summary.json").read_text())["subject"]["hip_centres"]
    assert hips["method"] == {"hip_r": "harrington", "hip_l": "harrington"}
    # Bell's hips from a second run of the pipeline lie as far from Harrington's as the summary says.
    bell = walking_example().analyze(hip_centre="bell")
    for name in ("hip_r", "hip_l"):
        moved = 1e3 * np.mean(np.linalg.norm(bell.points[name] - walking.points[name], axis=1))
        assert hips["between_methods"][name]["harrington_to_bell_mm"] == pytest.approx(moved, rel=1e-9)
    assert bell.summary()["subject"]["hip_centres"]["method"]["hip_r"] == "bell"


@pytest.mark.slow
def test_cli_functional_hip_from_a_trial_without_hip_motion_is_refused(tmp_path, capsys):
    """`--hip-centre score --hip-trial` with the standing trial: the thigh does not turn on the
    pelvis, so SCoRE has no centre to find; the run stops naming the point and the fix."""
    from importlib import resources

    from gaitjax.cli import main

    data = resources.files("gaitjax.examples") / "data" / "opensim_subject01"
    with resources.as_file(data / "subject01_static.trc") as static:
        code = main(
            [
                "analyze",
                "--example",
                "walking",
                "--hip-centre",
                "score",
                "--hip-trial",
                str(static),
                "--out",
                str(tmp_path),
            ]
        )
    assert code == 2
    err = capsys.readouterr().err
    assert "points.hip_r" in err and "subject01_static.trc" in err and "range-of-motion trial" in err
