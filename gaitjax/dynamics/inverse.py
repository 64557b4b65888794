"""Inverse dynamics in natural coordinates (docs/method.md §7): multipliers, net moments,
intersegmental reactions and base residuals for every frame, in one jitted, vmapped call.

```python
result = inverse_dynamics(model, inertia, kinematics, make_loads(topology, {...}))
result.column("moment/knee_r_flexion")  # (T,) net moment about the knee axis
result.columns()                         # every number, by name
```

``M q̈ + Φ_qᵀ λ = g`` ⇒ ``Φ_qᵀ λ = g − M q̈ − (velocity terms)``, with ``g`` gravity plus the
applied loads. **Sign conventions:**

- `moment[:, k] = −λ_k` of driver ``k`` (``Φ = φ(q) − θ(t)``): the generalized force that tends
  to *increase* that driver's coordinate (as OpenSim reports it) — N·m about the driver's axis
  for angles (the right-hand rule about ``â``), N along the lab axis for base positions, the
  Cardan-angle generalized forces for the base orientation.
- `reaction_force[:, j]`: the force of the proximal body (nearer the base) on the distal one,
  lab frame; `reaction_moment[:, j]`: the proximal body's total moment on the distal one about
  the joint centre (its first shared point), lab frame — constraint moments and the net joint
  moment together.
- `base_force`, `base_moment`: the residual wrench the environment must add to the base body
  (lab frame; moment about the base body's first point): the dynamic inconsistency of the
  kinematics and the measured loads.

Two paths: ``tree`` (open trees: ``Φ_qᵀ λ`` by backward substitution from the leaves, body by
body, and the reactions as subtree sums of inertial minus applied wrenches — Newton–Euler on
each subtree) and ``dense`` (the reference: ``M`` and the velocity terms from the Lagrangian by
autodiff, ``Φ_q`` by `jacfwd`, least squares, and the expanded system of
`gaitjax.dynamics.expanded` for the reactions; any model, redundant constraints included).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property, lru_cache, partial
from typing import Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..kinematics.checks import CHECK_TOL, SINGULAR, Check, backward_error, enforce, singularity_checks
from ..kinematics.constraints import coordinate_scales, local_jacobian, no_motion, phi_q, row_scales
from ..kinematics.consistency import KinematicsError
from ..kinematics.measure import require_x64
from ..kinematics.solve import (
    dense_singularity,
    resolve_method,
    tree_factor,
    tree_solve_transposed,
    tree_structure,
)
from ..model import Model, Topology
from ..programs import FrameProgram, chunk_by_method
from .expanded import expansion, phi_expanded
from .inertia import BodyInertia
from .loads import LoadError, Loads, load_wrench_y, no_loads
from .mass import BASIS, body_kinds, body_mass, generalized_points, kinetic
from .tree import layout

__all__ = [
    "Column",
    "InverseDynamics",
    "InertiaError",
    "dynamics_frame",
    "inverse_dynamics",
    "prepare_programs",
    "support_moment",
    "trial_dynamics",
]


class InertiaError(ValueError):
    """Inertial parameters that do not fit the model."""


class Column(NamedTuple):
    """What one column of an `InverseDynamics` result holds."""

    quantity: str  # moment | force (base position drivers) | reaction_force | reaction_moment | residual_*
    joint: str  # joint name, or the base body's name
    side: str  # 'right', 'left' or ''
    axis: str  # driver name, or 'x', 'y', 'z' (lab)
    unit: str


def _side(name: str) -> str:
    for tag, side in (("_r", "right"), ("_l", "left")):
        if name.endswith(tag) or f"{tag}_" in name:
            return side
    return ""


@dataclass(frozen=True)
class InverseDynamics:
    """Inverse dynamics of a trial (sign conventions in the module docstring).

    **Fields:** `t` `(T,)`; `lam` `(T, m)` multipliers ``λ`` in the row order of ``Φ``;
    `residual` `(T,)` max|Φ_qᵀ λ − (g − M q̈ − …)| (N, N·m; nonzero only for redundant or
    inconsistent constraint sets); `moment` `(T, n_dof)` per driver; `reaction_force`,
    `reaction_moment` `(T, J, 3)` per joint; `base_force`, `base_moment` `(T, 3)`; the
    self-checks (docs/method.md §12): `error` `(T,)` the componentwise backward error of
    ``Φ_qᵀ λ = …``, `pivot` `(T, B)` each body's smallest relative pivot, `flagged` `(T,)` the
    frames failing either, `issues` a sentence per failed check; static `topology` and
    `method`."""

    topology: Topology
    method: str
    t: jax.Array
    lam: jax.Array
    residual: jax.Array
    moment: jax.Array
    reaction_force: jax.Array
    reaction_moment: jax.Array
    base_force: jax.Array
    base_moment: jax.Array
    error: jax.Array
    pivot: jax.Array
    flagged: jax.Array
    issues: tuple[str, ...] = ()

    def labels(self) -> tuple[tuple[str, Column], ...]:
        """``(key, Column)`` for every reported number, in `columns` order."""
        return _column_labels(self.topology)

    def columns(self) -> dict[str, np.ndarray]:
        """Every reported number as named `(T,)` columns (keys as in `labels`)."""
        return {key: self._table[:, i] for i, (key, _) in enumerate(self.labels())}

    def column(self, key: str) -> np.ndarray:
        """One named column; a bare driver name means ``moment/<driver>``."""
        index = _column_index(self.topology)
        i = index.get(key, index.get(f"moment/{key}"))
        if i is None:
            raise KeyError(
                f"no column {key!r}; drivers: {list(self.topology.driver_names)}; "
                "other keys look like 'reaction_force/<joint>/x'"
            )
        return self._table[:, i]

    @cached_property
    def _table(self) -> np.ndarray:
        """`(T, columns)`: every column, made once (plots and tables ask for hundreds)."""
        T = self.t.shape[0]
        return np.concatenate(
            [
                np.asarray(self.moment),
                np.asarray(self.reaction_force).reshape(T, -1),
                np.asarray(self.reaction_moment).reshape(T, -1),
                np.asarray(self.base_force),
                np.asarray(self.base_moment),
            ],
            axis=1,
        )


@lru_cache(maxsize=32)
def _column_labels(topo: Topology) -> tuple[tuple[str, Column], ...]:
    base = topo.bodies[topo.base].name
    out = []
    for d in topo.drivers:
        joint = topo.joints[d.joint].name if d.joint >= 0 else base
        qty, unit = ("force", "N") if d.kind == "position" else ("moment", "N·m")
        out.append((f"moment/{d.name}", Column(qty, joint, _side(joint), d.name, unit)))
    for qty, unit in (("reaction_force", "N"), ("reaction_moment", "N·m")):
        for j in topo.joints:
            for ax in "xyz":
                out.append((f"{qty}/{j.name}/{ax}", Column(qty, j.name, _side(j.name), ax, unit)))
    for qty, unit in (("residual_force", "N"), ("residual_moment", "N·m")):
        for ax in "xyz":
            out.append((f"{qty}/{base}/{ax}", Column(qty, base, "", ax, unit)))
    return tuple(out)


@lru_cache(maxsize=32)
def _column_index(topo: Topology) -> dict[str, int]:
    return {key: i for i, (key, _) in enumerate(_column_labels(topo))}


jax.tree_util.register_dataclass(
    InverseDynamics,
    data_fields=[
        "t",
        "lam",
        "residual",
        "moment",
        "reaction_force",
        "reaction_moment",
        "base_force",
        "base_moment",
        "error",
        "pivot",
        "flagged",
    ],
    meta_fields=["topology", "method", "issues"],
)


def support_moment(result: InverseDynamics, extensors: Mapping[str, float]) -> np.ndarray:
    """Winter's support moment `(T,)`: ``Σ sign · moment`` over `extensors`, column key (or
    driver name) → ``+1`` where that column is positive in extension, ``−1`` where in flexion."""
    return sum(float(s) * result.column(k) for k, s in extensors.items())


# ---------------------------------------------------------------------- per frame
def _wrench(y, Qy):
    """Resultant `(B, 3)` and moment about ``r_i`` `(B, 3)` of generalized forces ``Qy`` on ``y``:
    the virtual power ``Qy₀·v + Σ_k Qy_k·(ω × e_k)``."""
    return Qy[:, 0], jnp.sum(jnp.cross(y[:, 1:], Qy[:, 1:]), axis=1)


def _pullback(topo: Topology, bm, q, Qy, n_rows: int, index=None):
    """``Q = Jᵀ Qy`` on the rows of ``q`` `(n_rows, 3)`, summed over bodies sharing a slot."""
    Xz = jnp.concatenate([q.reshape(-1, 3), jnp.zeros((1, 3), q.dtype)], axis=0)
    Q = jnp.zeros((n_rows + 1, 3), q.dtype)
    for k in body_kinds(topo):
        idx = k.slots if index is None else index[k.name]
        f = jax.vmap(BASIS[k.name])
        _, vjp = jax.vjp(lambda x: f(x, bm.scale[k.bodies]), Xz[idx])  # noqa: B023 (used at once)
        Q = Q.at[idx].add(vjp(Qy[k.bodies])[0])
    return Q[:n_rows]


def _applied(topo: Topology, bm, y, loads: Loads, f, p, n, gravity):
    """Applied generalized forces on every body's ``y`` `(B, 4, 3)`: gravity and the loads."""
    A = bm.S[:, :, 0, None] * gravity
    Wl = load_wrench_y(loads.bodies, loads.local, y, bm.to_local, f, p, n)
    if loads.bodies:
        A = A.at[np.array(loads.bodies)].add(Wl)
    return A


