"""gaitjax.fitting against independent truth: central finite differences, an unrolled Newton
projection, and synthetic trials of the 33-body model whose parameters are known.

The 33-body recovery of segment masses from exact base residuals (L-BFGS, within 5 %, the
residuals down tenfold) is checked where it is shown, by the assertions of notebook 03
(`tests/test_notebooks.py`), and not computed twice."""

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from functools import partial

from conftest import as_data, exact_trial

import gaitjax
from gaitjax import fitting, programs
from gaitjax.dynamics import BodyInertia, Load, inverse_dynamics, make_loads, mass_orthogonal_kinematics
from gaitjax.kinematics.constraints import driver_values
from gaitjax.models.whole_body import SEGMENTS, whole_body
from gaitjax.signal.filter import butterworth_lowpass
from gaitjax.signal.spline import bspline_basis, fit_spline
from gaitjax.testing import ExactTree
from gaitjax.testing.models import double_pendulum, smooth_motion

SEGMENT_GROUPS = {name: bodies for name, (_, bodies, _, _) in SEGMENTS.items()}


def value(problem, params) -> float:
    """``J(params)`` from the gradient's program (the checks compile one program a problem, not two)."""
    return float(problem.value_and_grad(params)[0])


def fd_check(problem, params, grad, kind, seed=0, rel=1e-5):
    """Directional derivative of ``J`` along a random direction of one kind: autodiff vs central
    differences with a step of 10⁻⁵ of the kind's scale."""
    rng = np.random.default_rng(seed)
    v = jax.tree.map(lambda a: jnp.asarray(rng.standard_normal(a.shape)), getattr(params, kind))
    h = 1e-5 * jax.tree.leaves(getattr(problem.scales, kind))[0].ravel()[0]

    def moved(s):
        return replace(params, **{kind: jax.tree.map(lambda a, d: a + s * h * d, getattr(params, kind), v)})

    fd = (value(problem, moved(1.0)) - value(problem, moved(-1.0))) / (2 * h)
    ad = sum(jnp.sum(g * d) for g, d in zip(jax.tree.leaves(getattr(grad, kind)), jax.tree.leaves(v), strict=True))
    assert abs(float(ad)) > 0, kind
    np.testing.assert_allclose(float(ad), float(fd), rtol=rel, err_msg=kind)


# ---------------------------------------------------------------------- a small model, every kind
KINEMATIC = ("lengths", "angles", "offsets", "drivers", "driver_spline")
INERTIAL = ("mass", "com", "gyration")
NO_DYNAMICS = fitting.Weights(force=0.0, moment=0.0)


@pytest.fixture(scope="module")
def pendulum_trial():
    tree = double_pendulum()
    t = np.arange(12) / 50.0
    X = exact_trial(tree, smooth_motion(tree, amplitude=0.6, seed=3), t)
    B = len(tree.topology.bodies)
    inertia = BodyInertia(
        jnp.array([5.0, 2.0, 1.5]),
        jnp.array([[0.1, 0.05, 0.0], [0.2, -0.05, 0.02], [0.1, 0.03, -0.01]]),
        jnp.broadcast_to(jnp.diag(jnp.array([0.02, 0.03, 0.04])), (B, 3, 3)),
    )
    force = np.tile([0.0, 60.0, 5.0], (len(t), 1))
    loads = make_loads(tree.topology, {"push": Load("link2", force=force, point=np.asarray(X[:, 2]))})
    trial = fitting.make_trial(tree.topology, as_data(tree, X, noise=0.002, seed=4), t, loads)
    return tree, trial, inertia


@pytest.fixture(scope="module")
def kinematic_problem(pendulum_trial):
    """Every kinematic kind, no dynamics: the problem of notebook 03's first section, so that the
    two share their compiled programs."""
    tree, trial, _ = pendulum_trial
    return fitting.fit_problem(tree.model, [trial], free=KINEMATIC, weights=NO_DYNAMICS)


@pytest.fixture(scope="module")
def inertial_problem(pendulum_trial):
    tree, trial, inertia = pendulum_trial
    return fitting.fit_problem(tree.model, [trial], inertia=inertia, free=INERTIAL)


def _away(problem, seed=1):
    """Parameters a little away from the reference, so that every term has a gradient."""
    rng = np.random.default_rng(seed)
    return problem.initial.map(lambda _, v, s: v + 0.5 * s * rng.standard_normal(v.shape), problem.scales)


def test_gradient_matches_finite_differences_for_every_kind(kinematic_problem, inertial_problem):
    for problem in (kinematic_problem, inertial_problem):
        params = _away(problem)
        _, grad = problem.value_and_grad(params)
        for kind in problem.free:
            fd_check(problem, params, grad, kind)


