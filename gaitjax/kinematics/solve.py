"""Per-frame solvers: least-squares Newton–Raphson projection onto ``Φ = 0`` and the velocity
and acceleration equations ``Φ_q q̇ = ν``, ``Φ_q q̈ = γ`` (docs/method.md §3–4).

Two interchangeable paths:
- ``dense``: the reference. ``Φ_q`` by `jax.jacfwd`, Gauss–Newton steps by SVD least squares
  (any model, redundant constraints and closed loops included).
- ``tree``: for open trees. Each body *owns* the slots it does not share with a body nearer the
  base, and the rows whose deepest slot it owns. Ordered by depth, ``Φ_q`` is then block lower
  triangular with square diagonal blocks of at most 12 × 12, so ``Φ_q x = b`` is a forward
  substitution from the base to the leaves and ``Φ_qᵀ λ = b`` a backward one from the leaves to
  the base, bodies of one depth batched together; the diagonal blocks, which need no order, are
  inverted all blocks of one size at once.
Both take and return one frame; `vmap` runs them over a trial.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..model import Model, Topology
from .checks import backward_error
from .constraints import (
    Motion,
    coordinate_scales,
    driver_conditioning,
    gamma,
    length_scale,
    local_jacobian,
    nu,
    phi,
    phi_q,
    row_scales,
    row_slots,
)

__all__ = [
    "Factorization",
    "FrameSolution",
    "block_inverses",
    "cholesky",
    "cholesky_solve",
    "dense_singularity",
    "linear_solver",
    "owned_blocks",
    "slot_bodies",
    "small_inverse",
    "solve_frame",
    "tree_factor",
    "tree_solve_transposed",
    "tree_structure",
    "TreeStructure",
]


@dataclass(frozen=True)
class _Group:
    """Bodies of one depth whose diagonal blocks have the same size ``3C × 3C``.

    `rows` `(nb, 3C)`: their constraint rows. `own` `(nb, 3C, S, C)`: one-hot, which owned slot
    each row slot is (all zero for slots of nearer bodies). `known` `(nb, 3C, S)`: where to find
    each row slot in the solution so far (0: the zero row, for own and zero slots). `bodies`
    `(nb,)`; `slots` `(nb, C)` the owned slots, the block columns' order; `points` `(nb, 3C)`:
    whether each block column is a point coordinate."""

    rows: np.ndarray
    own: np.ndarray
    known: np.ndarray
    bodies: np.ndarray
    slots: np.ndarray
    points: np.ndarray


@dataclass(frozen=True)
class TreeStructure:
    """Block lower-triangular layout of ``Φ_q`` (see module docstring).

    `levels` holds the groups of each depth, base first; groups of one depth are independent.
    A solve concatenates the groups' unknowns in that order; `order` `(P+V,)` maps each slot to
    its row in that concatenation."""

    levels: tuple[tuple[_Group, ...], ...]
    order: np.ndarray

    @property
    def groups(self) -> tuple[_Group, ...]:
        return tuple(g for groups in self.levels for g in groups)


def ownership(topology: Topology) -> tuple[np.ndarray, np.ndarray] | None:
    """``(owner, row_owner)``: the body owning each slot (the nearest the base holding it) and
    each constraint row (the owner of its deepest slot); `None` for a closed loop (a slot or a
    row shared by two bodies of one depth)."""
    level = topology.body_levels
    owner = np.full(topology.n_slots, -1)
    for b in sorted(range(len(topology.bodies)), key=lambda b: level[b]):
        body = topology.bodies[b]
        for s in body.points + (body.vector,):
            if owner[s] == -1:
                owner[s] = b
            elif owner[s] != b and level[owner[s]] == level[b]:
                return None  # shared by two bodies of equal depth: a loop
    slots = row_slots(topology)
    row_owner = []
    for r in slots:
        bodies = {owner[s] for s in r if s != topology.zero}
        deepest = max(level[b] for b in bodies)
        at_depth = {b for b in bodies if level[b] == deepest}
        if len(at_depth) != 1:
            return None
        row_owner.append(at_depth.pop())
    return owner, np.array(row_owner)


def owned_blocks(topology: Topology) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] | None:
    """The diagonal blocks of ``Φ_q`` in the tree order: ``(depth, C)`` → ``(rows, slots,
    bodies)``, `(nb, 3C)`, `(nb, C)` and `(nb,)`, of the bodies of that depth owning ``C`` slots
    each (`ownership`); `None` when a body's block is not square (closed loops, redundant or
    missing rows)."""
    owned_by = ownership(topology)
    if owned_by is None:
        return None
    owner, row_owner = owned_by
    level = topology.body_levels
    groups: dict[tuple[int, int], list] = {}
    for b in range(len(topology.bodies)):
        rows, own = np.nonzero(row_owner == b)[0], np.nonzero(owner == b)[0]
        if len(rows) != 3 * len(own):
            return None
        if len(own):
            groups.setdefault((level[b], len(own)), []).append((rows, own, b))
    return {
        key: (np.stack([r for r, _, _ in g]), np.stack([o for _, o, _ in g]), np.array([b for *_, b in g]))
        for key, g in groups.items()
    }


@lru_cache(maxsize=64)
def tree_structure(topology: Topology) -> TreeStructure | None:
    """The tree layout of `topology`, or `None` when ``Φ_q`` has no such structure (closed
    loops, redundant constraints): those models use the dense path."""
    blocks = owned_blocks(topology)
    if blocks is None:
        return None
    slots = row_slots(topology)
    by_level: dict[int, list] = {}
    for (depth, _), block in sorted(blocks.items()):
        by_level.setdefault(depth, []).append(block)
    position = np.zeros(topology.n_slots + 1, dtype=np.int32)  # 0: the zero row
    filled = 1
    levels = []
    for _, by_size in sorted(by_level.items()):
        groups, solved_here = [], []
        for rows, owned, bodies in by_size:
            row_slot = slots[rows]  # (nb, 3C, S)
            own = (row_slot[..., None] == owned[:, None, None, :]).astype(np.float64)
            points = np.repeat(owned < topology.n_points, 3, axis=1)
            groups.append(_Group(rows, own, position[row_slot], bodies, owned, points))  # sees nearer depths only
            solved_here.append(owned.ravel())
        for owned in solved_here:
            position[owned] = filled + np.arange(len(owned))
            filled += len(owned)
        levels.append(tuple(groups))
    return TreeStructure(tuple(levels), position[: topology.n_slots] - 1)


# ---------------------------------------------------------------------- tree linear algebra
def small_inverse(A: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Inverse of a batch of small matrices `(..., k, k)` by Gauss–Jordan elimination with
    partial pivoting (elementwise work that XLA fuses across the batch, instead of one LAPACK
    call per matrix), and the smallest pivot magnitude of each matrix `(...,)`: near zero for a
    near-singular matrix whose rows have unit size (`block_inverses`)."""
    k = A.shape[-1]
    M = jnp.concatenate([A, jnp.broadcast_to(jnp.eye(k, dtype=A.dtype), A.shape)], axis=-1)
    idx = jnp.arange(k)

    def eliminate(j, state):
        M, smallest = state
        column = lax.dynamic_index_in_dim(M, j, axis=-1, keepdims=False)
        p = jnp.argmax(jnp.where(idx >= j, jnp.abs(column), -1.0), axis=-1)
        row_p = jnp.take_along_axis(M, p[..., None, None], axis=-2)
        row_j = lax.dynamic_index_in_dim(M, j, axis=-2, keepdims=True)
        M = jnp.where((idx == p[..., None])[..., None], row_j, M)  # row p ← row j
        value = lax.dynamic_index_in_dim(row_p, j, axis=-1, keepdims=True)
        pivot = row_p / value
        M = M - lax.dynamic_index_in_dim(M, j, axis=-1, keepdims=True) * pivot  # clear column j
        return jnp.where((idx == j)[:, None], pivot, M), jnp.fmin(smallest, jnp.abs(value[..., 0, 0]))

    M, smallest = lax.fori_loop(0, k, eliminate, (M, jnp.full(A.shape[:-2], jnp.inf, A.dtype)))
    return M[..., k:], smallest


