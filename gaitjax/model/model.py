"""`Model`: a `Topology` (static) plus the subject's body-fixed constants (JAX leaves)."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .topology import Topology

__all__ = ["Model", "dot_constants", "geometry_constants"]


@dataclass(frozen=True)
class Model:
    """A multibody model in natural coordinates (MJX-style split).

    **Fields:**
    - `topology`: static, hashable description (`Topology`).
    - `lengths`: `(n_segments,)` link lengths ``L`` of `topology.segments` (m).
    - `angles`: `(n_angles,)` constant angles ``θ`` of `topology.angle_pairs` (rad).

    Both arrays are pytree leaves: they can be batched, fitted and differentiated.
    """

    topology: Topology
    lengths: jax.Array
    angles: jax.Array

    @staticmethod
    def like(topology: Topology) -> Model:
        """A model of `topology` with zero constants: its structure only (to prepare programs)."""
        return Model(topology, np.zeros(len(topology.segments)), np.zeros(len(topology.angle_pairs)))


jax.tree_util.register_dataclass(Model, data_fields=["lengths", "angles"], meta_fields=["topology"])


def dot_constants(model: Model) -> jax.Array:
    """``|v||w| cos θ`` of every rigid (dot-product) row: ``L²``, ``1``, ``L_v L_w cos θ`` or ``0``."""
    arr = model.topology.dot_arrays
    length = jnp.concatenate([model.lengths, jnp.ones(1)])
    cos = jnp.concatenate([jnp.cos(model.angles), jnp.array([0.0, 1.0])])  # [..., −2 → 0, −1 → 1]
    return length[arr["length_v"]] * length[arr["length_w"]] * cos[arr["angle"]]


def geometry_constants(topology: Topology, X) -> tuple[np.ndarray, np.ndarray]:
    """Lengths and angles of a pose ``X`` `(…, P+V, 3)`, averaged over any leading frame axes
    (in NumPy: the constants of a calibration, computed once per trial)."""
    X = np.asarray(X, dtype=np.float64)
    Xz = np.concatenate([X, np.zeros(X.shape[:-2] + (1, 3))], axis=-2)
    seg = np.asarray(topology.segments, dtype=np.int32).reshape(-1, 2)
    lengths = np.linalg.norm(Xz[..., seg[:, 1], :] - Xz[..., seg[:, 0], :], axis=-1)
    pairs = np.asarray(topology.angle_pairs, dtype=np.int32).reshape(-1, 4)
    v = Xz[..., pairs[:, 1], :] - Xz[..., pairs[:, 0], :]
    w = Xz[..., pairs[:, 3], :] - Xz[..., pairs[:, 2], :]
    angles = np.arctan2(np.linalg.norm(np.cross(v, w), axis=-1), np.sum(v * w, axis=-1))
    frames = tuple(range(X.ndim - 2))
    return np.mean(lengths, axis=frames), np.mean(angles, axis=frames)