def test_mass_orthogonal_derivatives(pendulum_trial):
    """``derivatives="mass_orthogonal"``: gradients through the metric ``M(p)`` and the measured
    coordinates (offsets) against central differences, and the base residuals at the table equal
    those of the public pipeline functions run outside the fit."""
    tree, trial, inertia = pendulum_trial
    problem = fitting.fit_problem(
        tree.model, [trial], inertia=inertia, free=(*INERTIAL, "offsets"), derivatives="mass_orthogonal"
    )
    params = _away(problem)
    _, grad = problem.value_and_grad(params)
    for kind in problem.free:
        fd_check(problem, params, grad, kind)
    out = problem.evaluate(problem.initial)[0]
    topo, t = tree.topology, np.asarray(trial.t)
    data = {n: np.asarray(trial.points[:, i]) for i, n in enumerate(topo.point_names)}
    vectors = topo.slot_names[topo.n_points :]
    data |= {n: np.asarray(trial.vectors[:, i]) for i, n in enumerate(vectors) if trial.given[i]}
    positions = gaitjax.consistent_kinematics(tree.model, data, t)
    kin = mass_orthogonal_kinematics(tree.model, inertia, positions, gaitjax.spline_kinematics(topo, data, t))
    res = inverse_dynamics(tree.model, inertia, kin, trial.loads)
    for key in ("base_force", "base_moment"):
        np.testing.assert_allclose(out[key], getattr(res, key), atol=1e-8 * np.abs(np.asarray(out[key])).max())
    with pytest.raises(ValueError, match="derivatives='consistent'"):
        fitting.fit_problem(
            tree.model, [trial], inertia=inertia, free=("mass", "drivers"), derivatives="mass_orthogonal"
        )


@pytest.fixture(scope="module")
def pass_problem(pendulum_trial):
    """The dynamics pass's kinds on the pendulum: smooth driver corrections, masses with their
    total held, centres of mass; the residual terms on frames 2–9 only."""
    tree, trial, inertia = pendulum_trial
    frames = np.zeros(len(trial.t))
    frames[2:10] = 1.0
    trial = replace(trial, residual_frames=jnp.asarray(frames))
    return fitting.fit_problem(
        tree.model, [trial], inertia=inertia, free=("mass", "com", "driver_spline"), hold_mass=True
    )


def test_dynamics_pass_gradients_match_finite_differences(pass_problem):
    """B-spline driver corrections through ``q*``, ``q̇``, ``q̈`` and the multipliers, and masses
    through the held total, against central differences."""
    problem = replace(pass_problem, weights=replace(pass_problem.weights, acceleration=2.0, acceleration_scale=3.0))
    params = _away(problem, seed=5)
    _, grad = problem.value_and_grad(params)
    for kind in problem.free:
        fd_check(problem, params, grad, kind)


def test_acceleration_term_weighs_the_corrections_accelerations(pendulum_trial, pass_problem):
    """The acceleration term is ``w_acc / (T n_dof) Σ (B̈ c)² / σ_a²`` of the corrections' own
    accelerations (the B-splines' second derivatives, `bspline_basis`, by NumPy), nothing else:
    zero without corrections, and with a weight of zero the other terms are those of the
    objective without it; a negative or NaN weight, or a scale of zero, is refused."""
    rng = np.random.default_rng(11)
    c = 0.05 * rng.standard_normal(pass_problem.reference.driver_spline[0].shape)
    params = replace(pass_problem.initial, driver_spline=(jnp.asarray(c),))
    weighted = replace(pass_problem, weights=replace(pass_problem.weights, acceleration=2.0, acceleration_scale=3.0))
    trial = pass_problem.trials[0]
    accelerations = bspline_basis(np.asarray(trial.t), trial.knot_spacing)[2] @ c
    expected = 2.0 / accelerations.size * np.sum(accelerations**2) / 3.0**2
    _, terms = weighted.terms(params)
    np.testing.assert_allclose(float(terms["acceleration"]), expected, rtol=1e-12)
    _, plain = pass_problem.terms(params)
    assert float(plain["acceleration"]) == 0.0 and float(weighted.terms(pass_problem.initial)[1]["acceleration"]) == 0.0
    for term in ("tracking", "force", "moment", "prior"):
        assert float(terms[term]) == float(plain[term]), term
    tree, trial, inertia = pendulum_trial
    for bad in (dict(acceleration=-1.0), dict(acceleration=float("nan")), dict(acceleration_scale=0.0)):
        with pytest.raises(ValueError, match="the weight must be finite and 0 or more, the scale positive"):
            fitting.fit_problem(
                tree.model, [trial], inertia=inertia, free=pass_problem.free, weights=fitting.Weights(**bad)
            )


def test_smooth_corrections_are_exact_tree_kinematics(pendulum_trial, pass_problem):
    """The corrected motion is the exact pose of the corrected drivers, and its ``q̇``, ``q̈``
    the exact tree's derivatives along ``θ̇ + Ḃ c``, ``θ̈ + B̈ c`` (`ExactTree`, no ``Φ``); the
    total mass is the table's whatever the fitted masses."""
    tree, trial, inertia = pendulum_trial
    rng = np.random.default_rng(7)
    c = jnp.asarray(0.05 * rng.standard_normal(pass_problem.reference.driver_spline[0].shape))
    mass = pass_problem.initial.mass * jnp.array([1.2, 0.9, 1.1])
    params = replace(pass_problem.initial, driver_spline=(c,), mass=mass)
    plain = pass_problem.evaluate(pass_problem.initial)[0]
    out = pass_problem.evaluate(params)[0]
    theta0 = jax.vmap(partial(driver_values, tree.model))(plain["q"])
    spline = fit_spline(trial.t, theta0)
    B, Bd, Bdd = trial.basis
    theta, rate, accel = spline(trial.t) + B @ c, spline(trial.t, 1) + Bd @ c, spline(trial.t, 2) + Bdd @ c

    def pose(th):
        return tree.pose(th).reshape(-1)

    for k in range(len(trial.t)):
        q, qd = jax.jvp(pose, (theta[k],), (rate[k],))
        along = partial(lambda r, th: jax.jvp(pose, (th,), (r,))[1], rate[k])
        curvature = jax.jvp(along, (theta[k],), (rate[k],))[1]
        qdd = jax.jvp(pose, (theta[k],), (accel[k],))[1] + curvature  # J θ̈ + ∂²X[θ̇, θ̇]
        np.testing.assert_allclose(out["q"][k], q, atol=1e-10)
        np.testing.assert_allclose(out["qd"][k], qd, atol=1e-9)
        np.testing.assert_allclose(out["qdd"][k], qdd, atol=1e-7)
    _, fitted = pass_problem.apply(params)
    np.testing.assert_allclose(float(jnp.sum(fitted.mass)), float(jnp.sum(inertia.mass)), rtol=1e-14)
    assert not np.allclose(fitted.mass, inertia.mass)


