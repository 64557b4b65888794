"""The 33-body humanoid (26 revolute + 6 universal joints, free base) with an external force and
moment on a hand: driver moments and base residual against Pinocchio's RNEA, reactions against
Newton–Euler on every subtree, tree path against the dense (expanded-system) reference."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gaitjax  # noqa: F401
from gaitjax.dynamics import Load, inverse_dynamics, make_loads
from gaitjax.testing.oracle import PinocchioTree, body_frames, exact_kinematics, random_inertia
from gaitjax.testing.models import humanoid, smooth_motion

GRAVITY = np.array([0.0, -9.81, 0.0])
T = 8


@pytest.fixture(scope="module")
def case():
    tree = humanoid()
    topo = tree.topology
    theta = smooth_motion(tree, seed=3, amplitude=0.6)
    t = np.linspace(0.0, 0.7, T)
    kin = exact_kinematics(tree, theta, t)
    inertia = random_inertia(topo, seed=1)
    rng = np.random.default_rng(0)
    X = np.asarray(kin.q).reshape(T, -1, 3)
    force = rng.normal(size=(T, 3)) * 40.0
    point = X[:, topo.slot("hand_r")] + rng.normal(size=(T, 3)) * 0.05
    moment = rng.normal(size=(T, 3)) * 3.0
    loads = make_loads(topo, {"push": Load("hand_r", force, point, moment)})
    tree_result = inverse_dynamics(tree.model, inertia, kin, loads, method="tree")
    return dict(
        tree=tree,
        theta=theta,
        t=t,
        kin=kin,
        inertia=inertia,
        loads=loads,
        load=(force, point, moment),
        result=tree_result,
    )


@pytest.fixture(scope="module")
def pinocchio(case):
    pt = PinocchioTree(case["tree"], case["inertia"], GRAVITY)
    q, v, a, Q = pt.state(case["theta"], case["t"])
    leaf = [b.name for b in case["tree"].topology.bodies].index("hand_r")
    force, point, moment = case["load"]
    out = []
    for i in range(T):
        tau = pt.rnea(q[i], v[i], a[i], pt.external(q[i], leaf, force[i], point[i], moment[i]))
        out.append(pt.driver_moments(tau, Q[i]))
    return [np.stack(x) for x in zip(*out, strict=False)]


def test_tree_is_the_humanoid(case):
    topo = case["tree"].topology
    kinds = [j.kind for j in topo.joints]
    assert len(topo.bodies) == 33 and kinds.count("revolute") == 26 and kinds.count("universal") == 6
    assert topo.n_dof == 44


def test_driver_moments_and_base_residual_match_pinocchio(case, pinocchio):
    res = case["result"]
    moments, base_force, base_moment = pinocchio
    angle = np.array([d.kind == "angle" for d in case["tree"].topology.drivers])
    ours = np.asarray(res.moment)[:, angle]
    rel = lambda a, b: np.abs(a - b).max() / np.abs(b).max()  # noqa: E731
    assert rel(ours, moments) < 1e-8
    assert rel(np.asarray(res.base_force), base_force) < 1e-8
    assert rel(np.asarray(res.base_moment), base_moment) < 1e-8
    # The base position drivers' moments are the residual force.
    pos = np.array([d.kind == "position" for d in case["tree"].topology.drivers])
    np.testing.assert_allclose(np.asarray(res.moment)[:, pos], base_force, rtol=0, atol=1e-8 * np.abs(base_force).max())
    assert np.asarray(res.residual).max() < 1e-9


def _newton_euler(case):
    """Per-body wrench (m a_G − m g − F, about G: I ω̇ + ω × I ω − moments), from the exact pose."""
    tree, theta = case["tree"], case["theta"]
    topo, inertia = tree.topology, case["inertia"]

    def frames(s):
        return body_frames(topo, tree.pose(theta(s)))

    def derivs(s):
        (R, o), (Rd, od) = jax.jvp(frames, (s,), (1.0,))
        _, (Rdd, odd) = jax.jvp(lambda r: jax.jvp(frames, (r,), (1.0,))[1], (s,), (1.0,))
        return R, o, Rd, od, Rdd, odd

    R, o, Rd, od, Rdd, odd = (np.asarray(x) for x in jax.jit(jax.vmap(derivs))(jnp.asarray(case["t"])))
    com = np.asarray(inertia.com)
    rG = o + np.einsum("tbij,bj->tbi", R, com)
    aG = odd + np.einsum("tbij,bj->tbi", Rdd, com)
    vee = lambda S: np.stack([S[..., 2, 1], S[..., 0, 2], S[..., 1, 0]], -1)  # noqa: E731
    w = vee(np.einsum("tbij,tbkj->tbik", Rd, R))
    wd = vee(np.einsum("tbij,tbkj->tbik", Rdd, R) + np.einsum("tbij,tbkj->tbik", Rd, Rd))
    I = np.einsum("tbij,bjk,tblk->tbil", R, np.asarray(inertia.inertia), R)
    m = np.asarray(inertia.mass)[None, :, None]
    F = m * (aG - GRAVITY)
    N = np.einsum("tbij,tbj->tbi", I, wd) + np.cross(w, np.einsum("tbij,tbj->tbi", I, w))
    leaf = [b.name for b in topo.bodies].index("hand_r")
    force, point, moment = case["load"]
    F[:, leaf] -= force
    N[:, leaf] -= moment + np.cross(point - rG[:, leaf], force)
    return rG, F, N


def _subtree(topo, body):
    level = topo.body_levels
    out, frontier = {body}, [body]
    while frontier:
        b = frontier.pop()
        for j in topo.joints:
            for a, c in ((j.parent, j.child), (j.child, j.parent)):
                if a == b and level[c] > level[b] and c not in out:
                    out.add(c)
                    frontier.append(c)
    return sorted(out)


def test_reactions_are_newton_euler_on_every_subtree(case):
    topo = case["tree"].topology
    res = case["result"]
    rG, F, N = _newton_euler(case)
    X = np.asarray(case["kin"].q).reshape(T, -1, 3)
    level = topo.body_levels
    scale_f = np.abs(F).sum(1).max()
    scale_m = np.abs(N).sum(1).max() + scale_f
    for ji, j in enumerate(topo.joints):
        distal = j.child if level[j.child] > level[j.parent] else j.parent
        sub = _subtree(topo, distal)
        c = X[:, next(s for s in j.shared if s < topo.n_points)]
        f = F[:, sub].sum(1)
        mom = (N[:, sub] + np.cross(rG[:, sub] - c[:, None], F[:, sub])).sum(1)
        np.testing.assert_allclose(np.asarray(res.reaction_force)[:, ji], f, rtol=0, atol=1e-9 * scale_f)
        np.testing.assert_allclose(np.asarray(res.reaction_moment)[:, ji], mom, rtol=0, atol=1e-9 * scale_m)
    # Total momentum balance: the base residual.
    p0 = X[:, topo.bodies[topo.base].points[0]]
    np.testing.assert_allclose(np.asarray(res.base_force), F.sum(1), atol=1e-9 * scale_f)
    total = (N + np.cross(rG - p0[:, None], F)).sum(1)
    np.testing.assert_allclose(np.asarray(res.base_moment), total, atol=1e-9 * scale_m)


def test_driver_moment_is_the_reaction_moment_about_its_axis(case):
    """Revolute joints: the net moment is the reaction moment's component along the axis."""
    topo = case["tree"].topology
    res = case["result"]
    X = np.concatenate([np.asarray(case["kin"].q).reshape(T, -1, 3), np.zeros((T, 1, 3))], axis=1)
    level = topo.body_levels
    for k, d in enumerate(topo.drivers):
        if d.kind != "angle" or topo.joints[d.joint].kind != "revolute":
            continue
        j = topo.joints[d.joint]
        a = X[:, d.slots[1]] - X[:, d.slots[0]]
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        sign = 1.0 if level[j.child] > level[j.parent] else -1.0
        along = sign * np.sum(np.asarray(res.reaction_moment)[:, d.joint] * a, axis=1)
        np.testing.assert_allclose(np.asarray(res.moment)[:, k], along, rtol=0, atol=1e-9 * np.abs(along).max())