def _tree_frame(model: Model, inertia, loads, gravity, q, qd, qdd, f, p, n):
    topo = model.topology
    lay = layout(topo)
    bm = body_mass(model, inertia, q)
    y, _, ydd = generalized_points(topo, bm, q, qd, qdd)
    Qy = jnp.einsum("bkl,bli->bki", bm.S, ydd) - _applied(topo, bm, y, loads, f, p, n, gravity)
    Q = _pullback(topo, bm, q, Qy, topo.n_slots)
    # Φ_qᵀ λ = −Q by backward substitution, leaves first.
    _, grads = local_jacobian(model, no_motion(topo), q, 0.0)
    struct = tree_structure(topo)
    factors, pivot = tree_factor(model, struct, grads)
    lam = tree_solve_transposed(topo, struct, factors, -Q.reshape(-1))
    JT = jnp.zeros((topo.n_slots + 1, 3), q.dtype).at[lay.slots].add(grads * lam[:, None, None])
    s = row_scales(model)
    norms = jnp.zeros((topo.n_slots + 1, 3), q.dtype).at[lay.slots].add(jnp.abs(grads) / s[:, None, None])
    residual = jnp.max(jnp.abs(JT[:-1] + Q))
    error = _multiplier_error(model, (JT[:-1] + Q).reshape(-1), norms[:-1].reshape(-1), lam, -Q.reshape(-1))
    # Reactions: inertial minus applied wrenches summed over each subtree, leaves first.
    X = q.reshape(-1, 3)
    F, M = _wrench(y, Qy)
    r0 = y[:, 0]
    J = len(topo.joints)
    rf = jnp.zeros((J, 3), q.dtype)
    rm = jnp.zeros((J, 3), q.dtype)
    for bodies in lay.levels:
        c = X[lay.centre[bodies]]
        Mc = M[bodies] + jnp.cross(r0[bodies] - c, F[bodies])
        rf = rf.at[lay.joint_of[bodies]].set(F[bodies])
        rm = rm.at[lay.joint_of[bodies]].set(Mc)
        par = lay.proximal[bodies]
        F = F.at[par].add(F[bodies])
        M = M.at[par].add(Mc + jnp.cross(c - r0[par], F[bodies]))
    return lam, residual, error, pivot, rf, rm, F[topo.base], M[topo.base]


