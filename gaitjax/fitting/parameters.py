"""What a fit may change, and the box it must stay in.

`Parameters` holds one array per *kind*; a kind left ``None`` is not fitted (its value comes
from the problem's model or inertia table). Physical units throughout:

| kind | shape | meaning |
|---|---|---|
| `lengths` | `(n_segments,)` | link lengths ``L`` of `Topology.segments` (m) |
| `angles` | `(n_angles,)` | body-fixed angles ``θ`` of `Topology.angle_pairs` (rad) |
| `offsets` | `(P, 3)` | measured point minus model point, in the body frame of the body carrying the point (m) |
| `mass` | `(G,)` | total mass of each mass group (kg); its bodies keep their share of the table |
| `com` | `(B, 3)` | centre of mass of each body, body frame (m) |
| `gyration` | `(G,)` | radius-of-gyration factor of each group (1: the table) |
| `drivers` | `(T, n_dof)` per trial | corrections ``δθ`` of the measured driver histories (rad; m) |
| `driver_spline` | `(K, n_dof)` per trial | B-spline coefficients ``c`` of corrections ``δθ(t) = B(t) c`` (rad; m) |

`drivers` are nuisance parameters: fitted with the subject's constants, they let every frame's
pose follow all its points (inverse kinematics) instead of the driver angles measured from a
few noisy points, whose errors the kinematic chain amplifies. `driver_spline` corrects the
drivers' histories smoothly instead (`Trial.basis`, knots every 40–100 ms): the corrected
``θ``, ``θ̇``, ``θ̈`` all come from the one curve, so the projection and the velocity and
acceleration solves stay exact, and the base residuals respond to the corrections (a dynamics
pass, `gaitjax.fitting.dynamics_pass`).

Inertia tensors follow the table: ``I_b = (m_b / m_b⁰) k_g² I_b⁰`` (mass and gyration factor
``k`` of the body's group), as anthropometric tables give ``I = m (ρ L)²``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from functools import partial

import jax
import jax.numpy as jnp

__all__ = ["KINDS", "Parameters", "Bounds"]

KINDS = ("lengths", "angles", "offsets", "mass", "com", "gyration", "drivers", "driver_spline")


@dataclass(frozen=True)
class Parameters:
    """Model parameters by kind (see module docstring); ``None``: not fitted."""

    lengths: jax.Array | None = None
    angles: jax.Array | None = None
    offsets: jax.Array | None = None
    mass: jax.Array | None = None
    com: jax.Array | None = None
    gyration: jax.Array | None = None
    drivers: tuple[jax.Array, ...] | None = None
    driver_spline: tuple[jax.Array, ...] | None = None

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kinds present (not ``None``), in `KINDS` order."""
        return tuple(k for k in KINDS if getattr(self, k) is not None)

    def items(self):
        return ((k, getattr(self, k)) for k in self.kinds)

    def map(self, fn, *others: Parameters) -> Parameters:
        """``fn(kind, array, other's array, …)`` on every array of every present kind."""
        return replace(
            self, **{k: jax.tree.map(partial(fn, k), v, *(getattr(o, k) for o in others)) for k, v in self.items()}
        )

    def total(self) -> jax.Array:
        """Sum of all entries."""
        return sum(jnp.sum(a) for a in jax.tree.leaves(self))

    def __repr__(self) -> str:
        parts = [f"{k}={jax.tree.map(jnp.shape, v)}" for k, v in self.items()]
        return f"Parameters({', '.join(parts)})"


jax.tree_util.register_dataclass(Parameters, data_fields=[f.name for f in fields(Parameters)], meta_fields=[])


@dataclass(frozen=True)
class Bounds:
    """Elementwise box ``lower ≤ p ≤ upper`` for the kinds of a fit (same kinds and shapes)."""

    lower: Parameters
    upper: Parameters

    def project(self, params: Parameters) -> tuple[Parameters, jax.Array]:
        """``params`` clipped into the box, and how many entries were moved."""
        clipped = params.map(lambda _, p, lo, hi: jnp.clip(p, lo, hi), self.lower, self.upper)
        return clipped, params.map(lambda _, a, b: a != b, clipped).total()

    def check(self, params: Parameters) -> None:
        """Refuse bounds that do not fit `params` or have ``lower > upper``."""
        for name, side in (("lower", self.lower), ("upper", self.upper)):
            if side.kinds != params.kinds:
                raise ValueError(f"bounds.{name} has kinds {side.kinds} but the parameters {params.kinds}")
            for k, v in side.items():
                ours, theirs = jax.tree.map(jnp.shape, v), jax.tree.map(jnp.shape, getattr(params, k))
                if ours != theirs:
                    raise ValueError(f"bounds.{name}.{k} has shape {ours}, the parameters {theirs}")
        bad = self.lower.map(lambda _, lo, hi: lo > hi, self.upper)
        for k, b in bad.items():
            if any(bool(jnp.any(x)) for x in jax.tree.leaves(b)):
                raise ValueError(f"bounds on {k}: lower > upper")


jax.tree_util.register_dataclass(Bounds, data_fields=["lower", "upper"], meta_fields=[])