def test_residual_terms_weigh_only_the_measured_frames(pendulum_trial, pass_problem):
    """A load changed at a frame of weight zero leaves the objective as it was; at a weighted
    frame it does not."""
    tree, trial, inertia = pendulum_trial
    base = value(pass_problem, pass_problem.initial)

    def pushed(frame):
        tr = pass_problem.trials[0]
        loads = replace(tr.loads, force=jnp.asarray(tr.loads.force).at[frame].add(30.0))
        return replace(pass_problem, trials=(replace(tr, loads=loads),))

    assert value(pushed(0), pass_problem.initial) == pytest.approx(base, rel=1e-14)
    assert abs(value(pushed(5), pass_problem.initial) - base) > 1e-3 * base


def _flat_residuals(problem, like):
    """``r(z)`` of `weighted_residuals` as one jitted vector function of `FitProblem.flat_z`."""

    @jax.jit
    def r(z):
        rows, _ = fitting.weighted_residuals(problem, problem.unflat_z(like, z))
        return jnp.concatenate([jnp.ravel(a) for a in jax.tree.leaves(rows)])

    return r


def _other_trial(tree, trial, inertia, T: int = 9):
    """Another trial of the pendulum: its first `T` frames 1 mm off, knots every 50 ms, and its
    own calibration (links 1 % longer, centres of mass 4 mm off, moments of inertia 3 % up)."""
    topo = tree.topology
    data = {n: np.asarray(trial.points[:T, i]) + 0.001 for i, n in enumerate(topo.point_names)}
    vectors = topo.slot_names[topo.n_points :]
    data |= {n: np.asarray(trial.vectors[:T, i]) for i, n in enumerate(vectors) if trial.given[i]}
    loads = jax.tree.map(lambda a: a[:T], trial.loads)
    model = replace(tree.model, lengths=tree.model.lengths * 1.01)
    own = replace(inertia, com=inertia.com + 0.004, inertia=inertia.inertia * 1.03)
    return fitting.make_trial(topo, data, np.asarray(trial.t[:T]), loads, knot_spacing=0.05, model=model, inertia=own)


def test_a_trial_with_its_own_calibration_is_evaluated_as_its_own_problem(pendulum_trial, pass_problem):
    """Beside a trial of the problem's model, a trial with its own model and inertia table
    (`make_trial(model=, inertia=)`) gives, at shared masses and centre-of-mass changes, exactly
    what a problem of that model and table alone gives it."""
    tree, trial, inertia = pendulum_trial
    other = _other_trial(tree, trial, inertia)
    pooled = fitting.fit_problem(
        tree.model, (*pass_problem.trials, other), inertia=inertia, free=pass_problem.free, hold_mass=True
    )
    own_model = replace(tree.model, lengths=other.lengths)
    alone = fitting.fit_problem(
        own_model,
        [replace(other, lengths=None, angles=None, inertia=None)],
        inertia=other.inertia,
        free=pass_problem.free,
        hold_mass=True,
    )
    params = _away(pooled, seed=8)
    shift = params.com - pooled.reference.com
    own = replace(params, com=alone.reference.com + shift, driver_spline=params.driver_spline[1:])
    pooled_out, alone_out = pooled.evaluate(params)[1], alone.evaluate(own)[0]
    for key in ("q", "qd", "qdd", "base_force", "base_moment"):
        np.testing.assert_allclose(pooled_out[key], alone_out[key], rtol=1e-12, atol=1e-12, err_msg=key)
    model, fitted = pooled.apply(params, 1)
    np.testing.assert_array_equal(model.lengths, other.lengths)
    np.testing.assert_allclose(fitted.com, other.inertia.com + shift, atol=1e-15)
    with pytest.raises(ValueError, match="fits one geometry to every trial"):
        fitting.fit_problem(tree.model, [other], inertia=inertia, free=("lengths",), weights=NO_DYNAMICS)


