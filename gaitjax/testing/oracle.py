"""Independent truth for tests and benchmarks: exact kinematics of an `ExactTree`, random
inertial parameters, and the equivalent Pinocchio model (``pin``, imported on use).

The Pinocchio model puts a free-flyer at the base body's first point and, for every body, one
revolute joint about its zero-pose axis through its zero-pose centre (a universal joint: two,
about the parent's then the child's axis, through a massless link), all joint frames aligned
with the lab at the zero pose. Its RNEA knows nothing of natural coordinates.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics.inertia import BodyInertia
from ..kinematics.consistency import Kinematics
from ..kinematics.constraints import base_frame
from ..model import Topology
from .trees import ExactTree, cardan_matrix

__all__ = ["exact_kinematics", "random_inertia", "body_frames", "PinocchioTree"]


def exact_kinematics(tree: ExactTree, theta, t) -> Kinematics:
    """``q, q̇, q̈`` `(T, n)` of `tree` driven by ``θ(t)``, by forward-mode autodiff of the exact
    pose."""
    pose = lambda s: tree.pose(theta(s)).reshape(-1)  # noqa: E731
    vel = lambda s: jax.jvp(pose, (s,), (jnp.ones_like(s),))[1]  # noqa: E731

    def derivs(s):
        q, qd = jax.jvp(pose, (s,), (jnp.ones_like(s),))
        return q, qd, jax.jvp(vel, (s,), (jnp.ones_like(s),))[1]

    t = jnp.asarray(t, jnp.float64)
    q, qd, qdd = jax.jit(jax.vmap(derivs))(t)
    return Kinematics(tree.topology, t, q, qd, qdd)


def body_frames(topology: Topology, X) -> tuple[np.ndarray, np.ndarray]:
    """Body frames `(B, 3, 3)` (columns ``e_x, e_y, e_z``, lab) and origins `(B, 3)` at pose `X`."""
    X = jnp.asarray(X)
    R, o = [], []
    for b in topology.bodies:
        b1 = X[b.points[1]] - X[b.points[0]]
        b2 = X[b.points[2]] - X[b.points[0]] if b.kind == "3p1v" else X[b.vector]
        R.append(base_frame(b1, b2))
        o.append(X[b.points[0]])
    return jnp.stack(R), jnp.stack(o)


def random_inertia(topology: Topology, seed: int = 0, scale: float = 0.1) -> BodyInertia:
    """Random but physical parameters: masses 0.5–5 kg, centres of mass within `scale` m of the
    first point, inertia tensors of random boxes (triangle inequality holds) at random angles."""
    rng = np.random.default_rng(seed)
    B = len(topology.bodies)
    mass = rng.uniform(0.5, 5.0, B)
    com = rng.uniform(-scale, scale, (B, 3))
    sides = rng.uniform(0.05, 0.4, (B, 3)) ** 2
    principal = mass[:, None] / 12.0 * (sides.sum(1, keepdims=True) - sides)
    Q, _ = np.linalg.qr(rng.standard_normal((B, 3, 3)))
    inertia = np.einsum("bij,bj,bkj->bik", Q, principal, Q)
    return BodyInertia(jnp.asarray(mass), jnp.asarray(com), jnp.asarray(inertia))


def _vee(S):
    return jnp.array([S[2, 1], S[0, 2], S[1, 0]])


class PinocchioTree:
    """The Pinocchio equivalent of `tree` with `inertia` (see module docstring)."""

    def __init__(self, tree: ExactTree, inertia: BodyInertia, gravity=(0.0, -9.81, 0.0)):
        import pinocchio as pin

        self.pin, self.tree = pin, tree
        topo = tree.topology
        X0 = np.asarray(tree.X0)
        R0, o0 = (np.asarray(a) for a in body_frames(topo, X0))
        model = pin.Model()
        model.gravity = pin.Motion(np.concatenate([np.asarray(gravity, float), np.zeros(3)]))
        base = topo.bodies[topo.base]
        self.p0 = X0[base.points[0]]
        origin = {topo.base: self.p0}
        jid = {topo.base: model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")}
        self.v_index = np.full(topo.n_dof, -1)
        moves = tree.moves
        for b in sorted(range(len(topo.bodies)), key=lambda b: topo.body_levels[b]):
            if b == topo.base:
                continue
            mv = moves[b]
            parent, offset = jid[mv.parent], mv.centre - origin[mv.parent]
            for axis, k in zip(mv.axes, mv.drivers, strict=False):
                joint = pin.JointModelRevoluteUnaligned(np.asarray(axis, float))
                parent = model.addJoint(parent, joint, pin.SE3(np.eye(3), offset), topo.drivers[k].name)
                offset = np.zeros(3)
                self.v_index[k] = model.joints[parent].idx_v
            jid[b], origin[b] = parent, mv.centre
        for b in range(len(topo.bodies)):
            m = float(inertia.mass[b])
            com = o0[b] + R0[b] @ np.asarray(inertia.com[b]) - origin[b]
            I = R0[b] @ np.asarray(inertia.inertia[b]) @ R0[b].T
            model.appendBodyToJoint(jid[b], pin.Inertia(m, com, I), pin.SE3.Identity())
        self.model, self.data, self.jid = model, model.createData(), jid
        self._F0 = np.asarray(tree._base_frame0)
        self._pos = np.array([k for k, d in enumerate(topo.drivers) if d.kind == "position"])
        self._ori = np.array([k for k, d in enumerate(topo.drivers) if d.kind == "orientation"])

    def state(self, theta, t):
        """Pinocchio ``(q, v, a)`` `(T, ·)` and base rotations `(T, 3, 3)` for ``θ(t)``."""
        topo = self.tree.topology
        joints = np.array([k for k, d in enumerate(topo.drivers) if d.kind == "angle"])
        offsets = jnp.asarray(self.tree.offsets)

        def base(s):
            th = theta(s)
            return th[self._pos], cardan_matrix(th[self._ori], topo.sequence) @ self._F0.T, th - offsets

        def one(s):
            d1 = lambda r: jax.jvp(base, (r,), (jnp.ones_like(r),))[1]  # noqa: E731
            (p, Q, rel), (pd, Qd, reld) = jax.jvp(base, (s,), (jnp.ones_like(s),))
            _, (pdd, Qdd, reldd) = jax.jvp(d1, (s,), (jnp.ones_like(s),))
            w = _vee(Q.T @ Qd)
            v = jnp.concatenate([Q.T @ pd, w])
            a = jnp.concatenate([Q.T @ pdd - jnp.cross(w, Q.T @ pd), _vee(Qd.T @ Qd + Q.T @ Qdd)])
            return p, Q, v, a, rel, reld, reldd

        p, Q, vb, ab, rel, reld, reldd = (np.asarray(x) for x in jax.jit(jax.vmap(one))(jnp.asarray(t)))
        T, nv = len(t), self.model.nv
        q = np.zeros((T, self.model.nq))
        v = np.zeros((T, nv))
        a = np.zeros((T, nv))
        q[:, :3] = p
        q[:, 3:7] = [self.pin.Quaternion(R).coeffs() for R in Q]
        v[:, :6], a[:, :6] = vb, ab
        iq = np.array([self.model.joints[self.model.getJointId(topo.drivers[k].name)].idx_q for k in joints])
        q[:, iq] = rel[:, joints]
        v[:, self.v_index[joints]] = reld[:, joints]
        a[:, self.v_index[joints]] = reldd[:, joints]
        return q, v, a, Q

    def external(self, q, body: int, force, point, moment):
        """Pinocchio's per-joint external forces (local frames) for one load on `body`."""
        pin = self.pin
        pin.forwardKinematics(self.model, self.data, q)
        fext = [pin.Force.Zero() for _ in range(self.model.njoints)]
        j = self.jid[body]
        M = self.data.oMi[j]
        R, o = M.rotation, M.translation
        fext[j] = pin.Force(R.T @ force, R.T @ (moment + np.cross(point - o, force)))
        return fext

    def rnea(self, q, v, a, fext=None):
        """Generalized forces `(nv,)` at one state."""
        if fext is None:
            return self.pin.rnea(self.model, self.data, q, v, a).copy()
        return self.pin.rnea(self.model, self.data, q, v, a, fext).copy()

    def driver_moments(self, tau, Q):
        """Our conventions from Pinocchio's ``τ``: joint-driver moments `(n_angle,)`, base force
        and moment (lab; moment about the base's first point)."""
        joints = np.array([k for k, d in enumerate(self.tree.topology.drivers) if d.kind == "angle"])
        return tau[self.v_index[joints]], Q @ tau[:3], Q @ tau[3:6]
