"""Constraint equations ``Φ(q, t) = 0`` and, by autodiff, ``Φ_q``, ``ν = −Φ_t`` and ``γ``.

Rows are grouped by kind, as MuJoCo MJX groups its constraints: each kind has one small row function of the
slots it touches, `vmap`ped over the kind's index arrays. Row order: the rigid (dot-product)
rows of `Topology.dot_rows`, then one row per driver in `Topology.drivers` order.

A *motion* is any callable ``t ↦ θ(t)`` of shape ``(n_drivers,)`` that JAX can trace (a
`gaitjax.signal.CubicSpline` of driver histories, or an analytic function wrapped in
`jax.tree_util.Partial`). Driver rows are ``Φ = φ(q) − θ(t)``, with angle differences wrapped
to ``(−π, π]``, so that ``∂Φ/∂θ = −1`` at every angle: no driver is singular at 0 or ±π.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..model import Model, Topology, dot_constants
from .measure import array_namespace

__all__ = [
    "phi",
    "phi_q",
    "nu",
    "gamma",
    "driver_values",
    "no_motion",
    "row_slots",
    "local_jacobian",
    "SLOTS_PER_ROW",
    "length_scale",
    "row_scales",
    "coordinate_scales",
    "driver_conditioning",
]

SLOTS_PER_ROW = 6  # the widest row (an angle driver: axis, from, to)

Motion = Callable[[jax.Array], jax.Array]


# ---------------------------------------------------------------------- row functions
def _dot_row(x, c):
    """``(r₁ − r₀)·(r₃ − r₂) − c``."""
    return jnp.dot(x[1] - x[0], x[3] - x[2]) - c


def _angle_sc(axis, v, w):
    """``(sin, cos)`` (times ``|v⊥||w⊥|``) of the rotation about `axis` from `v` to `w`."""
    aa = jnp.dot(axis, axis)
    s = jnp.dot(jnp.cross(v, w), axis) / jnp.sqrt(aa)
    c = jnp.dot(v, w) - jnp.dot(v, axis) * jnp.dot(w, axis) / aa
    return s, c


@jax.custom_jvp
def _wrapped(s, c, theta):
    """``φ − θ`` wrapped to ``(−π, π]``, for ``φ = atan2(s, c)``: smooth at every ``φ``. Its
    tangent is that of ``φ − θ``, ``(c ṡ − s ċ)/(s² + c²) − θ̇``, stated (`jax.custom_jvp`) rather
    than autodiff's chain through the rotation by ``−θ`` and ``atan2``: ``ν``, ``γ`` and the
    fits' derivatives differentiate it again, and each order would multiply the longer form."""
    ct, st = jnp.cos(theta), jnp.sin(theta)
    return jnp.arctan2(s * ct - c * st, c * ct + s * st)


@_wrapped.defjvp
def _wrapped_jvp(primals, tangents):
    s, c, theta = primals
    ds, dc, dtheta = tangents
    return _wrapped(s, c, theta), (c * ds - s * dc) / (s**2 + c**2) - dtheta


def _angle_row(x, theta):
    return _wrapped(*_angle_sc(x[1] - x[0], x[3] - x[2], x[5] - x[4]), theta)


def _position_row(x, axis, theta):
    return x[0][axis] - theta


def base_frame(b1, b2, frame=((0, 1), (2, 1))):
    """Orthonormal right-handed frame ``[e_x, e_y, e_z]`` (columns) with ``s₁ e_{a₁} ∥ b₁`` and
    ``s₂ e_{a₂} ∥ b₁ × b₂`` for ``frame = ((a₁, s₁), (a₂, s₂))``; default ``e_x ∥ b₁``,
    ``e_z ∥ b₁ × b₂``. NumPy in, NumPy out; JAX arrays in: traced by JAX."""
    xp = array_namespace(b1, b2)
    (a1, s1), (a2, s2) = frame
    n = xp.cross(b1, b2)
    e = [None, None, None]
    e[a1] = s1 * b1 / xp.linalg.norm(b1)
    e[a2] = s2 * n / xp.linalg.norm(n)
    a3 = 3 - a1 - a2
    e[a3] = xp.cross(e[(a3 + 1) % 3], e[(a3 + 2) % 3])
    return xp.stack(e, axis=1)


