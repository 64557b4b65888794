"""Every solve checks its own result per frame (docs/method.md §12).

Each silent case is built from independent truth — a pose made degenerate by construction, a
linkage at its toggle, positions known to be off the constraints, the same trial in another
unit — and must raise naming the frames, or come back flagged with ``throw=False``, while the
regular frames stay unflagged and unchanged."""

import jax.numpy as jnp
import numpy as np
import optax
import pytest
from conftest import as_data, exact_trial

import gaitjax
from gaitjax import FlaggedFramesError, ProjectionError, fitting
from gaitjax.dynamics import BodyInertia, inverse_dynamics, mass_orthogonal_kinematics
from gaitjax.kinematics import CHECK_TOL, SINGULAR, Kinematics, row_scales
from gaitjax.kinematics.solve import block_inverses
from gaitjax.testing.models import double_pendulum, four_bar, smooth_motion
from gaitjax.testing.oracle import exact_kinematics, random_inertia


# ---------------------------------------------------------------------- a degenerate frame
@pytest.fixture(scope="module")
def degenerate_pendulum():
    """The double pendulum's exact kinematics, with frame 2's ``u₂`` turned along link 2's own
    joint axis ``p₁ → c₁``: then ``|u₂|² = 1`` and ``u₂·(c₁ − p₁) = const`` have parallel
    gradients on ``u₂``, and link 2's block of ``Φ_q`` is singular (rank 2 of 3)."""
    tree = double_pendulum()
    topo = tree.topology
    t = np.linspace(0, 0.1, 5)
    kin = exact_kinematics(tree, lambda s: jnp.asarray(tree.offsets) + 0.1 * s, t)
    q = np.array(kin.q).reshape(len(t), -1, 3)
    axis = q[2, topo.slot("c1")] - q[2, topo.slot("p1")]
    q[2, topo.slot("u2")] = axis / np.linalg.norm(axis)
    bad = Kinematics(topo, kin.t, q.reshape(len(t), -1), kin.qd, kin.qdd)
    return tree, kin, bad, random_inertia(topo, seed=0)


@pytest.mark.parametrize("method", ["tree", "dense"])
def test_degenerate_frame_raises_or_is_flagged(degenerate_pendulum, method):
    """Before: the tree path returned finite wrong moments (residual 0.43), the dense path all
    zeros (residual 53), both unflagged."""
    tree, kin, bad, inertia = degenerate_pendulum
    with pytest.raises(FlaggedFramesError, match=r"inverse_dynamics: .*near singular at frames 2 \(of 5;.*joint j2"):
        inverse_dynamics(tree.model, inertia, bad, method=method)
    res = inverse_dynamics(tree.model, inertia, bad, method=method, throw=False)
    np.testing.assert_array_equal(res.flagged, [False, False, True, False, False])
    assert res.issues and "throw" not in res.issues[0]
    exact = inverse_dynamics(tree.model, inertia, kin, method=method)  # the regular frames: unchanged, clean
    assert not exact.flagged.any() and exact.issues == ()
    keep = [0, 1, 3, 4]
    np.testing.assert_allclose(res.moment[keep], exact.moment[keep], rtol=1e-12, atol=1e-12)
    assert float(np.max(exact.error)) < 1e-3 * CHECK_TOL


# ---------------------------------------------------------------------- singular blocks
def test_block_pivots_are_those_of_the_scaled_block():
    """Analytic blocks: rows ``(1, 0, 0)``, ``(1, δ, 0)``, ``(0, 0, 1)`` (two rows δ apart:
    singular at δ = 0) have smallest pivot δ, and a row scaled by any factor (a row in other
    units) changes nothing; the same block with its point columns in mm (÷ 1000) and ℓ in mm
    (× 1000) has the same pivots; inverses are exact."""
    for delta in (1e-1, 1e-6, 0.0):
        D = jnp.array([[[1.0, 0, 0], [1.0, delta, 0], [0, 0, 1.0]]]) * jnp.array([1.0, 1e4, 1e-3])[:, None]
        inv, piv = block_inverses(D, np.zeros((1, 3), bool), jnp.ones(()))
        assert float(piv[0]) == pytest.approx(delta, abs=1e-18)
        if delta:
            np.testing.assert_allclose(inv[0] @ D[0], np.eye(3), atol=1e-14 / delta)  # κ ε, κ ≈ 1/δ
    rng = np.random.default_rng(0)
    A = jnp.asarray(rng.standard_normal((4, 6, 6)))
    points = np.array([[True] * 3 + [False] * 3] * 4)
    inv_m, piv_m = block_inverses(A, points, jnp.asarray(0.4))
    A_mm = A * jnp.where(points, 1e-3, 1.0)[:, None, :] * 1e3  # rows of m² → mm², point columns m → mm
    inv_mm, piv_mm = block_inverses(A_mm, points, jnp.asarray(400.0))
    np.testing.assert_allclose(piv_mm, piv_m, rtol=1e-12)
    np.testing.assert_allclose(np.einsum("bij,bjk->bik", inv_m, A), np.broadcast_to(np.eye(6), A.shape), atol=1e-9)