@pytest.mark.parametrize("which", ["pass", "kinematic", "two trials"])
def test_normal_equations_match_central_differences_of_the_residuals(pendulum_trial, pass_problem, which):
    """``JᵣᵀJᵣ`` and ``Jᵣᵀr`` of `normal_equations` (a forward linearization, one tangent per
    driver at every frame, reverse sweeps for the dynamics, the acceleration rows' own B-spline
    derivatives) against the Jacobian of the whole
    residual vector by central differences in the scaled units, column by column."""
    tree, trial, inertia = pendulum_trial
    problem = pass_problem
    if which == "kinematic":
        free = ("lengths", "angles", "offsets", "driver_spline")
        weights = replace(NO_DYNAMICS, priors=(("lengths", 0.5), ("driver_spline", 0.02)))
        problem = fitting.fit_problem(tree.model, [trial], inertia=inertia, free=free, weights=weights)
    if which == "two trials":  # shared masses and centres of mass, each trial its own corrections
        other = _other_trial(tree, trial, inertia)  # and its own calibration
        trials = (*pass_problem.trials, other)
        problem = fitting.fit_problem(tree.model, trials, inertia=inertia, free=pass_problem.free, hold_mass=True)
    problem = replace(problem, weights=replace(problem.weights, acceleration=2.0, acceleration_scale=3.0))
    params = _away(problem, seed=6)
    r = _flat_residuals(problem, params)
    z = problem.flat_z(params)
    h = 1e-6
    eye = np.eye(len(z))
    J = np.stack([(r(z + h * e) - r(z - h * e)) / (2 * h) for e in eye], axis=1)
    Ngg, bg, blocks, value, _ = fitting.normal_equations(problem, params)
    assert len(blocks) == len(problem.trials)
    G, n = len(bg), len(z)
    N, b = np.zeros((n, n)), np.zeros(n)
    N[:G, :G], b[:G] = Ngg, bg
    at = G
    for Ncc, Ncg, bc in blocks:  # the trials' corrections do not couple: zero blocks between them
        k, u = len(bc), len(Ncc) - 1
        dense = np.zeros((k, k))  # N_cc from its banded upper form: row u + i − j, column j ≥ i
        for d in range(u + 1):
            dense[np.arange(k - d), np.arange(d, k)] = Ncc[u - d, d:]
        dense = dense + np.triu(dense, 1).T
        N[at : at + k, at : at + k], N[at : at + k, :G], N[:G, at : at + k], b[at : at + k] = dense, Ncg, Ncg.T, bc
        at += k
    assert at == n
    w = np.asarray(problem.prior_weights())  # the prior's rows √w z are r's last: N and b leave them out
    N, b = N + np.diag(w), b + w * np.asarray(z)
    np.testing.assert_allclose(float(value) + float(w @ z**2), float(problem.value(params)), rtol=1e-12)
    np.testing.assert_allclose(N, J.T @ J, atol=1e-6 * np.abs(N).max())
    np.testing.assert_allclose(b, J.T @ np.asarray(r(z)), atol=1e-6 * np.abs(b).max())
    assert G == sum(np.size(a) for k, a in params.items() if k != "driver_spline")


def test_least_squares_fit_ends_at_a_stationary_point(pendulum_trial):
    """Levenberg–Marquardt on a small-residual problem (lengths, angles and smooth driver
    corrections fitted to points with 2 mm of noise): the objective falls at every step to a
    point that satisfies the bounded problem's optimality conditions by the reverse-mode
    gradient (`value_and_grad`, an independent computation): zero off the bounds, pointing out
    of the box on them."""
    tree, trial, inertia = pendulum_trial
    problem = fitting.fit_problem(tree.model, [trial], free=("lengths", "angles", "driver_spline"), weights=NO_DYNAMICS)
    bounds = problem.bounds(lengths=(0.999, 1.001), angles=0.002, driver_spline=0.002)
    report = fitting.fit_least_squares(problem, steps=30, bounds=bounds, rtol=1e-14)
    assert np.all(np.diff(report.history) < 0)
    _, grad = problem.value_and_grad(report.params)
    g = _flat_grad(problem, grad)
    _, grad0 = problem.value_and_grad(problem.initial)
    tol = 1e-6 * np.abs(_flat_grad(problem, grad0)).max()
    z = np.asarray(problem.flat_z(report.params))
    lower = np.isclose(z, problem.flat_z(bounds.lower), rtol=0, atol=1e-9)
    upper = np.isclose(z, problem.flat_z(bounds.upper), rtol=0, atol=1e-9)
    inner = ~(lower | upper)
    assert report.converged and inner.sum() >= 10 and lower.any() and upper.any()
    assert np.abs(g[inner]).max() < tol
    assert np.all(g[lower] > -tol) and np.all(g[upper] < tol)


@pytest.mark.slow  # 118 L-BFGS steps with their line searches: 17 s at the suite's O0
def test_lbfgs_gets_its_line_search_and_meets_levenberg_marquardt(pendulum_trial):
    """`fit` hands an optimizer that asks for them (``optax.lbfgs()``, whose line search
    evaluates the objective) ``value``, ``grad`` and ``value_fn``: on the problem above inside
    bounds it does not reach, it ends where Levenberg–Marquardt does (an independent method:
    Gauss–Newton steps on the residuals), with the reverse-mode gradient vanishing there."""
    tree, trial, inertia = pendulum_trial
    problem = fitting.fit_problem(tree.model, [trial], free=("lengths", "angles", "driver_spline"), weights=NO_DYNAMICS)
    wide = problem.bounds(lengths=(0.9, 1.1), angles=0.1, driver_spline=0.1)
    lbfgs = fitting.fit(problem, optimizer=optax.lbfgs(), steps=200, bounds=wide, rtol=1e-13)
    lm = fitting.fit_least_squares(problem, steps=30, bounds=wide, rtol=1e-14)
    assert lbfgs.projected.sum() == 0 and lm.projected.sum() == 0  # the bounds never act
    np.testing.assert_allclose(lbfgs.history[-1], lm.history[-1], rtol=1e-9)
    _, g0 = problem.value_and_grad(problem.initial)
    _, g = problem.value_and_grad(lbfgs.params)
    assert np.abs(_flat_grad(problem, g)).max() < 1e-5 * np.abs(_flat_grad(problem, g0)).max()
    z, z_lm = (np.asarray(problem.flat_z(r.params)) for r in (lbfgs, lm))
    np.testing.assert_allclose(z, z_lm, atol=1e-4 * np.abs(z_lm).max())