def _dense_frame(model: Model, inertia, loads, gravity, q, qd, qdd, f, p, n):
    topo = model.topology
    bm = body_mass(model, inertia, q)
    y = generalized_points(topo, bm, q)
    A = _applied(topo, bm, y, loads, f, p, n, gravity)

    def lagrange(index, qq, qqd, qqdd):
        """``d/dt ∂T/∂q̇ − ∂T/∂q`` by autodiff of ``T(q, q̇)``."""
        dT = jax.grad(lambda a, b: kinetic(topo, bm, a, b, index), argnums=(0, 1))
        _, ddt = jax.jvp(lambda a, b: dT(a, b)[1], (qq, qqd), (qqd, qqdd))
        return ddt - dT(qq, qqd)[0]

    R = lagrange(None, q, qd, qdd) - _pullback(topo, bm, q, A, topo.n_slots).reshape(-1)
    J = phi_q(model, no_motion(topo), q, 0.0)
    JT = J.T
    lam = jnp.linalg.lstsq(JT, -R)[0]
    residual = jnp.max(jnp.abs(JT @ lam + R))
    error = _multiplier_error(model, JT @ lam + R, jnp.sum(jnp.abs(J) / row_scales(model)[:, None], axis=0), lam, -R)
    pivot = dense_singularity(model, J)[1]
    # Expanded system: each body on its own copies.
    ex = expansion(topo)
    gather = ex.source[:-1]
    qe, qde, qdde = (
        jnp.concatenate([a.reshape(-1, 3), jnp.zeros((1, 3), q.dtype)])[gather].reshape(-1) for a in (q, qd, qdd)
    )
    index = {k.name: np.stack([ex.copies[b] for b in k.bodies]) for k in body_kinds(topo)}
    n_copies = len(gather)
    Re = lagrange(index, qe, qde, qdde) - _pullback(topo, bm, qe, A, n_copies, index).reshape(-1)
    JTe = jax.jacfwd(lambda a: phi_expanded(model, no_motion(topo), a, 0.0))(qe).T
    lam_e = jnp.linalg.lstsq(JTe, -Re)[0]
    Qc = -(JTe @ (ex.coupling * lam_e).T).T.reshape(-1, n_copies, 3)  # (J + 1, copies, 3)
    Xe = qe.reshape(-1, 3)
    c = Xe[ex.centre]
    force = jnp.sum(jnp.where((ex.distal & ex.is_point)[..., None], Qc, 0.0), axis=1)
    arm = jnp.where(ex.is_point[:, None], Xe[None] - c[:, None], Xe[None])
    moment = jnp.sum(jnp.where(ex.distal[..., None], jnp.cross(arm, Qc), 0.0), axis=1)
    return lam, residual, error, pivot, force[:-1], moment[:-1], force[-1], moment[-1]


