"""Per-frame solvers: least-squares Newton–Raphson projection onto ``Φ = 0`` and the velocity
and acceleration equations ``Φ_q q̇ = ν``, ``Φ_q q̈ = γ`` (docs/method.md §3–4).

Two interchangeable paths:
- ``dense``: the reference. ``Φ_q`` by `jax.jacfwd`, Gauss–Newton steps by SVD least squares
  (any model, redundant constraints and closed loops included).
- ``tree``: for open trees. Each body *owns* the slots it does not share with a body nearer the
  base, and the rows whose deepest slot it owns. Ordered by depth, ``Φ_q`` is then block lower
  triangular with square diagonal blocks of at most 12 × 12, so every solve is a forward
  substitution from the base to the leaves, bodies of one depth batched together.
Both take and return one frame; `vmap` runs them over a trial.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..model import Model, Topology
from .constraints import Motion, gamma, local_jacobian, nu, phi, phi_q, row_slots

__all__ = ["FrameSolution", "solve_frame", "tree_structure", "TreeStructure"]


@dataclass(frozen=True)
class _Group:
    """Bodies of one depth whose diagonal blocks have the same size ``3C × 3C``.

    `rows` `(nb, 3C)`: their constraint rows. `own` `(nb, 3C, S, C)`: one-hot, which owned slot
    each row slot is (all zero for slots of nearer bodies). `known` `(nb, 3C, S)`: where to find
    each row slot in the solution so far (0: the zero row, for own and zero slots)."""

    rows: np.ndarray
    own: np.ndarray
    known: np.ndarray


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


def owned_blocks(topology: Topology) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] | None:
    """The diagonal blocks of ``Φ_q`` in the tree order: ``(depth, C)`` → ``(rows, slots)``,
    `(nb, 3C)` and `(nb, C)`, of the bodies of that depth owning ``C`` slots each (`ownership`);
    `None` when a body's block is not square (closed loops, redundant or missing rows)."""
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
            groups.setdefault((level[b], len(own)), []).append((rows, own))
    return {key: (np.stack([r for r, _ in g]), np.stack([o for _, o in g])) for key, g in groups.items()}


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
        for rows, owned in by_size:
            row_slot = slots[rows]  # (nb, 3C, S)
            own = (row_slot[..., None] == owned[:, None, None, :]).astype(np.float64)
            groups.append(_Group(rows, own, position[row_slot]))  # sees nearer depths only
            solved_here.append(owned.ravel())
        for owned in solved_here:
            position[owned] = filled + np.arange(len(owned))
            filled += len(owned)
        levels.append(tuple(groups))
    return TreeStructure(tuple(levels), position[: topology.n_slots] - 1)


# ---------------------------------------------------------------------- tree linear algebra
def small_inverse(A: jax.Array) -> jax.Array:
    """Inverse of a batch of small matrices `(..., k, k)` by Gauss–Jordan elimination with
    partial pivoting: elementwise work that XLA fuses across the batch, instead of one LAPACK
    call per matrix."""
    k = A.shape[-1]
    M = jnp.concatenate([A, jnp.broadcast_to(jnp.eye(k, dtype=A.dtype), A.shape)], axis=-1)
    idx = jnp.arange(k)

    def eliminate(j, M):
        column = lax.dynamic_index_in_dim(M, j, axis=-1, keepdims=False)
        p = jnp.argmax(jnp.where(idx >= j, jnp.abs(column), -1.0), axis=-1)
        row_p = jnp.take_along_axis(M, p[..., None, None], axis=-2)
        row_j = lax.dynamic_index_in_dim(M, j, axis=-2, keepdims=True)
        M = jnp.where((idx == p[..., None])[..., None], row_j, M)  # row p ← row j
        pivot = row_p / lax.dynamic_index_in_dim(row_p, j, axis=-1, keepdims=True)
        M = M - lax.dynamic_index_in_dim(M, j, axis=-1, keepdims=True) * pivot  # clear column j
        return jnp.where((idx == j)[:, None], pivot, M)  # the scaled pivot row at j

    return lax.fori_loop(0, k, eliminate, M)[..., k:]


def _tree_factor(struct: TreeStructure, grads: jax.Array):
    """Per group: the rows' gradients on slots of nearer bodies, and the inverse diagonal
    blocks (one batched `small_inverse` per block size, whatever the depth)."""
    blocks = []
    for g in struct.groups:
        G = grads[g.rows]  # (nb, 3C, S, 3)
        D = jnp.einsum("brsk,brsc->brck", G, g.own).reshape(G.shape[0], G.shape[1], -1)
        blocks.append((G * (g.own.sum(-1) == 0)[..., None], D))
    inverses = block_inverses([D for _, D in blocks])
    return [(off, inv) for (off, _), inv in zip(blocks, inverses, strict=True)]