@pytest.mark.slow  # a claim about the methods (300 Adam steps), not a check of either
def test_least_squares_dynamics_pass_beats_adam(pass_problem):
    """On the dynamics pass's kinds (a large-residual problem, where Gauss–Newton converges
    only linearly) 25 Levenberg–Marquardt steps end lower than 300 Adam steps."""
    bounds = pass_problem.bounds()
    report = fitting.fit_least_squares(pass_problem, steps=25, bounds=bounds)
    assert np.all(np.diff(report.history) < 0)
    assert report.history[-1] < min(fitting.fit(pass_problem, steps=300, bounds=bounds).history)


def _flat_grad(problem, grad) -> np.ndarray:
    """``∂J/∂z`` in `FitProblem.flat_z` order (``∂J/∂p`` times the scales)."""
    zero = problem.flat_z(problem.reference)
    scaled = grad.map(lambda _, g, s: g * s, problem.scales)
    return np.asarray(problem.flat_z(problem.to_p(scaled)) - zero)


@pytest.fixture(scope="module")
def synthetic_pass():
    """A trial with known truth: the double pendulum's exact motion (1 s at 100 Hz) and body
    parameters, the support's wrench from their exact inverse dynamics as the measured load (the
    true base residual is zero), points with 1.5 mm of noise filtered at 6 Hz, and a table 20 %
    and 2 cm off."""
    tree = double_pendulum()
    theta = smooth_motion(tree, amplitude=0.8, seed=11)
    t = np.arange(100) / 100.0

    def q_of(s):
        return tree.pose(theta(s)).reshape(-1)

    def rates(s):
        q, qd = jax.jvp(q_of, (s,), (1.0,))
        return q, qd, jax.jvp(lambda u: jax.jvp(q_of, (u,), (1.0,))[1], (s,), (1.0,))[1]

    q, qd, qdd = jax.vmap(rates)(jnp.asarray(t))
    exact = gaitjax.Kinematics(tree.topology, jnp.asarray(t), q, qd, qdd)
    B = len(tree.topology.bodies)
    truth = BodyInertia(
        jnp.array([0.0, 2.0, 1.5]),
        jnp.array([[0.0, 0.0, 0.0], [0.2, -0.03, 0.02], [0.15, 0.03, -0.01]]),
        jnp.broadcast_to(jnp.diag(jnp.array([0.02, 0.03, 0.04])), (B, 3, 3)),
    )
    free = inverse_dynamics(tree.model, truth, exact, None)
    o = np.asarray(exact.point("o"))
    loads = make_loads(
        tree.topology,
        {"support": Load("ground", force=np.asarray(free.base_force), point=o, moment=np.asarray(free.base_moment))},
    )
    assert np.abs(inverse_dynamics(tree.model, truth, exact, loads).base_force).max() < 1e-9
    noisy = as_data(tree, np.asarray(q).reshape(len(t), -1, 3), noise=0.0015, seed=12)
    filtered = {n: butterworth_lowpass(x, 100.0, 6.0) for n, x in noisy.items()}  # as the pipeline does
    trial = fitting.make_trial(tree.topology, filtered, t, loads)
    table = BodyInertia(
        truth.mass * jnp.array([1.0, 1.2, 0.8]),
        truth.com + jnp.array([[0, 0, 0], [-0.02, 0.02, 0], [0.02, 0, -0.02]]),
        truth.inertia,
    )
    problem = fitting.fit_problem(tree.model, [trial], inertia=table, free=("mass", "com", "driver_spline"))
    return tree, problem, truth, inverse_dynamics(tree.model, truth, exact, loads).moment


def _moments(problem, params, loads):
    out = problem.evaluate(params)[0]
    model, inertia = problem.apply(params)
    kin = gaitjax.Kinematics(model.topology, problem.trials[0].t, out["q"], out["qd"], out["qdd"])
    return inverse_dynamics(model, inertia, kin, loads).moment


def test_dynamics_pass_recovers_the_true_joint_moments(synthetic_pass):
    """From a table 20 % and 2 cm off, ten steps of the dynamics pass bring the joint moments' RMS
    error against the exact ones down at least fourfold (7.05 → 1.65 N·m). Identifiable, and moved
    toward the truth: the links' masses (2.4 → 2.20 kg of 2.0, 1.2 → 1.28 kg of 1.5). Not
    identified by this one trial: the centres of mass (2 cm off, they end 0.6–2.2 cm off on each
    axis: with the masses they trade against each other and the corrections, as the first moments
    ``m c`` do), which the test does not assert."""
    tree, problem, truth, true_moment = synthetic_pass
    loads = problem.trials[0].loads
    report = fitting.fit_least_squares(problem, steps=10, bounds=problem.bounds(mass=(0.5, 1.5), com=0.05))
    joints = [i for i, d in enumerate(tree.topology.drivers) if d.kind == "angle"]

    def error(params):
        return float(
            np.sqrt(np.mean((np.asarray(_moments(problem, params, loads))[:, joints] - true_moment[:, joints]) ** 2))
        )

    before, after = error(problem.initial), error(report.params)
    assert after < 0.25 * before, (before, after)
    start, fitted = problem.initial, report.params
    assert problem.groups == ("link1", "link2")
    for g, b in enumerate((1, 2)):
        assert abs(float(fitted.mass[g] - truth.mass[b])) < abs(float(start.mass[g] - truth.mass[b])), b