def toggle_four_bar():
    """A four-bar whose coupler and rocker are collinear at crank angle π (``B + C = A + D``):
    there the loop's Jacobian loses rank (a change point), elsewhere it is regular."""
    A, B, C, D = 0.1, 0.2, 0.25, 0.35
    topo = four_bar()

    def pose(angle):
        pb = A * np.array([np.cos(angle), np.sin(angle), 0.0])
        bd = np.array([D, 0.0, 0.0]) - pb
        e = np.linalg.norm(bd)
        psi = np.arccos(np.clip((B**2 + e**2 - C**2) / (2 * B * e), -1.0, 1.0))
        ux, uy = bd[:2] / e
        pc = pb + B * np.array([ux * np.cos(psi) - uy * np.sin(psi), ux * np.sin(psi) + uy * np.cos(psi), 0.0])
        return {
            "a": np.zeros(3),
            "d": np.array([D, 0, 0]),
            "g": np.array([0.0, 0.2, 0.0]),
            "b": pb,
            "c": pc,
            "z": np.array([0.0, 0.0, 1.0]),
        }

    return topo, pose


def test_a_linkage_at_its_toggle_is_flagged_on_the_dense_path():
    """Before: the dense path's pinv dropped the lost direction silently (q̇ finite, unflagged)."""
    topo, pose = toggle_four_bar()
    angles = np.pi + np.array([-0.6, -0.3, 0.0, 0.3, 0.6])
    t = np.arange(5) / 10.0
    points = {n: np.stack([pose(a)[n] for a in angles]) for n in topo.slot_names}
    model = gaitjax.model_from_coordinates(topo, np.stack([pose(np.pi / 2)[n] for n in topo.slot_names]))
    with pytest.raises(ProjectionError, match=r"near singular at frames 2 \(of 5"):
        gaitjax.consistent_kinematics(model, points, t)
    sol = gaitjax.consistent_kinematics(model, points, t, throw=False)
    np.testing.assert_array_equal(sol.flagged, [False, False, True, False, False])
    assert float(np.min(sol.pivot[2])) < SINGULAR < float(np.min(np.delete(sol.pivot, 2, axis=0)))


# ---------------------------------------------------------------------- the mass-orthogonal stage's input
@pytest.fixture(scope="module")
def noisy_humanoid(body33):
    t = np.arange(40) / 100.0
    X = exact_trial(body33, smooth_motion(body33, seed=2), t)
    data = as_data(body33, X, noise=0.003, seed=3)
    model = gaitjax.calibrate(body33.topology, data, t)
    return model, data, t, random_inertia(body33.topology, seed=1)


def test_positions_off_the_constraints_are_refused(noisy_humanoid):
    """Before: spline_kinematics' measured positions went through and came back as mass-orthogonal kinematics."""
    model, data, t, inertia = noisy_humanoid
    measured = gaitjax.spline_kinematics(model.topology, data, t)
    with pytest.raises(FlaggedFramesError, match=r"positions are off the rigid-body constraints at frames 0–39 \("):
        mass_orthogonal_kinematics(model, inertia, measured, measured)
    flagged = mass_orthogonal_kinematics(model, inertia, measured, measured, throw=False)
    assert flagged.flagged.all() and float(np.min(flagged.input_error)) > 1e-5  # markers' error over a segment
    consistent = gaitjax.consistent_kinematics(model, data, t)
    ok = mass_orthogonal_kinematics(model, inertia, consistent, measured)
    assert not ok.flagged.any() and not consistent.flagged.any()
    assert float(np.max(ok.input_error)) <= 1e-12 and float(np.max(ok.velocity_error)) < 1e-3 * CHECK_TOL


