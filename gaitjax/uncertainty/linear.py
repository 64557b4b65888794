"""Linearized uncertainty: first-order propagation of every source by forward-mode autodiff.

The run's moments at frame ``i`` are a function of that frame's measured coordinates ``x_i``
(through the drivers ``θ_i = φ(x_i)``, the projection onto ``Φ(q, θ_i) = 0`` and its implicit
derivative, `gaitjax.fitting.projection.project`), of the spline derivatives ``ẋ_i``, ``ẍ_i``
of the measured coordinates (projected mass-orthogonally), of the frame's load moments and of
the segments' masses and centres of mass. One compiled per-frame program (`TANGENTS`, in
`gaitjax.uncertainty.tangents`) returns
the moments' tangents along given directions of ``(x_i, ẋ_i, ẍ_i)`` (`jax.linearize` once,
`vmap`ped over the directions) and their Jacobian with respect to the loads' moments and the
segment parameters (the inverse dynamics alone: the projection's metric is held, as in
`monte_carlo`). A source's direction through the whole trial is its tangent of the points,
turned into tangents of ``x`` by `jax.jvp` of `measured_coordinates` and of ``ẋ``, ``ẍ`` by the
(linear) spline derivatives.

Per source (docs/method.md §17): a hip centre's offset, three directions per hip (exact); the
centre of pressure's offset, two directions per foot (exact, ``δM = δp × F``); segment masses
(total held) and centres of mass (exact, the Jacobian); marker noise, white and filtered, has
``T × P × 3`` directions, and its variance ``Σ_k (J e_k)² σ²`` is estimated as the mean of
``(J ε)²`` over `MARKER_DIRECTIONS` filtered white-noise tangents ``ε`` (unbiased; relative
error ``√(2/K)`` per frame); the cut-off, whose filter is not differentiated (it runs before
the programs, in NumPy), by the central difference of the run's programs over the trial
low-passed again at ``fc · exp(±CUTOFF_STEP)`` (`refiltered`; error of order `CUTOFF_STEP`²).
"""

from __future__ import annotations

import time
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np

from .. import programs
from ..dynamics import InverseDynamics
from ..kinematics.measure import measured_coordinates, stack_points
from ..kinematics.solve import resolve_method
from ..pipeline.ground import ground_loads
from ..signal import butterworth_lowpass
from ..signal.spline import interpolate
from ..signal.whiteness import varying
from .montecarlo import hip_methods, nominal_columns, propagate, refiltered
from .noise import NoiseModel
from .result import Z90, Uncertainty, moment_columns
from .tangents import TANGENTS

__all__ = ["CUTOFF_STEP", "MARKER_DIRECTIONS", "TANGENTS", "linearized"]

#: Filtered white-noise tangents that estimate the marker noise's variance.
MARKER_DIRECTIONS = 16

#: Step in ``log fc`` of the cut-off's central difference.
CUTOFF_STEP = 0.05


def _columns(result, lam, rf, rm, bf, bm) -> np.ndarray:
    """`moment_columns` of outputs with any leading axes `(…, C)`."""
    topo = result.model.topology
    lead = lam.shape[:-1]
    flat = [np.asarray(a).reshape(-1, *a.shape[len(lead) :]) for a in (lam, rf, rm, bf, bm)]
    rows = flat[0].shape[0]
    zero = np.zeros(rows)
    res = InverseDynamics(
        topo, "tree", zero, flat[0], zero, -flat[0][:, len(topo.dot_rows) :], *flat[1:], zero, zero, zero
    )
    cols = moment_columns(res, topo.drivers, result.joints)
    return np.stack(list(cols.values()), axis=-1).reshape(*lead, len(cols))


def _directions(result, noise: NoiseModel, rng, k: int):
    """Tangents of the points `(D, T, P, 3)`: each hip's three axes (unit), then `k` draws of
    filtered white noise (unit SD); the SD that scales each `(D,)` and its source. `D` depends
    on the trial's hips and `k` only (a source switched off scales its directions by 0), so that
    every noise model runs the same program."""
    topo = result.model.topology
    t = np.asarray(result.t)
    X = np.stack([np.asarray(result.points[p]) for p in topo.point_names], axis=1)
    moving = varying(X.reshape(len(t), -1)).reshape(X.shape[1:])
    dirs, scale, source = [], [], []
    methods = hip_methods(result)
    for j, p in enumerate(topo.point_names):
        if p not in methods:
            continue
        for a in range(3):
            d = np.zeros(X.shape)
            d[:, j, a] = moving[j, a]
            dirs.append(d)
            scale.append(noise.hip_centre_sd.get(methods[p], 0.0))
            source.append("hip_centre")
    fs = 1.0 / float(np.median(np.diff(t)))
    white = rng.standard_normal((k, *X.shape)) * moving
    dirs.extend(butterworth_lowpass(white, fs, result.cutoff, axis=1, pad=result.ends))
    scale.extend([noise.marker_noise(result.residual) / np.sqrt(k)] * k)
    source.extend(["markers"] * k)
    return np.array(dirs), np.array(scale), source