def test_body_parameters_fitted_on_part_of_a_trial_lower_the_residuals_of_the_rest(synthetic_pass):
    """No overfitting: masses and centres of mass fitted with the residual terms on the first
    half of the frames, then held while the second half's motion alone is corrected, leave that
    half (which the first fit never saw) a lower objective and base residual than the table
    does (1.02 → 0.93 N RMS: the corrections absorb most of what wrong segments leave)."""
    tree, problem, truth, _ = synthetic_pass
    trial = problem.trials[0]
    first = np.arange(len(trial.t)) < len(trial.t) // 2
    half = replace(problem, trials=(replace(trial, residual_frames=jnp.asarray(first, float)),))
    report = fitting.fit_least_squares(half, steps=15, bounds=half.bounds(mass=(0.5, 1.5), com=0.05))
    _, fitted = half.apply(report.params)
    rest = replace(trial, residual_frames=jnp.asarray(~first, float))

    def refit(inertia):  # (J, base force RMS of the held-out half): the segments held by their bounds
        motion = fitting.fit_problem(tree.model, [rest], inertia=inertia, free=problem.free)
        report = fitting.fit_least_squares(motion, steps=15, bounds=motion.bounds(mass=(1.0, 1.0), com=0.0))
        out = motion.evaluate(report.params)[0]
        return report.history[-1], float(np.sqrt(np.mean(np.asarray(out["base_force"])[~first] ** 2)))

    table, carried = refit(problem.inertia), refit(fitted)
    assert carried[0] < table[0] and carried[1] < 0.95 * table[1], (table, carried)


def test_implicit_gradient_matches_unrolled_newton(pendulum_trial, kinematic_problem):
    tree, trial, inertia = pendulum_trial
    unrolled = fitting.fit_problem(tree.model, [trial], free=KINEMATIC, weights=NO_DYNAMICS, unrolled=12)
    params = _away(kinematic_problem)
    J_i, g_i = kinematic_problem.value_and_grad(params)
    J_u, g_u = unrolled.value_and_grad(params)
    np.testing.assert_allclose(float(J_u), float(J_i), rtol=1e-12)
    for kind in KINEMATIC:
        for a, b in zip(jax.tree.leaves(getattr(g_i, kind)), jax.tree.leaves(getattr(g_u, kind)), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-8 * float(jnp.max(jnp.abs(b))), err_msg=kind)


def test_dynamic_gradient_of_kinematic_constants_needs_stated_bases(pendulum_trial):
    """The pendulum's link2 reads a basis product from the pose: refused, not silently wrong."""
    tree, trial, inertia = pendulum_trial
    with pytest.raises(ValueError, match="link2"):
        fitting.fit_problem(tree.model, [trial], inertia=inertia, free=("lengths",))