@pytest.mark.slow
def test_tree_path_equals_dense_reference(case):
    dense = inverse_dynamics(case["tree"].model, case["inertia"], case["kin"], case["loads"], method="dense")
    res = case["result"]
    for field in ("moment", "reaction_force", "reaction_moment", "base_force", "base_moment"):
        a, b = np.asarray(getattr(res, field)), np.asarray(getattr(dense, field))
        assert np.abs(a - b).max() < 1e-9 * np.abs(b).max(), field
    assert np.asarray(dense.residual).max() < 1e-8


def test_named_columns(case):
    res = case["result"]
    cols = res.columns()
    labels = dict(res.labels())
    assert len(cols) == res.moment.shape[1] + 6 * len(res.topology.joints) + 6
    knee = [j.name for j in res.topology.joints].index("knee_r")
    np.testing.assert_array_equal(cols["reaction_force/knee_r/y"], np.asarray(res.reaction_force)[:, knee, 1])
    assert labels["moment/knee_r"] == ("moment", "knee_r", "right", "knee_r", "N·m")
    assert labels["residual_force/pelvis/x"].unit == "N"
    np.testing.assert_array_equal(res.column("hip_l_2"), cols["moment/hip_l_2"])
    with pytest.raises(KeyError, match="no column"):
        res.column("nope")