def block_inverses(blocks: list[jax.Array]) -> list[jax.Array]:
    """Inverses of batches of square blocks `(nb, k, k)`: one `small_inverse` per size `k`."""
    inverses = [None] * len(blocks)
    for size in sorted({D.shape[-1] for D in blocks}):
        same = [i for i, D in enumerate(blocks) if D.shape[-1] == size]
        inv = small_inverse(jnp.concatenate([blocks[i] for i in same]))
        splits = np.cumsum([blocks[i].shape[0] for i in same])[:-1]
        for i, part in zip(same, jnp.split(inv, splits), strict=True):
            inverses[i] = part
    return inverses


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


# ---------------------------------------------------------------------- one frame
@dataclass(frozen=True)
class FrameSolution:
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    phi_initial: jax.Array  # max|Φ| at the starting point
    phi_max: jax.Array  # max|Φ| after projection
    iterations: jax.Array


jax.tree_util.register_dataclass(
    FrameSolution, data_fields=["q", "qd", "qdd", "phi_initial", "phi_max", "iterations"], meta_fields=[]
)


def _linear_solver(model: Model, motion: Motion, method: str):
    """``(factor, solve)`` for ``Φ_q x = b``: `factor(q, t)` returns ``Φ(q, t)`` and the
    factorization of ``Φ_q`` there; `solve(factorization, b)` returns ``x``."""
    if method == "tree":
        struct = tree_structure(model.topology)

        def factor(q, t):
            values, grads = local_jacobian(model, motion, q, t)
            return values, _tree_factor(struct, grads)

        def solve(fac, b):
            return _tree_solve(struct, fac, b)

    else:

        def factor(q, t):
            return phi(model, motion, q, t), jnp.linalg.pinv(phi_q(model, motion, q, t))

        def solve(fac, b):
            return fac @ b

    return factor, solve


def solve_frame(
    model: Model, motion: Motion, q0: jax.Array, t: jax.Array, *, method: str, tol: float, max_iter: int
) -> FrameSolution:
    """Project `q0` onto ``Φ(q, t) = 0`` (Newton–Raphson, least squares), then solve for
    ``q̇`` and ``q̈`` with the factorization of ``Φ_q`` at the solution.

    Each iteration factors ``Φ_q`` at the current ``q`` and stops there if ``max|Φ| ≤ tol``,
    so the last factorization is the one the velocity and acceleration solves use. A frame
    that reaches `max_iter` (flagged by ``phi_max > tol``) uses the one before its last step."""
    factor, solve = _linear_solver(model, motion, method)
    err0 = jnp.max(jnp.abs(phi(model, motion, q0, t)))

    def cond(state):
        _, _, done, it = state
        return ~done & (it < max_iter)

    def step(state):
        q, _, _, it = state
        values, fac = factor(q, t)
        done = jnp.max(jnp.abs(values)) <= tol
        q = jnp.where(done, q, q + solve(fac, -values))
        return q, fac, done, it + jnp.where(done, 0, 1)

    no_fac = jax.tree.map(jnp.zeros_like, jax.eval_shape(factor, q0, t)[1])
    init = (q0, no_fac, jnp.zeros((), bool), jnp.zeros((), jnp.int32))
    q, fac, _, iterations = jax.lax.while_loop(cond, step, init)
    err = jnp.max(jnp.abs(phi(model, motion, q, t)))
    qd = solve(fac, nu(model, motion, q, t))
    qdd = solve(fac, gamma(model, motion, q, qd, t))
    return FrameSolution(q, qd, qdd, err0, err, iterations)


def resolve_method(topology: Topology, method: str) -> str:
    """``auto`` → ``tree`` where the structure allows it, else ``dense``."""
    if method not in ("auto", "tree", "dense"):
        raise ValueError(f"method must be 'auto', 'tree' or 'dense', got {method!r}")
    structured = tree_structure(topology) is not None
    if method == "tree" and not structured:
        raise ValueError(
            "method='tree' needs an open tree whose bodies each add as many constraints as "
            "coordinates; this model has closed loops or redundant constraints: use 'dense'"
        )
    if method == "auto":
        return "tree" if structured else "dense"
    return method