def cardan_sc(R, sequence):
    """``(sin, cos)`` pairs `(3, 2)` of the intrinsic Cardan angles ``α, β, γ`` of ``R``
    for ``R = R_i(α) R_j(β) R_k(γ)``, ``sequence = (i, j, k)``."""
    i, j, k = sequence
    eps = float(np.linalg.det(np.eye(3)[list(sequence)]))  # parity of the permutation
    alpha = (-eps * R[j, k], R[k, k])
    beta = (eps * R[i, k], jnp.sqrt(R[i, i] ** 2 + R[i, j] ** 2))
    gamma = (-eps * R[i, j], R[i, i])
    return jnp.array([alpha, beta, gamma])


def _orientation_row(x, axis, theta, sequence, frame):
    sc = cardan_sc(base_frame(x[1] - x[0], x[3] - x[2], frame), sequence)[axis]
    return _wrapped(sc[0], sc[1], theta)


# ---------------------------------------------------------------------- assembly
def _slots(X: jax.Array) -> jax.Array:
    """``X`` with the all-zero slot appended."""
    return jnp.concatenate([X, jnp.zeros((1, 3), X.dtype)], axis=0)


def _kinds(model: Model, theta: jax.Array):
    """``(row_fn, slot_index (r, s), per-row args)`` for each constraint kind, in row order:
    dot rows, then angle, position and orientation drivers (the order `ModelBuilder` gives)."""
    topo = model.topology
    kinds = [(_dot_row, topo.dot_arrays["slots"], (dot_constants(model),))]
    position = len(topo.dot_rows)
    for kind, fn in (
        ("angle", lambda x, a, th: _angle_row(x, th)),
        ("position", _position_row),
        ("orientation", lambda x, a, th: _orientation_row(x, a, th, topo.sequence, topo.frame)),
    ):
        rows, slots, axes = topo.driver_arrays(kind)
        if not np.array_equal(rows, np.arange(len(rows)) + position - len(topo.dot_rows)):
            raise ValueError("drivers must be ordered angle, position, orientation (as ModelBuilder does)")
        position += len(rows)
        kinds.append((fn, slots, (axes, theta[rows])))
    return [k for k in kinds if len(k[1])]


def phi(model: Model, motion: Motion, q: jax.Array, t: jax.Array) -> jax.Array:
    """Constraint vector ``Φ(q, t)`` `(m,)`; `q` is `(n,)` (or slot-shaped `(P+V, 3)`)."""
    Xz = _slots(q.reshape(-1, 3))
    return jnp.concatenate([jax.vmap(fn)(Xz[slots], *args) for fn, slots, args in _kinds(model, motion(t))])


def no_motion(topology: Topology) -> Motion:
    """``θ(t) = 0``: for the rows that do not depend on the drivers, and for ``φ(q)`` itself."""
    return lambda t: jnp.zeros(topology.n_dof)


def driver_values(model: Model, q: jax.Array) -> jax.Array:
    """``φ(q)`` of every driver (angles wrapped to ``(−π, π]``): the measured driver histories."""
    return phi(model, no_motion(model.topology), q, 0.0)[len(model.topology.dot_rows) :]


def phi_q(model: Model, motion: Motion, q: jax.Array, t: jax.Array) -> jax.Array:
    """Dense Jacobian ``Φ_q`` `(m, n)` by forward-mode autodiff (the reference path)."""
    return jax.jacfwd(phi, argnums=2)(model, motion, q.reshape(-1), t)


def nu(model: Model, motion: Motion, q: jax.Array, t: jax.Array) -> jax.Array:
    """Right-hand side of the velocity equations ``Φ_q q̇ = ν = −Φ_t``."""
    return -jax.jvp(lambda s: phi(model, motion, q, s), (t,), (jnp.ones_like(t),))[1]


def gamma(model: Model, motion: Motion, q: jax.Array, qd: jax.Array, t: jax.Array) -> jax.Array:
    """Right-hand side of ``Φ_q q̈ = γ``: ``γ = −d²/ds² Φ(q + s q̇, t + s)|₀`` by nested `jvp`."""
    path = lambda s: phi(model, motion, q + s * qd, t + s)  # noqa: E731
    d_path = lambda s: jax.jvp(path, (s,), (jnp.ones_like(s),))[1]  # noqa: E731
    zero = jnp.zeros_like(t)
    return -jax.jvp(d_path, (zero,), (jnp.ones_like(zero),))[1]


def row_slots(topology: Topology) -> np.ndarray:
    """Slots touched by each row, `(m, SLOTS_PER_ROW)`, padded with the zero slot."""
    out = np.full((topology.n_constraints, SLOTS_PER_ROW), topology.zero, dtype=np.int32)
    n_dot = len(topology.dot_rows)
    out[:n_dot, :4] = topology.dot_arrays["slots"]
    for kind in ("angle", "position", "orientation"):
        rows, slots, _ = topology.driver_arrays(kind)
        out[n_dot + rows, : slots.shape[1]] = slots
    return out