def linearized(
    result, noise: NoiseModel | None = None, *, marker_directions: int = MARKER_DIRECTIONS, seed: int = 0
) -> Uncertainty:
    """The first-order uncertainty of `result`'s moments (mass-orthogonal variant): each
    source's SD from the moments' tangents (module docstring), the sources independent.

    **Returns:** an `Uncertainty` whose band is ``nominal ± Z90 · SD``.
    """
    if marker_directions < 1:
        raise ValueError(f"marker_directions must be at least 1, got {marker_directions}")
    noise = noise or NoiseModel()
    start, before = time.perf_counter(), programs.stats()["compiled"]
    model, topo = result.model, result.model.topology
    t = np.asarray(result.t)
    T, n = len(t), topo.n_coordinates
    data = dict(result.points) | (dict(result.landmarks.vectors) if result.landmarks is not None else {})
    P, V, given = stack_points(topo, data)
    kin = result.variants["mass_orthogonal"]
    x = np.asarray(measured_coordinates(topo, P, t, V, given)[0]).reshape(T, n)
    _, xd, xdd = interpolate(t, x)
    dirs, scale, source = _directions(result, noise, np.random.default_rng(seed), marker_directions)

    def coordinates(p):
        return measured_coordinates(topo, p, jnp.asarray(t), jnp.asarray(V), given)[0].reshape(T, n)

    tangent = jax.vmap(lambda d: jax.jvp(coordinates, (jnp.asarray(P),), (d,))[1])  # every direction at once
    dx = np.moveaxis(np.asarray(tangent(jnp.asarray(dirs))), 0, 1)  # (T, D, n)
    _, dxd, dxdd = interpolate(t, dx.reshape(T, -1))
    dxd, dxdd = dxd.reshape(dx.shape), dxdd.reshape(dx.shape)
    loads = replace(ground_loads(topo, result.ground), names=())
    frames = (x, np.asarray(kin.q), xd, xdd, t, loads, dx, dxd, dxdd)
    consts = (model, result.inertia.numpy(), np.array([0.0, -9.81, 0.0]))
    method = resolve_method(topo, "auto")
    out = TANGENTS(consts, frames, method=method, tol=1e-12, max_iter=20)
    names, nominal = nominal_columns(result)
    tangents = _columns(result, *out[5:10])  # (T, D, C)
    jac = _columns(result, *out[10:15])  # (T, Z, C)
    variance = {}
    for s in ("markers", "hip_centre"):
        k = np.array([src == s for src in source])
        variance[s] = np.sum((tangents[:, k] * scale[k, None]) ** 2, axis=1)
    L, B = loads.moment.shape[1], len(topo.bodies)
    force = np.asarray(loads.force)  # (T, L, 3)
    cop = np.zeros((T, len(names)))
    for axis in (0, 2):  # the floor's axes (y up)
        e = np.zeros(3)
        e[axis] = 1.0
        dm = np.cross(e, force)  # (T, L, 3): δM of a unit shift of each load's point
        for ell in range(L):
            cop += np.einsum("tcz,tc->tz", jac[:, 3 * ell : 3 * ell + 3], dm[:, ell]) ** 2
    variance["cop"] = noise.cop_sd**2 * cop
    mass = np.asarray(result.inertia.numpy().mass)
    A = np.diag(mass) - np.outer(mass, mass) / mass.sum()  # δm = cv A z: the total held
    jm, jc = jac[:, 3 * L : 3 * L + B], jac[:, 3 * L + B :]
    variance["segments"] = noise.mass_cv**2 * np.sum(np.einsum("tbz,bk->tkz", jm, A) ** 2, axis=1)
    variance["segments"] += noise.com_sd**2 * np.sum(jc**2, axis=1)
    variance["cutoff"] = np.zeros_like(variance["cop"])
    if noise.cutoff_sd > 0:
        ends = propagate(result, refiltered(result, result.cutoff * np.exp([CUTOFF_STEP, -CUTOFF_STEP])))[1]
        variance["cutoff"] = (noise.cutoff_sd * (ends[0] - ends[1]) / (2 * CUTOFF_STEP)) ** 2
    sd = np.sqrt(sum(variance.values()))
    share = {s: np.sqrt(np.mean(v, axis=0)) for s, v in variance.items()}
    primal = _columns(result, *out[:5])
    stats = {
        "marker_directions": marker_directions,
        "seconds": time.perf_counter() - start,
        "programs_compiled": programs.stats()["compiled"] - before,
        "nominal_agreement": float(np.max(np.abs(primal - nominal))),
    }
    return Uncertainty(
        "linear",
        t,
        names,
        nominal,
        sd,
        nominal - Z90 * sd,
        nominal + Z90 * sd,
        share,
        None,
        noise.as_dict(result.residual),
        stats,
    )