def cholesky(A: jax.Array) -> jax.Array:
    """Lower-triangular ``L`` with ``A = L Lᵀ`` of a symmetric positive definite `A` `(k, k)`,
    column by column (elementwise work in a loop of ``k`` steps: under `vmap` no LAPACK call per
    frame, and no LAPACK kernels for a loaded executable to need)."""
    k = A.shape[-1]
    idx = jnp.arange(k)

    def column(j, L):
        v = A[:, j] - L @ L[j]  # L's columns ≥ j are still zero
        return L.at[:, j].set(jnp.where(idx >= j, v / jnp.sqrt(v[j]), 0.0))

    return lax.fori_loop(0, k, column, jnp.zeros_like(A))


def cholesky_solve(L: jax.Array, b: jax.Array) -> jax.Array:
    """``x`` `(k,)` with ``L Lᵀ x = b``, `L` from `cholesky`: forward then backward substitution."""
    k = L.shape[-1]

    def forward(j, y):
        return y.at[j].set((b[j] - L[j] @ y) / L[j, j])  # y's entries ≥ j are still zero

    y = lax.fori_loop(0, k, forward, jnp.zeros_like(b))

    def backward(i, x):
        j = k - 1 - i
        return x.at[j].set((y[j] - L[:, j] @ x) / L[j, j])  # x's entries ≤ j are still zero

    return lax.fori_loop(0, k, backward, jnp.zeros_like(b))


