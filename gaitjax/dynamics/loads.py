"""Applied loads and generalized forces (docs/method.md §6).

A load is a force ``F`` at a point (lab coordinates, e.g. a centre of pressure moving under the
foot, or body-frame coordinates) plus a pure moment ``n`` (e.g. the free moment), given per
frame, on one body. On the generalized points ``y = [r_i, e₁, e₂, e₃]`` of its body
(`gaitjax.dynamics.mass`) it acts as

- the force: ``[1; c] Fᵀ`` with ``c`` the point's local coordinates (``r_P = r_i + E c``),
  recomputed every frame for a lab point;
- the moment: ``½ n × eᵏ`` on each basis vector ``e_k`` (``eᵏ`` the reciprocal basis), whose
  virtual work is ``n·δθ`` for every rigid virtual motion;
- gravity: ``[m; m a] gᵀ``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from ..model import Topology

__all__ = ["Load", "Loads", "LoadError", "make_loads", "no_loads"]


class LoadError(ValueError):
    """Ill-formed loads or inputs to inverse dynamics: the message names what and how to fix."""


@dataclass(frozen=True)
class Load:
    """One load, as the user gives it: arrays `(T, 3)` (``None``: zero).

    `body`: body name. `force` N and `moment` N·m in the lab frame. `point` m: in the lab frame
    (``local=False``) or the body frame of `gaitjax.dynamics.inertia` (``local=True``)."""

    body: str
    force: np.ndarray | None = None
    point: np.ndarray | None = None
    moment: np.ndarray | None = None
    local: bool = False


@dataclass(frozen=True)
class Loads:
    """Loads of a trial, checked and stacked (build with `make_loads`).

    **Fields:** `force`, `point`, `moment` `(T, L, 3)`; static `names`, `bodies` (indices into
    `Topology.bodies`) and `local` flags, one per load."""

    force: jax.Array
    point: jax.Array
    moment: jax.Array
    names: tuple[str, ...] = field(default=())
    bodies: tuple[int, ...] = field(default=())
    local: tuple[bool, ...] = field(default=())

    @property
    def n_frames(self) -> int:
        return self.force.shape[0]


jax.tree_util.register_dataclass(
    Loads, data_fields=["force", "point", "moment"], meta_fields=["names", "bodies", "local"]
)


def _frames(bad: np.ndarray) -> str:
    idx = np.nonzero(bad)[0]
    shown = ", ".join(str(i) for i in idx[:8])
    return shown + (f", … ({idx.size} frames)" if idx.size > 8 else "")


def make_loads(topology: Topology, loads: Mapping[str, Load], n_frames: int | None = None) -> Loads:
    """Check and stack named `Load`s. Raises `LoadError` for an unknown body, arrays that are
    not `(T, 3)`, frame counts that disagree (with each other or with `n_frames`), or NaN."""
    body_names = [b.name for b in topology.bodies]
    arrays, bodies, local = [], [], []
    for name, load in loads.items():
        if not isinstance(load, Load):
            raise LoadError(f"load {name!r}: expected a gaitjax.dynamics.Load, got {type(load).__name__}")
        if load.body not in body_names:
            raise LoadError(f"load {name!r}: unknown body {load.body!r}; the model's bodies are {body_names}")
        given = {k: getattr(load, k) for k in ("force", "point", "moment") if getattr(load, k) is not None}
        if not given:
            raise LoadError(f"load {name!r}: give at least a force or a moment")
        for k, a in list(given.items()):
            a = np.asarray(a, dtype=np.float64)
            if a.ndim != 2 or a.shape[1] != 3:
                raise LoadError(f"load {name!r}: {k} must have shape (frames, 3), got {a.shape}")
            if n_frames is None:
                n_frames = a.shape[0]
            if a.shape[0] != n_frames:
                raise LoadError(
                    f"load {name!r}: {k} has {a.shape[0]} frames but {n_frames} were expected "
                    "(the kinematics' and the other loads' count); resample the loads to the "
                    "kinematics' times (gaitjax.signal.resample)"
                )
            bad = ~np.isfinite(a).all(axis=1)
            if bad.any():
                raise LoadError(
                    f"load {name!r}: {k} has NaN or infinite samples at frames {_frames(bad)}; "
                    "set the force to zero where it is absent (a centre of pressure is undefined "
                    "without force: any finite point will do there)"
                )
            given[k] = a
        if "force" in given and "point" not in given:
            raise LoadError(f"load {name!r}: a force needs its point of application (point=)")
        zero = np.zeros((n_frames, 3))
        arrays.append([given.get(k, zero) for k in ("force", "point", "moment")])
        bodies.append(body_names.index(load.body))
        local.append(bool(load.local))
    T = 0 if n_frames is None else n_frames
    stack = [np.stack([a[i] for a in arrays], axis=1) if arrays else np.zeros((T, 0, 3)) for i in range(3)]
    return Loads(*stack, names=tuple(loads), bodies=tuple(bodies), local=tuple(local))


def no_loads(n_frames: int) -> Loads:
    """No applied loads besides gravity."""
    empty = np.zeros((n_frames, 0, 3))
    return Loads(empty, empty, empty)


def reciprocal_basis(e):
    """The reciprocal bases ``eᵏ`` `(…, 3, 3)` (rows) of the bases ``e_k`` `(…, 3, 3)` (rows):
    ``eᵏ·e_l = δ_kl``, i.e. the rows of ``E⁻¹`` for ``E = [e₁ e₂ e₃]``, as ``e¹ = (e₂ × e₃)/V``
    and cyclically, ``V = e₁·(e₂ × e₃)`` (elementwise: no LAPACK call per frame)."""
    crosses = jnp.cross(jnp.roll(e, -1, axis=-2), jnp.roll(e, -2, axis=-2))  # e₂×e₃, e₃×e₁, e₁×e₂
    volume = jnp.sum(e[..., 0, :] * crosses[..., 0, :], axis=-1)
    return crosses / volume[..., None, None]


def load_wrench_y(bodies: tuple[int, ...], local: tuple[bool, ...], y, to_local, force, point, moment):
    """Generalized forces `(L, 4, 3)` of one frame's loads on their bodies' ``y``."""
    if not bodies:
        return jnp.zeros((0, 4, 3), y.dtype)
    idx = np.array(bodies)
    yb = y[idx]
    recip = reciprocal_basis(yb[:, 1:])  # (L, 3, 3): rows eᵏ, so c = E⁻¹ (r_P − r_i) = [eᵏ·(r_P − r_i)]
    c_global = jnp.einsum("lkj,lj->lk", recip, point - yb[:, 0])
    c_local = jnp.einsum("lij,lj->li", to_local[idx], point)
    c = jnp.where(np.array(local)[:, None], c_local, c_global)
    coeff = jnp.concatenate([jnp.ones_like(c[:, :1]), c], axis=1)
    pure = 0.5 * jnp.cross(moment[:, None, :], recip)
    return coeff[:, :, None] * force[:, None, :] + jnp.concatenate([jnp.zeros_like(pure[:, :1]), pure], axis=1)