# ---------------------------------------------------------------------- metres and millimetres
def test_the_same_trial_in_millimetres_gives_the_same_moments(noisy_humanoid):
    """Lengths × k (k = 1000: m → mm) with the masses kept: the model, the data, the centres of
    mass and gravity scale by k, inertia tensors by k², so forces come out in kg·mm/s² (× k) and
    moments in kg·mm²/s² (× k²); angles and the frames' checks are unchanged.

    Before: the absolute Newton tolerance 10⁻¹² on rows of mm² was below their rounding (10⁻¹¹
    for 400 mm segments), and the millimetre trial did not converge."""
    model, data, t, inertia = noisy_humanoid
    k = 1e3
    topo = model.topology
    vectors = set(topo.vector_names)
    data_mm = {n: x if n in vectors else k * x for n, x in data.items()}
    model_mm = gaitjax.calibrate(topo, data_mm, t)
    np.testing.assert_allclose(model_mm.lengths, k * np.asarray(model.lengths), rtol=1e-12)
    np.testing.assert_allclose(
        row_scales(model_mm)[: len(topo.dot_rows)] / row_scales(model)[: len(topo.dot_rows)],
        np.where(topo.dot_arrays["length_v"] >= 0, k, 1.0) * np.where(topo.dot_arrays["length_w"] >= 0, k, 1.0),
        rtol=1e-12,
    )
    inertia_mm = BodyInertia(inertia.mass, k * np.asarray(inertia.com), k**2 * np.asarray(inertia.inertia))
    out = {}
    runs = {"m": (model, data, inertia, 9.81), "mm": (model_mm, data_mm, inertia_mm, 9.81 * k)}
    for name, (m, d, i, g) in runs.items():
        kin = gaitjax.consistent_kinematics(m, d, t)
        measured = gaitjax.spline_kinematics(topo, d, t)
        mo = mass_orthogonal_kinematics(m, i, kin, measured)
        out[name] = (kin, inverse_dynamics(m, i, mo, gravity=(0.0, -g, 0.0)))
    (kin_m, res_m), (kin_mm, res_mm) = out["m"], out["mm"]
    np.testing.assert_array_equal(kin_mm.iterations, kin_m.iterations)
    np.testing.assert_allclose(kin_mm.phi_relative, kin_m.phi_relative, atol=1e-13)
    position = np.array([d.kind == "position" for d in topo.drivers])
    factor = np.where(position, k, k**2)
    scale = float(np.max(np.abs(res_m.moment), axis=0).max())
    np.testing.assert_allclose(res_mm.moment / factor, res_m.moment, rtol=0, atol=1e-9 * scale)
    # Partial pivoting may pick another of two rows that tie to rounding: pivots agree to a few %.
    np.testing.assert_allclose(res_mm.pivot, res_m.pivot, rtol=0.05)
    assert not (kin_m.flagged.any() or kin_mm.flagged.any() or res_m.flagged.any() or res_mm.flagged.any())


# ---------------------------------------------------------------------- fit
@pytest.fixture(scope="module")
def pendulum_problem():
    tree = double_pendulum()
    t = np.arange(12) / 50.0
    X = exact_trial(tree, smooth_motion(tree, amplitude=0.6, seed=3), t)
    trial = fitting.make_trial(tree.topology, as_data(tree, X, noise=0.002, seed=4), t)
    return tree, trial


def test_fit_refuses_a_start_where_the_projection_does_not_converge(pendulum_problem):
    tree, trial = pendulum_problem
    problem = fitting.fit_problem(tree.model, [trial], free=("lengths",), max_iter=1)
    for run in (fitting.fit, fitting.fit_least_squares):
        with pytest.raises(ProjectionError, match=r"does not converge at the starting parameters .* raise max_iter"):
            run(problem, steps=3)


def test_fit_stops_at_a_step_the_projection_cannot_reach(pendulum_problem):
    """A step that moves the lengths to where Newton needs more than `max_iter` iterations:
    the fit stops there, keeps the best parameters before it and says why."""
    tree, trial = pendulum_problem
    problem = fitting.fit_problem(tree.model, [trial], free=("lengths",), max_iter=4)
    wide = problem.bounds(lengths=(0.1, 10.0))
    report = fitting.fit(problem, optimizer=optax.sgd(-300.0), steps=10, bounds=wide)  # ascent, far
    assert report.status == "projection" and not report.converged
    assert "projection does not converge" in report.message
    assert np.isfinite(report.history).all() and len(report.projected) == report.steps
    kept = problem.evaluate(report.params)[0]
    assert float(np.max(kept["phi_max"])) <= problem.tol  # the parameters kept are ones the projection reaches


# ---------------------------------------------------------------------- the pipeline lists flagged frames
def test_pipeline_lists_flagged_frames_in_the_summary_and_on_stdout(tmp_path, monkeypatch, capsys):
    """The ISB running example with the non-consistent variant's frame 40 made degenerate (the
    shank's unit vector turned along the shank): that variant's inverse dynamics flags frame 40
    alone, `summary.json` lists it, and ``gaitjax analyze`` prints the warning; every other
    solve stays clean."""
    from gaitjax.cli import main
    from gaitjax.pipeline import variants

    def degenerate(topology, points, t):
        kin = gaitjax.spline_kinematics(topology, points, t)
        q = np.array(kin.q).reshape(len(t), -1, 3)
        shank = topology.bodies[[b.name for b in topology.bodies].index("shank_r")]
        axis = q[40, shank.points[1]] - q[40, shank.points[0]]
        q[40, shank.vector] = axis / np.linalg.norm(axis)
        return Kinematics(topology, kin.t, q.reshape(len(t), -1), kin.qd, kin.qdd)

    monkeypatch.setattr(variants, "spline_kinematics", degenerate)
    assert main(["analyze", "--example", "isb-running", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    summary = __import__("json").loads((tmp_path / "summary.json").read_text())
    flagged = summary["flagged_frames"]
    assert flagged.pop("inverse_dynamics (nonconsistent)") == "40" and not any(flagged.values())
    (warning,) = summary["warnings"]
    assert warning.startswith("inverse_dynamics (nonconsistent): a body's block of Φ_q is near singular at frames 40")
    assert f"warning: {warning}" in out