def _multiplier_error(model: Model, residual, column_norms, lam, b):
    """Backward error of ``Φ_qᵀ λ = b`` scaled as ``Φ̃ᵀ (s λ) = c b`` (``Φ̃ = diag(1/s) Φ_q
    diag(c)``, `row_scales`, `coordinate_scales`: the same in any unit of length);
    `column_norms` ``Σ_r |Φ_q,rc|/s_r`` `(n,)`."""
    c = coordinate_scales(model)
    return backward_error(c * residual, jnp.max(c * column_norms), row_scales(model) * lam, c * b)


def dynamics_frame(model: Model, inertia: BodyInertia, loads: Loads, gravity, q, qd, qdd, *, method: str):
    """One frame: ``(λ, residual, backward error, pivot, reaction forces, reaction moments, base
    force, base moment)`` (see `InverseDynamics`); `loads` holds that frame's `(L, 3)` arrays."""
    frame = _tree_frame if method == "tree" else _dense_frame
    return frame(model, inertia, loads, gravity, q, qd, qdd, loads.force, loads.point, loads.moment)


def _result(
    topology: Topology, method: str, t, lam, res, error, pivot, rf, rm, bf, bmom, flagged, issues=()
) -> InverseDynamics:
    return InverseDynamics(
        topology,
        method,
        t,
        lam,
        res,
        -lam[:, len(topology.dot_rows) :],
        rf,
        rm,
        bf,
        bmom,
        error,
        pivot,
        flagged,
        issues,
    )


def trial_dynamics(model: Model, inertia: BodyInertia, loads: Loads, gravity, t, q, qd, qdd, method: str):
    """`inverse_dynamics` of a whole trial as one traceable function (for objectives that
    differentiate through it: `gaitjax.fitting`); the arrays are JAX arrays `(T, …)`."""
    frame = partial(dynamics_frame, model, inertia, gravity=gravity, method=method)
    out = jax.vmap(lambda L, a, b, c: frame(L, q=a, qd=b, qdd=c))(loads, q, qd, qdd)
    flagged = (out[2] > CHECK_TOL) | (jnp.min(out[3], axis=1) < SINGULAR)
    return _result(model.topology, method, t, *out, flagged)


def _program_frame(consts, frame, method):
    model, inertia, gravity = consts
    q, qd, qdd, loads = frame
    return dynamics_frame(model, inertia, loads, gravity, q, qd, qdd, method=method)


#: Inverse dynamics runs 128 frames a call: unlike the projections its per-frame time grows at
#: small chunks (measured on the 33-body model at 10,000 frames: 94 µs/frame in chunks of 128,
#: 158 in chunks of 32), and a short trial's padding costs it little (~0.03 s a walking trial).
_PROGRAM = FrameProgram("inverse_dynamics", _program_frame, chunk=lambda options: chunk_by_method(options, 128))


