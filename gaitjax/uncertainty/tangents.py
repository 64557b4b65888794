"""The linearized uncertainty's one compiled per-frame program (`TANGENTS`), in a module of its
own: its cache entries depend on these imports only, so an edit to the readers or the pipeline
keeps them (`gaitjax.programs.source_closure`)."""

from __future__ import annotations

from dataclasses import replace

import jax
import jax.numpy as jnp

from ..dynamics.inertia import BodyInertia
from ..dynamics.inverse import dynamics_frame
from ..dynamics.projection import projection_frame
from ..fitting.projection import project
from ..kinematics.constraints import driver_values
from ..programs import FrameProgram

__all__ = ["TANGENTS"]


def _tangent_frame(consts, frame, *, method: str, tol: float, max_iter: int):
    """One frame: the moments' outputs ``(λ, reaction forces, reaction moments, base force,
    base moment)``, their tangents along the `(K, n)` directions of ``(x, ẋ, ẍ)``, and their
    Jacobian with respect to the flat ``(load moments, masses, centres of mass)``."""
    model, inertia, gravity = consts
    x, q0, xd, xdd, t, loads, dx, dxd, dxdd = frame

    def moments(x, xd, xdd):
        q, _ = project(model, driver_values(model, x), q0, method, tol, max_iter)
        qd, qdd = projection_frame(model, inertia, q, xd, xdd, t, method=method)[:2]
        return q, qd, qdd, _outputs(dynamics_frame(model, inertia, loads, gravity, q, qd, qdd, method=method))

    (q, qd, qdd, primal), linear = jax.linearize(moments, x, xd, xdd)
    kinematic = jax.vmap(lambda a, b, c: linear(a, b, c)[3])(dx, dxd, dxdd)
    L, B = loads.moment.shape[0], inertia.mass.shape[0]
    safe = jnp.where(inertia.mass > 0, inertia.mass, 1.0)

    def segments(z):
        moment, mass, com = z[: 3 * L].reshape(L, 3), z[3 * L : 3 * L + B], z[3 * L + B :].reshape(B, 3)
        scaled = BodyInertia(mass, com, inertia.inertia * jnp.where(inertia.mass > 0, mass / safe, 1.0)[:, None, None])
        frame_loads = replace(loads, moment=moment)
        return _outputs(dynamics_frame(model, scaled, frame_loads, gravity, q, qd, qdd, method=method))

    z = jnp.concatenate([loads.moment.ravel(), inertia.mass, inertia.com.ravel()])
    _, linear_z = jax.linearize(segments, z)
    jacobian = jax.vmap(linear_z)(jnp.eye(z.shape[0]))
    return (*primal, *kinematic, *jacobian)


def _outputs(out):
    lam, _, _, _, rf, rm, bf, bm = out
    return lam, rf, rm, bf, bm


TANGENTS = FrameProgram("moment_tangents", _tangent_frame)
