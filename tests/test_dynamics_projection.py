"""Mass-orthogonal velocities and accelerations (`mass_orthogonal_kinematics`) on the 33-body
humanoid: the tree and the dense path against the constrained minimum built independently on a
null-space basis (SciPy), exact motion left unchanged, and the driver moments unchanged by the
acceleration projection."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import gaitjax  # noqa: F401
from gaitjax.dynamics import BodyInertia, inverse_dynamics, mass_matrix, mass_orthogonal_kinematics
from gaitjax.dynamics.projection import projection_frame
from gaitjax.kinematics import Kinematics, gamma, phi_q
from gaitjax.kinematics.constraints import coordinate_scales
from gaitjax.testing import models
from gaitjax.testing.models import humanoid, smooth_motion
from gaitjax.testing.oracle import exact_kinematics, random_inertia

T = 4


@pytest.fixture(scope="module")
def case():
    tree = humanoid()
    t = np.linspace(0.1, 0.6, T)
    kin = exact_kinematics(tree, smooth_motion(tree, seed=4, amplitude=0.5), t)
    rng = np.random.default_rng(5)
    noisy = Kinematics(
        tree.topology,
        kin.t,
        kin.q,
        kin.qd + 0.3 * rng.standard_normal(kin.qd.shape),
        kin.qdd + 5.0 * rng.standard_normal(kin.qdd.shape),
    )
    inertia = random_inertia(tree.topology, seed=2)
    return tree, kin, noisy, inertia


def _constrained_minimum(W, A, b, x_ref):
    """argmin (x − x_ref)ᵀ W (x − x_ref) subject to A x = b, on a null-space basis of A."""
    N = scipy.linalg.null_space(A)
    x0 = np.linalg.lstsq(A, b, rcond=None)[0]
    z = np.linalg.solve(N.T @ W @ N, N.T @ W @ (x_ref - x0))
    return x0 + N @ z


@pytest.mark.parametrize("method", ["tree", "dense"])
def test_equals_the_constrained_minimum(case, method):
    tree, _, noisy, inertia = case
    model, rows = tree.model, len(tree.topology.dot_rows)
    proj = mass_orthogonal_kinematics(model, inertia, noisy, noisy, method=method)
    zero = lambda t: jnp.zeros(tree.topology.n_dof)  # noqa: E731
    jacobian = jax.jit(lambda q, t: phi_q(model, zero, q, t))  # one compile, not hundreds of eager ops
    mass = jax.jit(lambda q: mass_matrix(model, inertia, q))
    accelerations = jax.jit(lambda q, qd, t: gamma(model, zero, q, qd, t))
    for i in range(T):
        q = noisy.q[i]
        A = np.asarray(jacobian(q, noisy.t[i]))[:rows]
        M = np.asarray(mass(q))
        c2 = np.asarray(coordinate_scales(model)) ** 2  # W = M + ε C⁻², ε = 10⁻⁹ tr(C M C)/n
        W = M + 1e-9 * np.sum(np.diag(M) * c2) / len(M) * np.diag(1.0 / c2)
        qd = _constrained_minimum(W, A, np.zeros(rows), np.asarray(noisy.qd[i]))
        g = np.asarray(accelerations(q, qd, noisy.t[i]))[:rows]
        qdd = _constrained_minimum(W, A, g, np.asarray(noisy.qdd[i]))
        np.testing.assert_allclose(proj.qd[i], qd, atol=1e-9 * np.abs(qd).max())
        np.testing.assert_allclose(proj.qdd[i], qdd, atol=1e-9 * np.abs(qdd).max())
        assert np.abs(A @ np.asarray(proj.qd[i])).max() < 1e-10
        assert np.abs(A @ np.asarray(proj.qdd[i]) - g).max() < 1e-8


def test_consistent_motion_is_unchanged(case):
    tree, kin, _, inertia = case
    proj = mass_orthogonal_kinematics(tree.model, inertia, kin, kin)
    np.testing.assert_allclose(proj.qd, kin.qd, atol=1e-10)
    np.testing.assert_allclose(proj.qdd, kin.qdd, atol=1e-8)


def test_driver_moments_are_those_of_the_reference(case):
    """Consistent velocities, inconsistent accelerations: the projection moves ``M q̈`` only
    along the rigid-body rows, so every driver multiplier stays; the rigid-body ones change."""
    tree, kin, noisy, inertia = case
    reference = Kinematics(tree.topology, kin.t, kin.q, kin.qd, noisy.qdd)
    proj = mass_orthogonal_kinematics(tree.model, inertia, kin, reference)
    a, b = (inverse_dynamics(tree.model, inertia, k) for k in (reference, proj))
    rows = len(tree.topology.dot_rows)
    scale = np.abs(np.asarray(a.lam[:, rows:])).max()
    np.testing.assert_allclose(b.lam[:, rows:], a.lam[:, rows:], atol=1e-9 * scale)
    assert np.abs(np.asarray(b.lam[:, :rows] - a.lam[:, :rows])).max() > 1e-3 * scale


def test_bad_input_is_named(case):
    tree, kin, _, inertia = case
    short = Kinematics(tree.topology, kin.t, kin.q, kin.qd[:, :-3], kin.qdd)
    with pytest.raises(ValueError, match=r"reference.qd must have shape \(4, 138\)"):
        mass_orthogonal_kinematics(tree.model, inertia, kin, short)
    gap = Kinematics(tree.topology, kin.t, kin.q, kin.qd, kin.qdd.at[1:3, 5].set(jnp.nan))
    with pytest.raises(ValueError, match=r"reference.qdd has NaN or infinite values at frames 1–2"):
        mass_orthogonal_kinematics(tree.model, inertia, kin, gap)
    massless = BodyInertia(0.0 * inertia.mass, inertia.com, 0.0 * inertia.inertia)  # no metric at all
    with pytest.raises(ValueError, match=r"projection failed at frames 0–3 \(a singular metric"):
        mass_orthogonal_kinematics(tree.model, massless, kin, kin)


@pytest.mark.parametrize("model", ["double_pendulum", pytest.param("humanoid", marks=pytest.mark.slow)])
def test_derivatives_of_the_tree_path(model):
    """The tree path differentiates ``q̇``, ``q̈`` through the projection's optimality
    conditions, not through its basis: along random directions of every input (lengths,
    angles, masses, centres of mass, inertia tensors, ``q`` along the rigid-body rows' null
    space (`body_mass` holds the body frames' Gram matrices there), the reference), its
    tangents equal central differences and the dense path's (autodiff through Cholesky
    factors), and its gradients (the same rule, transposed) equal the dense path's."""
    tree = getattr(models, model)()
    t = np.array([0.2, 0.3])
    kin = exact_kinematics(tree, smooth_motion(tree, seed=4, amplitude=0.5), t)
    inertia = random_inertia(tree.topology, seed=2)
    rng = np.random.default_rng(7)

    def like(x, size):
        return jax.tree_util.tree_map(lambda a: jnp.asarray(size * rng.standard_normal(np.shape(a))), x)

    def frame(method):  # inertia tensors are symmetric: the function of their symmetric part
        def f(model, i, *a):
            i = BodyInertia(i.mass, i.com, 0.5 * (i.inertia + jnp.swapaxes(i.inertia, 1, 2)))
            return projection_frame(model, i, *a, t[1], method=method)[:2]

        return jax.jit(f)

    tree_frame, dense_frame = frame("tree"), frame("dense")

    symmetric = like(inertia.inertia, 1e-3)
    n = tree.topology.n_coordinates
    rigid = np.asarray(phi_q(tree.model, lambda s: jnp.zeros(tree.topology.n_dof), kin.q[1], t[1]))
    along = scipy.linalg.null_space(rigid[: len(tree.topology.dot_rows)])
    reference = (kin.qd[1] + 0.3 * rng.standard_normal(n), kin.qdd[1] + 5.0 * rng.standard_normal(n))
    args = (tree.model, inertia, kin.q[1], *reference)
    tangents = (
        like(tree.model, 1e-2),
        BodyInertia(like(inertia.mass, 0.1), like(inertia.com, 1e-2), symmetric + jnp.swapaxes(symmetric, 1, 2)),
        jnp.asarray(along @ rng.standard_normal(along.shape[1])),
        like(args[3], 1.0),
        like(args[4], 10.0),
    )
    _, tree_tangents = jax.jvp(tree_frame, args, tangents)
    _, dense_tangents = jax.jvp(dense_frame, args, tangents)
    h = 1e-6
    plus, minus = (
        tree_frame(*jax.tree_util.tree_map(lambda a, d, s=s: a + s * h * d, args, tangents)) for s in (1.0, -1.0)
    )
    for ours, dense, p, m in zip(tree_tangents, dense_tangents, plus, minus, strict=True):
        scale = np.abs(np.asarray(dense)).max()
        np.testing.assert_allclose(ours, dense, atol=1e-7 * scale)
        np.testing.assert_allclose(ours, (p - m) / (2 * h), atol=1e-6 * scale)
    cotangents = (jnp.asarray(rng.standard_normal(n)), jnp.asarray(rng.standard_normal(n)))
    grads = [jax.vjp(f, *args)[1](cotangents) for f in (tree_frame, dense_frame)]
    for ours, dense in zip(*(jax.tree_util.tree_leaves(g) for g in grads), strict=True):
        np.testing.assert_allclose(ours, dense, atol=1e-7 * np.abs(np.asarray(dense)).max())
