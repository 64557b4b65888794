"""Cubic interpolating splines in JAX, with exact first and second derivatives.

The spline is fitted and evaluated inside JAX, so driver-angle histories ``θ(t)`` (and their
``θ̇``, ``θ̈``) can be differentiated by ``jax.jvp`` inside the constraint equations, and a
spline of another trial with the same number of samples reuses the compiled program.

End conditions are *not-a-knot* (third derivative continuous at the second and the
second-to-last knots), as in ``scipy.interpolate.CubicSpline``: unlike the natural spline, it
does not force zero accelerations at the ends of a trial.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import scipy.interpolate
from jax import lax

__all__ = ["CubicSpline", "fit_spline", "interpolate"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class CubicSpline:
    """Piecewise cubic ``y(t) = c₀ + c₁ τ + c₂ τ² + c₃ τ³``, ``τ = t − t_k`` on ``[t_k, t_{k+1}]``.

    **Fields:**
    - `knots`: `(N,)` strictly increasing sample times.
    - `coefficients`: `(4, N − 1, *channels)`, rows `c₀ … c₃` of each interval.

    Outside ``[t₀, t_{N−1}]`` the end intervals' polynomials are extended.
    """

    knots: jax.Array
    coefficients: jax.Array

    def __call__(self, t: jax.Array, derivative: int = 0) -> jax.Array:
        """Value (or `derivative` 1, 2, 3) at times `t` (any shape) → `t.shape + channels`."""
        knots, coefficients = jnp.asarray(self.knots), jnp.asarray(self.coefficients)  # NumPy ones too
        t = jnp.asarray(t, dtype=knots.dtype)
        k = jnp.clip(jnp.searchsorted(knots, t, side="right") - 1, 0, knots.shape[0] - 2)
        tau = t - knots[k]
        tau = tau.reshape(tau.shape + (1,) * (coefficients.ndim - 2))
        c0, c1, c2, c3 = (c[k] for c in coefficients)
        if derivative == 0:
            return c0 + tau * (c1 + tau * (c2 + tau * c3))
        if derivative == 1:
            return c1 + tau * (2.0 * c2 + 3.0 * tau * c3)
        if derivative == 2:
            return 2.0 * c2 + 6.0 * tau * c3
        if derivative == 3:
            return jnp.broadcast_to(6.0 * c3, tau.shape[: t.ndim] + c3.shape[t.ndim :])
        raise ValueError(f"derivative must be 0, 1, 2 or 3, got {derivative}")


def fit_spline(t: jax.Array, y: jax.Array) -> CubicSpline:
    """Not-a-knot cubic spline through `(t, y)`.

    **Arguments:**
    - `t`: `(N,)` strictly increasing sample times, `N ≥ 4`.
    - `y`: `(N, *channels)` samples; every channel is fitted independently.

    **Returns:** a `CubicSpline`.

    The knot slopes `s` solve one tridiagonal system (second-derivative continuity at interior
    knots; the not-a-knot conditions reduced to two-term end rows), shared by all channels.
    """
    t = jnp.asarray(t)
    y = jnp.asarray(y, dtype=t.dtype if jnp.issubdtype(t.dtype, jnp.floating) else None)
    n = t.shape[0]
    if n < 4:
        raise ValueError(f"a not-a-knot cubic spline needs at least 4 samples, got {n}")
    if y.shape[0] != n:
        raise ValueError(f"t has {n} samples but y has {y.shape[0]}")
    channels = y.shape[1:]
    y2 = y.reshape(n, -1)

    h = jnp.diff(t)  # (N−1,)
    m = jnp.diff(y2, axis=0) / h[:, None]  # secant slopes (N−1, K)

    # Interior rows i = 1 … N−2:  h_i s_{i−1} + 2(h_{i−1}+h_i) s_i + h_{i−1} s_{i+1}
    #                            = 3 (h_i m_{i−1} + h_{i−1} m_i)
    # Not-a-knot at t₁ (third derivative continuous), with s₂ eliminated through row 1:
    #   h₁ s₀ + d s₁ = [(2d + h₀) h₁ m₀ + h₀² m₁] / d,   d = h₀ + h₁;   mirrored at t_{N−2}.
    d0 = h[0] + h[1]
    d1 = h[-1] + h[-2]
    rhs = jnp.concatenate(
        [
            (((2.0 * d0 + h[0]) * h[1] * m[0] + h[0] ** 2 * m[1]) / d0)[None],
            3.0 * (h[1:, None] * m[:-1] + h[:-1, None] * m[1:]),
            (((2.0 * d1 + h[-1]) * h[-2] * m[-1] + h[-1] ** 2 * m[-2]) / d1)[None],
        ]
    )
    # lax convention: dl[i] multiplies s_{i−1} (dl[0] = 0), du[i] multiplies s_{i+1} (du[−1] = 0).
    dl = jnp.concatenate([jnp.zeros(1), h[1:], d1[None]])
    diag = jnp.concatenate([h[1:2], 2.0 * (h[:-1] + h[1:]), h[-2:-1]])
    du = jnp.concatenate([d0[None], h[:-1], jnp.zeros(1)])
    s = lax.linalg.tridiagonal_solve(dl, diag, du, rhs)

    c0 = y2[:-1]
    c1 = s[:-1]
    c2 = (3.0 * m - 2.0 * s[:-1] - s[1:]) / h[:, None]
    c3 = (s[:-1] + s[1:] - 2.0 * m) / h[:, None] ** 2
    coefficients = jnp.stack([c0, c1, c2, c3]).reshape((4, n - 1) + channels)
    return CubicSpline(knots=t, coefficients=coefficients)


def interpolate(t, y) -> tuple[CubicSpline, np.ndarray, np.ndarray]:
    """The not-a-knot spline of `fit_spline`, fitted in NumPy by SciPy (no tracing, any number
    of samples), with its first and second derivatives at the knots.

    **Returns:** ``(spline, ẏ(t), ÿ(t))``; the spline's arrays are NumPy arrays."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.shape[0] < 4:
        raise ValueError(f"a not-a-knot cubic spline needs at least 4 samples, got {t.shape[0]}")
    s = scipy.interpolate.CubicSpline(t, y, axis=0, bc_type="not-a-knot")
    return CubicSpline(knots=t, coefficients=np.ascontiguousarray(s.c[::-1])), s(t, 1), s(t, 2)