def test_a_fit_of_another_subject_and_trial_length_compiles_nothing(pendulum_trial):
    """The optimizer step and the objective take the problem as an argument (the residuals'
    scales, from the subject's weight, among its data), and the programs see a trial padded to
    its length bucket: making and fitting another subject's trial (10 % heavier; other motion,
    noise and loads, 15 frames instead of 12) with the same optimizer, or with the default one of
    as many steps, runs the programs of the first fit, and the fit still works (the objective
    falls). The padding weighs nothing: the programs' objective and gradient are those of the
    trial's own frames, computed without padding (the objective traced into the caller's
    program, as under `jax.grad` of a closed-over problem)."""
    tree, trial, inertia = pendulum_trial
    t = np.arange(15) / 50.0
    assert fitting.FRAME_BUCKET >= 15 and np.allclose(np.diff(trial.t), 1 / 50.0)
    X = exact_trial(tree, smooth_motion(tree, amplitude=0.5, seed=8), t)
    force = np.tile([0.0, 40.0, -3.0], (len(t), 1))
    loads = make_loads(tree.topology, {"push": Load("link2", force=force, point=np.asarray(X[:, 2]))})
    data = as_data(tree, X, noise=0.003, seed=9)
    heavier = BodyInertia(1.1 * inertia.mass, inertia.com, 1.1 * inertia.inertia)
    optimizer = optax.adam(0.05)
    first = fitting.fit_problem(tree.model, [trial], inertia=inertia, free=INERTIAL)
    fitting.fit(first, optimizer=optimizer, steps=3)
    fitting.fit(first, steps=3)
    compiles = []

    def listen(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        other = fitting.make_trial(tree.topology, data, t, loads)
        problem = fitting.fit_problem(tree.model, [other], inertia=heavier, free=INERTIAL)
        report = fitting.fit(problem, optimizer=optimizer, steps=3)
        default = fitting.fit(problem, steps=3)
        value, grad = problem.value_and_grad(report.params)
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert compiles == []
    assert report.history[-1] < report.history[0] and default.history[-1] < default.history[0]
    own = jax.jit(jax.value_and_grad(problem.value))(report.params)  # in this trace: not padded
    np.testing.assert_allclose(value, own[0], rtol=1e-12)
    for kind, g in grad.items():
        np.testing.assert_allclose(g, getattr(own[1], kind), rtol=1e-9, atol=1e-12, err_msg=kind)


def test_other_weights_compile_nothing_and_rescale_each_term(pendulum_trial):
    """The weights are data: a fit with other weights, scales and per-kind priors (a sweep) runs
    the programs of the first, and each of its terms is the first's rescaled by hand — tracking
    by ``w / σ_p²``, force and moment by ``w / σ²`` — and its prior is ``Σ_k w_k z_k²`` of the
    scaled parameters."""
    tree, trial, inertia = pendulum_trial
    free = ("mass", "com", "driver_spline")
    first = fitting.Weights(priors=(("mass", 0.1),))
    other = fitting.Weights(
        tracking=2.0, force=3.0, moment=0.5, prior=4e-3, point_scale=0.02, force_scale=7.0, moment_scale=0.9,
        priors=(("mass", 0.7),),
    )  # fmt: skip
    a = fitting.fit_problem(tree.model, [trial], inertia=inertia, free=free, weights=first)
    params = _away(a, seed=3)
    _, terms_a = a.terms(params)
    a.value_and_grad(params)
    before = programs.stats()
    b = fitting.fit_problem(tree.model, [trial], inertia=inertia, free=free, weights=other)
    _, terms_b = b.terms(params)
    _, grad_b = b.value_and_grad(params)
    after = programs.stats()
    assert (after["compiled"], after["loaded"]) == (before["compiled"], before["loaded"]), (before, after)
    force_a, moment_a = a.weights.force_scale, a.weights.moment_scale
    expected = {
        "tracking": terms_a["tracking"] * 2.0 * (0.01 / 0.02) ** 2,
        "force": terms_a["force"] * 3.0 * (force_a / 7.0) ** 2,
        "moment": terms_a["moment"] * 0.5 * (moment_a / 0.9) ** 2,
    }
    z = b.to_z(params)
    prior = {"mass": 0.7, "com": 4e-3, "driver_spline": 4e-3}
    expected["prior"] = sum(
        w * sum(np.sum(np.asarray(x) ** 2) for x in jax.tree.leaves(getattr(z, k))) for k, w in prior.items()
    )
    for term, value in expected.items():
        assert float(value) > 0, term
        np.testing.assert_allclose(float(terms_b[term]), float(value), rtol=1e-10, err_msg=term)
    fd_check(b, params, grad_b, "mass")


def test_two_trials_add_up(pendulum_trial):
    """Trials pool their frames: one trial given twice has the objective and the gradient of
    the trial once, and runs through the one-trial programs (each trial is a call of its own)."""
    tree, trial, inertia = pendulum_trial
    once = fitting.fit_problem(tree.model, [trial], inertia=inertia, free=INERTIAL)
    twice = fitting.fit_problem(tree.model, [trial, trial], inertia=inertia, free=INERTIAL)
    value_once, grad_once = once.value_and_grad(once.initial)
    before = programs.stats()["compiled"]
    value_twice, grad_twice = twice.value_and_grad(twice.initial)
    assert programs.stats()["compiled"] == before
    np.testing.assert_allclose(value_twice, value_once, rtol=1e-12)
    for kind, g in grad_once.items():
        np.testing.assert_allclose(getattr(grad_twice, kind), g, rtol=1e-10, atol=1e-14, err_msg=kind)


# ---------------------------------------------------------------------- bad input
def test_bounds_violated_at_start_and_by_steps_are_projected_back(inertial_problem):
    p = inertial_problem
    bounds = p.bounds(mass=(0.95, 1.05), com=0.01)
    outside = replace(p.initial, mass=p.initial.mass * 1.2)
    report = fitting.fit(p, outside, optimizer=optax.adam(1.0), steps=5, bounds=bounds)
    assert report.initial_projected == p.initial.mass.size
    np.testing.assert_allclose(report.start.mass, p.initial.mass * 1.05)
    assert report.projected.sum() > 0
    for kind in ("mass", "com"):
        value, lo, hi = (getattr(x, kind) for x in (report.params, bounds.lower, bounds.upper))
        assert bool(jnp.all((lo <= value) & (value <= hi))), kind
    assert "projected back" in report.summary()


def test_diverging_fit_is_stopped_and_keeps_the_original(inertial_problem):
    p = inertial_problem
    wide = p.bounds(mass=(0.0, 1e3), com=10.0, gyration=(0.0, 1e3))
    report = fitting.fit(p, optimizer=optax.sgd(-10.0), steps=20, bounds=wide)  # ascent
    assert report.status == "diverged" and not report.converged
    assert report.steps < 20
    assert report.history[-1] > 10 * report.history[0] or not np.isfinite(report.history[-1])
    assert report.params is report.params0
    assert "original parameters kept" in report.message


def test_bad_arguments_are_refused(pendulum_trial, inertial_problem):
    tree, trial, inertia = pendulum_trial
    with pytest.raises(ValueError, match="unknown parameter kinds"):
        fitting.fit_problem(tree.model, [trial], free=("length",))
    with pytest.raises(ValueError, match="needs the inertia table"):
        fitting.fit_problem(tree.model, [trial], free=("mass",))
    with pytest.raises(ValueError, match="Weights.priors"):
        fitting.fit_problem(tree.model, [trial], weights=fitting.Weights(priors=(("length", 1.0),)))
    with pytest.raises(ValueError, match="params0 has kinds"):
        fitting.fit(inertial_problem, fitting.Parameters(lengths=tree.model.lengths))
    b = inertial_problem.bounds()
    with pytest.raises(ValueError, match="lower > upper"):
        fitting.fit(inertial_problem, bounds=fitting.Bounds(b.upper, b.lower))


# ---------------------------------------------------------------------- 33-body recovery
@pytest.fixture(scope="module")
def subject():
    wb = whole_body(1.70, 70.0)
    return wb, ExactTree(wb.topology, wb.X0)


@pytest.mark.slow
def test_segment_lengths_recovered_from_noisy_points(subject):
    """Lengths off by ±10 %, 5 mm noise on the data: fitted (with per-frame driver
    corrections, i.e. inverse kinematics) to within 3 mm of the truth."""
    wb, tree = subject
    t = np.arange(20) / 100.0
    X = exact_trial(tree, smooth_motion(tree, seed=1), t)
    trial = fitting.make_trial(wb.topology, as_data(tree, X, noise=0.005, seed=2), t)
    truth = tree.model
    rng = np.random.default_rng(2)
    start = gaitjax.Model(
        wb.topology, truth.lengths * (1 + 0.1 * rng.choice([-1, 1], truth.lengths.shape)), truth.angles
    )
    problem = fitting.fit_problem(
        start, [trial], free=("lengths", "drivers"), weights=fitting.Weights(prior=0.0, force=0.0, moment=0.0)
    )
    _, grad = problem.value_and_grad(problem.initial)
    fd_check(problem, problem.initial, grad, "lengths")
    steps = 300
    report = fitting.fit(
        problem, optimizer=optax.adam(optax.cosine_decay_schedule(0.3, steps, alpha=0.01)), steps=steps
    )
    assert np.max(np.abs(start.lengths - truth.lengths)) > 0.03
    assert np.max(np.abs(report.params.lengths - truth.lengths)) < 0.003
    assert report.history[-1] < 0.05 * report.history[0]


@pytest.mark.slow
def test_whole_body_gradient_through_dynamics_matches_finite_differences(subject):
    """Lengths, angles and masses together, every term on: the derivative of the base
    residuals through q̇, q̈ and the multipliers with respect to the kinematic constants."""
    wb, tree = subject
    t = np.arange(8) / 100.0
    X = exact_trial(tree, smooth_motion(tree, seed=1), t)
    trial = fitting.make_trial(wb.topology, as_data(tree, X, noise=0.002, seed=3), t)
    problem = fitting.fit_problem(
        tree.model, [trial], inertia=wb.inertia, free=("lengths", "angles", "mass"), groups=SEGMENT_GROUPS
    )
    params = _away(problem)
    _, grad = problem.value_and_grad(params)
    for kind in problem.free:
        fd_check(problem, params, grad, kind)


# ---------------------------------------------------------------------- one subject, several trials
@pytest.mark.slow
def test_trials_of_one_subject_share_the_segments_and_keep_their_own_corrections():
    """`fit_trials`: the walking trial given twice is one subject's two trials, three steps of
    the dynamics pass (run to its end on one trial by tests/test_pipeline_walking.py) halving
    every axis's peak residual force. The segments are
    fitted once for both (one report, one set of masses, the total held), each trial gets its
    own corrections, and since the two trials are the same, so are their corrections and fitted
    tables (the normal equations are symmetric in the trials); each trial runs through the
    programs of one trial, so the trial alone then compiles nothing; a trial of another
    subject's segment lengths is refused, and so is an acceleration weight without corrections."""
    from gaitjax.examples import walking_example

    result = walking_example().analyze()
    (a, fit_a), (b, fit_b) = fitting.fit_trials([result, result], free=("mass", "com", "driver_spline"), steps=3)
    assert fit_a.report is fit_b.report and fit_a.masses == fit_b.masses and fit_a.report.steps == 3
    assert len(fit_a.report.params.driver_spline) == 2
    assert sum(m for _, m in fit_a.masses.values()) == pytest.approx(72.6, rel=1e-12)
    np.testing.assert_allclose(a.variants["fitted"].q, b.variants["fitted"].q, atol=1e-9)
    np.testing.assert_allclose(a.dynamics["fitted"].moment, b.dynamics["fitted"].moment, atol=1e-6)
    peak_before, peak_after = (np.array(fit_a.residuals[k]["force_peak_n"]) for k in ("before", "after"))
    assert np.all(peak_after < 0.5 * peak_before), (peak_before, peak_after)
    before = programs.stats()["compiled"]
    fitting.fit_subject(result, free=("mass", "com", "driver_spline"), steps=1)
    assert programs.stats()["compiled"] == before
    other = replace(result, model=replace(result.model, lengths=result.model.lengths * 1.08))
    with pytest.raises(ValueError, match="fits one subject"):
        fitting.fit_trials([result, other], free=("mass", "com", "driver_spline"))
    with pytest.raises(ValueError, match="weighs the dynamics pass's kinematic corrections"):
        fitting.fit_subject(result, free=("mass", "com"), acceleration=1000.0)  # the segments alone have none