def block_inverses(D: jax.Array, points: np.ndarray, length: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Inverses of a batch of square blocks ``D`` `(nb, k, k)` by one `small_inverse`, and each
    block's smallest relative pivot `(nb,)`.

    Each block is inverted as ``D̃ = diag(1/r) D diag(c)``: ``c = ℓ`` (`length`) on the point
    columns (`points` `(nb, k)` bool) and 1 on the unit-vector ones, ``r`` each row's largest
    entry of ``D diag(c)``. ``D̃`` is the same in any unit of length, its rows have unit size,
    and its pivots are ~1 at a regular pose (0 at a singular one); ``D⁻¹ = diag(c) D̃⁻¹ diag(1/r)``."""
    c = jnp.where(points, length, 1.0)  # (nb, k)
    D = D * c[:, None, :]
    r = jnp.max(jnp.abs(D), axis=-1)
    r = jnp.where(r > 0, r, 1.0)
    inv, piv = small_inverse(D / r[..., None])
    return c[:, :, None] * inv / r[:, None, :], piv


def tree_factor(model: Model, struct: TreeStructure, grads: jax.Array):
    """The factorization of ``Φ_q`` on the tree path from its nonzeros `grads` `(m, S, 3)`
    (`local_jacobian`): per group of `struct`, the rows' gradients on slots of nearer bodies and
    the inverse diagonal blocks (`block_inverses`); and each body's smallest relative pivot
    `(B,)` (1 for bodies owning no slot). The blocks of one size are gathered and inverted
    together, whatever their depth."""
    groups = struct.groups
    sizes = sorted({g.rows.shape[1] for g in groups})
    members = [[i for i, g in enumerate(groups) if g.rows.shape[1] == k] for k in sizes]

    def joined(field, idx):
        return np.concatenate([getattr(groups[i], field) for i in idx])

    factors, length = [None] * len(groups), length_scale(model)
    pivot = jnp.ones(len(model.topology.bodies), grads.dtype)
    for idx in members:
        own = joined("own", idx)
        G = grads[joined("rows", idx)]  # (nb, 3C, S, 3)
        D = jnp.einsum("brsk,brsc->brck", G, own).reshape(G.shape[0], G.shape[1], -1)
        o = G * (own.sum(-1) == 0)[..., None]
        inv, p = block_inverses(D, joined("points", idx), length)
        pivot = pivot.at[joined("bodies", idx)].set(p)
        splits = np.cumsum([groups[i].rows.shape[0] for i in idx])[:-1]
        for i, o_i, inv_i in zip(idx, jnp.split(o, splits), jnp.split(inv, splits), strict=True):
            factors[i] = (o_i, inv_i)
    return factors, pivot


def _tree_solve(struct: TreeStructure, factors, rhs: jax.Array) -> jax.Array:
    """``x`` `(n,)` with ``Φ_q x = rhs``, by block forward substitution from the base to the
    leaves: each depth's unknowns from the right-hand side minus its couplings to the depths
    already solved."""
    solved = [jnp.zeros((1, 3), rhs.dtype)]
    factors = iter(factors)
    for groups in struct.levels:
        known = jnp.concatenate(solved)
        for g in groups:
            off, inv = next(factors)
            b = rhs[g.rows] - jnp.einsum("brsk,brsk->br", off, known[g.known])
            solved.append(jnp.einsum("bij,bj->bi", inv, b).reshape(-1, 3))
    return jnp.concatenate(solved[1:])[struct.order].reshape(-1)


def tree_solve_transposed(topology: Topology, struct: TreeStructure, factors, b: jax.Array) -> jax.Array:
    """``λ`` `(m,)` with ``Φ_qᵀ λ = b`` (`b` `(n,)`; `factors` from `tree_factor`), by block
    backward substitution from the leaves to the base: each body's ``D_bᵀ λ_b`` equals `b` on
    its owned slots less what the rows of deeper bodies already put there."""
    slots = row_slots(topology)
    acc = jnp.concatenate([b.reshape(-1, 3), jnp.zeros((1, 3), b.dtype)])  # + the zero slot
    lam = jnp.zeros(topology.n_constraints, b.dtype)
    for g, (off, inv) in reversed(list(zip(struct.groups, factors, strict=True))):
        lb = jnp.einsum("bji,bj->bi", inv, acc[g.slots].reshape(len(g.rows), -1))
        lam = lam.at[g.rows].set(lb)
        acc = acc.at[slots[g.rows]].add(-off * lb[..., None, None])
    return lam


# ---------------------------------------------------------------------- dense linear algebra
@lru_cache(maxsize=64)
def slot_bodies(topology: Topology) -> np.ndarray:
    """`(P+V,)`: the body nearest the base holding each slot (its owner on the tree path)."""
    level = topology.body_levels
    out = np.zeros(topology.n_slots, dtype=np.int32)
    for b in sorted(range(len(topology.bodies)), key=lambda b: -level[b]):
        body = topology.bodies[b]
        out[list(body.points + (body.vector,))] = b
    return out


def dense_singularity(model: Model, J: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Pseudo-inverse of ``Φ_q`` `(m, n)` and how near singular it is, per body `(B,)`.

    By the SVD of ``J̃ = diag(1/r) Φ_q diag(c)`` (``c``: `coordinate_scales`, ``r``: each row's
    largest entry of ``Φ_q diag(c)``), the same in any unit of length: ``Φ_q⁺ = diag(c) J̃⁺
    diag(1/r)``, singular values below ``10 max(m, n) ε σ₁`` dropped (`jnp.linalg.pinv`'s rule).
    The smallest singular value ``σ_min`` of ``J̃``, whose rows have unit size, is the smallest
    relative change of its rows that makes ``Φ_q`` singular (as a pivot of `block_inverses`);
    it is reported at the body owning the coordinate that moves most in its right singular
    vector (the motion the constraints no longer fix), 1 at the other bodies."""
    c = coordinate_scales(model)
    Jc = J * c
    r = jnp.max(jnp.abs(Jc), axis=1)
    r = jnp.where(r > 0, r, 1.0)
    U, sv, Vt = jnp.linalg.svd(Jc / r[:, None], full_matrices=False)
    keep = sv > 10.0 * max(J.shape) * jnp.finfo(J.dtype).eps * sv[0]
    pinv = (Vt.T * jnp.where(keep, 1.0 / jnp.where(keep, sv, 1.0), 0.0)) @ U.T
    body = jnp.asarray(slot_bodies(model.topology))[jnp.argmax(jnp.abs(Vt[-1])) // 3]
    pivot = jnp.ones(len(model.topology.bodies), J.dtype).at[body].set(sv[-1])
    return c[:, None] * pinv / r[None, :], pivot


# ---------------------------------------------------------------------- one frame
class Factorization(NamedTuple):
    """``Φ_q`` at one pose: `jacobian` (its nonzeros `(m, S, 3)` on the tree path, the dense
    matrix `(m, n)` on the dense one), `inverse` (the tree's inverse blocks, or ``Φ_q⁺``) and
    `pivot` `(B,)`, each body's smallest relative pivot (`block_inverses`, `dense_singularity`)."""

    jacobian: object
    inverse: object
    pivot: jax.Array


@dataclass(frozen=True)
class FrameSolution:
    """One frame of `solve_frame`: `q`, `qd`, `qdd`; max|Φ| at the start (`phi_initial`) and at
    the solution (`phi_max`), and ``max_r |Φ_r|/s_r`` there (`phi_relative`, `row_scales`);
    `iterations`; the backward errors of ``Φ_q q̇ = ν`` (`velocity_error`) and ``Φ_q q̈ = γ``
    (`acceleration_error`); `pivot` `(B,)` and `conditioning` `(n_dof,)`
    (`driver_conditioning`) at the solution."""

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    phi_initial: jax.Array
    phi_max: jax.Array
    phi_relative: jax.Array
    iterations: jax.Array
    velocity_error: jax.Array
    acceleration_error: jax.Array
    pivot: jax.Array
    conditioning: jax.Array


jax.tree_util.register_dataclass(
    FrameSolution,
    data_fields=[
        "q",
        "qd",
        "qdd",
        "phi_initial",
        "phi_max",
        "phi_relative",
        "iterations",
        "velocity_error",
        "acceleration_error",
        "pivot",
        "conditioning",
    ],
    meta_fields=[],
)


def linear_solver(model: Model, motion: Motion, method: str):
    """``(factor, solve, error)`` for ``Φ_q x = b``: `factor(q, t)` returns ``Φ(q, t)`` and the
    `Factorization` of ``Φ_q`` there; `solve(factorization, b)` returns ``x``;
    `error(factorization, x, b, rows=None)` the normwise backward error of ``x`` in the scaled
    system (over the first `rows` rows: `gaitjax.kinematics.checks.backward_error`)."""
    topo = model.topology
    s, c = row_scales(model), coordinate_scales(model)
    if method == "tree":
        struct = tree_structure(topo)
        slots = row_slots(topo)

        def factor(q, t):
            values, grads = local_jacobian(model, motion, q, t)
            factors, pivot = tree_factor(model, struct, grads)
            return values, Factorization(grads, factors, pivot)

        def solve(fac, b):
            return _tree_solve(struct, fac.inverse, b)

        def products(fac, x):
            def at_rows(v):  # the zero slot is no coordinate
                return jnp.concatenate([v.reshape(-1, 3), jnp.zeros((1, 3), v.dtype)])[slots]

            return (
                jnp.einsum("rsk,rsk->r", fac.jacobian, at_rows(x)),
                jnp.einsum("rsk,rsk->r", jnp.abs(fac.jacobian), at_rows(c)),
            )

    else:

        def factor(q, t):
            J = phi_q(model, motion, q, t)
            return phi(model, motion, q, t), Factorization(J, *dense_singularity(model, J))

        def solve(fac, b):
            return fac.inverse @ b

        def products(fac, x):
            return fac.jacobian @ x, jnp.abs(fac.jacobian) @ c

    def error(fac, x, b, rows=None):
        Ax, row_norms = products(fac, x)  # Φ_q x and Σ_c |Φ_q,rc| c_c
        return backward_error(((Ax - b) / s)[:rows], jnp.max((row_norms / s)[:rows]), x / c, (b / s)[:rows])

    return factor, solve, error


def solve_frame(
    model: Model, motion: Motion, q0: jax.Array, t: jax.Array, *, method: str, tol: float, max_iter: int
) -> FrameSolution:
    """Project `q0` onto ``Φ(q, t) = 0`` (Newton–Raphson, least squares), then solve for
    ``q̇`` and ``q̈`` with the factorization of ``Φ_q`` at the solution, and check both.

    Each iteration factors ``Φ_q`` at the current ``q`` and stops there if ``max_r |Φ_r|/s_r ≤
    tol`` (`row_scales`: the same in any unit of length), so the last factorization is the one
    the velocity and acceleration solves use. A frame that reaches `max_iter` (flagged by
    ``phi_relative > tol``) uses the one before its last step."""
    factor, solve, error = linear_solver(model, motion, method)
    scale = row_scales(model)

    def relative(values):
        return jnp.max(jnp.abs(values) / scale)

    values0 = phi(model, motion, q0, t)

    def cond(state):
        _, _, done, it = state
        return ~done & (it < max_iter)

    def step(state):
        q, _, _, it = state
        values, fac = factor(q, t)
        done = relative(values) <= tol
        q = jnp.where(done, q, q + solve(fac, -values))
        return q, fac, done, it + jnp.where(done, 0, 1)

    no_fac = jax.tree.map(jnp.zeros_like, jax.eval_shape(factor, q0, t)[1])
    init = (q0, no_fac, jnp.zeros((), bool), jnp.zeros((), jnp.int32))
    q, fac, _, iterations = jax.lax.while_loop(cond, step, init)
    values = phi(model, motion, q, t)
    v = nu(model, motion, q, t)
    qd = solve(fac, v)
    g = gamma(model, motion, q, qd, t)
    qdd = solve(fac, g)
    return FrameSolution(
        q,
        qd,
        qdd,
        jnp.max(jnp.abs(values0)),
        jnp.max(jnp.abs(values)),
        relative(values),
        iterations,
        error(fac, qd, v),
        error(fac, qdd, g),
        fac.pivot,
        driver_conditioning(model, q),
    )


def resolve_method(topology: Topology, method: str, structured: bool | None = None) -> str:
    """``auto`` → ``tree`` where the structure allows it (`structured`; default: `tree_structure`
    finds one), else ``dense``."""
    if method not in ("auto", "tree", "dense"):
        raise ValueError(f"method must be 'auto', 'tree' or 'dense', got {method!r}")
    structured = tree_structure(topology) is not None if structured is None else structured
    if method == "tree" and not structured:
        raise ValueError(
            "method='tree' needs an open tree whose bodies each add as many constraints as "
            "coordinates; this model has closed loops or redundant constraints: use 'dense'"
        )
    if method == "auto":
        return "tree" if structured else "dense"
    return method