def _check(model: Model, inertia: BodyInertia, kinematics, loads: Loads | None):
    topo = model.topology
    require_x64()
    B = len(topo.bodies)
    for name, shape in (("mass", (B,)), ("com", (B, 3)), ("inertia", (B, 3, 3))):
        a = np.asarray(getattr(inertia, name))
        if a.shape != shape:
            raise InertiaError(
                f"BodyInertia.{name} must have shape {shape} (one per body of the model, "
                f"in Topology.bodies order), got {a.shape}"
            )
        if not np.isfinite(a).all():
            raise InertiaError(f"BodyInertia.{name} has NaN or infinite entries")
    if (np.asarray(inertia.mass) < 0).any():
        bad = [topo.bodies[i].name for i in np.nonzero(np.asarray(inertia.mass) < 0)[0]]
        raise InertiaError(f"negative masses for bodies {bad}")
    q = np.asarray(kinematics.q)
    T = q.shape[0]
    for name in ("q", "qd", "qdd"):
        a = np.asarray(getattr(kinematics, name))
        if a.shape != (T, topo.n_coordinates):
            raise KinematicsError(
                f"kinematics.{name} must have shape ({T}, {topo.n_coordinates}) for this model, got {a.shape}"
            )
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            raise KinematicsError(f"kinematics.{name} has NaN at frames {np.nonzero(bad)[0][:8].tolist()}")
    if np.shape(kinematics.t) != (T,):
        raise KinematicsError(f"kinematics.t must have shape ({T},), got {np.shape(kinematics.t)}")
    if loads is None:
        return no_loads(T)
    if loads.n_frames != T:
        raise LoadError(
            f"the loads have {loads.n_frames} frames but the kinematics {T}; resample the "
            "loads to the kinematics' times"
        )
    if loads.bodies and max(loads.bodies) >= B:
        raise LoadError("the loads were made for another model (body index out of range)")
    return loads


def inverse_dynamics(
    model: Model,
    inertia: BodyInertia,
    kinematics,
    loads: Loads | None = None,
    *,
    gravity=(0.0, -9.81, 0.0),
    method: str = "auto",
    throw: bool = True,
) -> InverseDynamics:
    """Multipliers, net moments, reactions and base residuals at every frame.

    **Arguments:**
    - `model`: the `Model` the kinematics were computed with.
    - `inertia`: `BodyInertia` of every body (body frames of `gaitjax.dynamics.inertia`).
    - `kinematics`: anything with `t` `(T,)` and `q`, `qd`, `qdd` `(T, n)` —
      `consistent_kinematics` or the non-consistent `spline_kinematics`.
    - `loads`: from `make_loads` (``None``: gravity only).
    - `gravity`: lab acceleration of gravity (m/s²); default ``−9.81`` along lab y.
    - `method`: ``auto`` (``tree`` where the model is an open tree, else ``dense``), ``tree``
      or ``dense``.
    - `throw`: raise `FlaggedFramesError` naming the frames whose multipliers fail their check
      (``Φ_qᵀ λ`` off its right-hand side by more than `CHECK_TOL` in backward error, or a body
      block near singular: docs/method.md §12); ``False``: return them flagged.

    **Returns:** `InverseDynamics`.
    """
    loads = _check(model, inertia, kinematics, loads)
    method, g = resolve_method(model.topology, method), _gravity(gravity)
    frames = (kinematics.q, kinematics.qd, kinematics.qdd, replace(loads, names=()))
    out = _PROGRAM((model, inertia.numpy(), g), frames, method=method)
    error, pivot = out[2], out[3]
    fix = (
        "Inverse dynamics at a singular pose, or of kinematics off the constraints, has no unique answer: check "
        "the kinematics at those frames (consistent_kinematics flags them), or trim them."
    )
    checks = [
        Check("Φ_qᵀ λ = g − M q̈ − … does not hold", "backward error", error, CHECK_TOL, fix),
        *singularity_checks(model.topology, pivot, np.ones((len(error), 0)), fix),
    ]
    flagged, issues = enforce("inverse_dynamics", checks, throw)
    return _result(model.topology, method, np.asarray(kinematics.t), *out, flagged, issues)


def prepare_programs(model: Model, inertia: BodyInertia, loads: Loads | None = None, *, method: str = "auto") -> None:
    """Start loading or compiling `inverse_dynamics`' program for models of `model`'s structure
    and loads of `loads`' structure (bodies, local flags) in the background."""
    n = model.topology.n_coordinates
    loads = no_loads(1) if loads is None else loads
    one = replace(
        loads,
        force=np.zeros((1, *loads.force.shape[1:])),
        point=np.zeros((1, *loads.point.shape[1:])),
        moment=np.zeros((1, *loads.moment.shape[1:])),
        names=(),
    )
    frame = (np.zeros((1, n)), np.zeros((1, n)), np.zeros((1, n)), one)
    _PROGRAM.prepare((model, inertia.numpy(), np.zeros(3)), frame, method=resolve_method(model.topology, method))


def _gravity(gravity) -> np.ndarray:
    g = np.asarray(gravity, dtype=np.float64)
    if g.shape != (3,):
        raise ValueError(f"gravity must be a 3-vector, got shape {g.shape}")
    return g