def local_jacobian(model: Model, motion: Motion, q: jax.Array, t: jax.Array):
    """``Φ`` `(m,)` and each row's gradient with respect to its own slots `(m, SLOTS_PER_ROW, 3)`:
    the nonzeros of ``Φ_q``, laid out as `row_slots`. Costs one small reverse pass per kind."""
    Xz = _slots(q.reshape(-1, 3))
    values, grads = [], []
    for fn, slots, args in _kinds(model, motion(t)):
        v, g = jax.vmap(jax.value_and_grad(fn))(Xz[slots], *args)
        values.append(v)
        grads.append(jnp.pad(g, ((0, 0), (0, SLOTS_PER_ROW - slots.shape[1]), (0, 0))))
    return jnp.concatenate(values), jnp.concatenate(grads)


# ---------------------------------------------------------------------- scales (docs/method.md §12)
def length_scale(model: Model) -> jax.Array:
    """The model's length ``ℓ``: the RMS of its segment lengths (1 without segments)."""
    if not len(model.topology.segments):
        return jnp.ones(())
    return jnp.sqrt(jnp.mean(jnp.asarray(model.lengths) ** 2))


def row_scales(model: Model) -> jax.Array:
    """``s`` `(m,)`: the size of each row of ``Φ``, so that ``Φ_r / s_r`` is a pure number in
    any unit of length. Rigid rows ``v·w − |v||w| cos θ``: ``L_v L_w`` (1 for a unit vector);
    angle and orientation drivers: 1 (rad); position drivers: ``ℓ`` (`length_scale`)."""
    topo = model.topology
    arr = topo.dot_arrays
    length = jnp.concatenate([jnp.asarray(model.lengths, jnp.float64), jnp.ones(1)])
    kinds = np.array([d.kind for d in topo.drivers])
    drivers = jnp.where(jnp.asarray(kinds == "position"), length_scale(model), 1.0) if len(kinds) else jnp.zeros(0)
    return jnp.concatenate([length[arr["length_v"]] * length[arr["length_w"]], drivers])


def coordinate_scales(model: Model) -> jax.Array:
    """`(n,)`: ``ℓ`` for point coordinates, 1 for unit-vector coordinates: ``q / c`` is a pure
    number, and so are the entries of ``diag(1/s) Φ_q diag(c)``."""
    topo = model.topology
    return jnp.concatenate([jnp.full(3 * topo.n_points, length_scale(model)), jnp.ones(3 * topo.n_vectors)])


def driver_conditioning(model: Model, q: jax.Array) -> jax.Array:
    """How far each driver is from its singular poses, `(n_dof,)` in ``[0, 1]`` (0: singular).

    Angle drivers: ``min(|v × â|/|v|, |w × â|/|w|)``, the sines of the angles of ``v`` and ``w``
    to the axis (an angle about ``â`` is undefined when either lies along it). Orientation
    drivers: ``min(|b₁ × b₂|/(|b₁||b₂|), cos β)``, the base frame's basis and the distance from
    gimbal lock of its Cardan sequence. Position drivers: 1."""
    topo = model.topology
    Xz = _slots(q.reshape(-1, 3))
    out = jnp.ones(topo.n_dof)

    def sine(a, v):
        return jnp.linalg.norm(jnp.cross(a, v)) / (jnp.linalg.norm(a) * jnp.linalg.norm(v))

    rows, slots, _ = topo.driver_arrays("angle")
    if len(rows):
        x = Xz[slots]  # (k, 6, 3)
        a, v, w = x[:, 1] - x[:, 0], x[:, 3] - x[:, 2], x[:, 5] - x[:, 4]
        out = out.at[rows].set(jnp.minimum(jax.vmap(sine)(a, v), jax.vmap(sine)(a, w)))
    rows, slots, _ = topo.driver_arrays("orientation")
    if len(rows):
        i, j, _ = topo.sequence

        def orientation(x):
            b1, b2 = x[1] - x[0], x[3] - x[2]
            R = base_frame(b1, b2, topo.frame)
            return jnp.minimum(sine(b1, b2), jnp.sqrt(R[i, i] ** 2 + R[i, j] ** 2))

        out = out.at[rows].set(jax.vmap(orientation)(Xz[slots]))
    return out
