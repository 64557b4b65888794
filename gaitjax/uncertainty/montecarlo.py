"""Monte Carlo: perturbed copies of a trial through the run's own compiled programs, as more frames.

Each sample is the trial with every source of the `NoiseModel` drawn once: white marker noise
through the run's Butterworth filter (at its cut-off, vectorised over the samples), a constant
offset of each hip centre and of each foot's centre of pressure, segment masses (total held)
and centres of mass. The samples' points are stacked along the frame axis and go through the
same per-frame programs as the run (`consistent_kinematics`, the mass-orthogonal projection,
`inverse_dynamics`), so no sample compiles anything; only the cubic splines of the derivatives
are fitted per sample (as columns of one fit). docs/method.md §17.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .. import programs
from ..dynamics import BodyInertia, inverse_dynamics, mass_orthogonal_kinematics
from ..kinematics import Kinematics, consistent_kinematics, spline_kinematics
from ..pipeline.ground import ground_loads
from ..signal import butterworth_lowpass
from ..signal.spline import interpolate
from ..signal.whiteness import varying
from .noise import SOURCES, NoiseModel
from .result import Uncertainty, moment_columns

__all__ = ["Draws", "draw", "monte_carlo", "propagate"]

SAMPLES = 100
"""Monte Carlo samples by default."""


class Draws:
    """N perturbed copies of a run's inputs: `points` name → `(N, T, 3)` (m), `ground` side →
    (force, moment about the origin) `(N, T, 3)`, `inertia` a `BodyInertia` per sample (or
    ``None``: the run's, for all)."""

    def __init__(self, points, ground, inertia):
        self.points, self.ground, self.inertia = points, ground, inertia

    @property
    def n(self) -> int:
        return next(iter(self.points.values())).shape[0]


def hip_methods(result) -> dict[str, str]:
    """Hip point → the estimator that placed it (a lab trial's), else empty."""
    return dict((result.subject.get("hip_centres") or {}).get("method", {}))


def draw(result, noise: NoiseModel, n: int, rng: np.random.Generator) -> Draws:
    """`n` perturbed copies of `result`'s filtered points (with the marker map's unit vectors the
    model was given, unperturbed), ground reaction and segments."""
    t = np.asarray(result.t)
    fs = 1.0 / float(np.median(np.diff(t)))
    names = [p for p in result.model.topology.point_names if p in result.points]
    X = np.stack([np.asarray(result.points[p]) for p in names], axis=1)  # (T, P, 3)
    moving = varying(X.reshape(len(t), -1)).reshape(X.shape[1:])  # planar data: z stays 0
    sd = noise.marker_noise(result.residual)
    offsets = np.zeros((n, *X.shape))
    if sd > 0:
        white = sd * rng.standard_normal(offsets.shape) * moving
        offsets = butterworth_lowpass(white, fs, result.cutoff, axis=1)
    methods = hip_methods(result)
    for k, p in enumerate(names):
        s = noise.hip_centre_sd.get(methods.get(p), 0.0)
        if s > 0:
            offsets[:, :, k] += s * rng.standard_normal((n, 1, 3)) * moving[k]
    points = {p: X[None, :, k] + offsets[:, :, k] for k, p in enumerate(names)}
    vectors = result.landmarks.vectors if result.landmarks is not None else {}
    for v in result.model.topology.vector_names:  # the marker map's vectors, as the run used them
        if v in vectors:
            points[v] = np.broadcast_to(np.asarray(vectors[v]), (n, *np.shape(vectors[v])))
    ground = {}
    for s, (f, m) in result.ground.items():
        f, m = np.asarray(f), np.asarray(m)
        d = noise.cop_sd * rng.standard_normal((n, 1, 3)) * np.array([1.0, 0.0, 1.0])  # on the floor (y up)
        ground[s] = (np.broadcast_to(f, (n, *f.shape)), m + np.cross(d, f))
    inertia = None
    if noise.mass_cv > 0 or noise.com_sd > 0:
        base = result.inertia.numpy()
        inertia = []
        for _ in range(n):
            mass = base.mass * (1.0 + noise.mass_cv * rng.standard_normal(base.mass.shape))
            mass *= base.mass.sum() / mass.sum()
            com = base.com + noise.com_sd * rng.standard_normal(base.com.shape)
            ratio = np.divide(mass, base.mass, out=np.ones_like(mass), where=base.mass > 0)
            inertia.append(BodyInertia(mass, com, base.inertia * ratio[:, None, None]))
    return Draws(points, ground, inertia)


def propagate(result, draws: Draws) -> tuple[tuple[str, ...], np.ndarray]:
    """Every draw through the run's pipeline from step 5 (docs/method.md §10: consistent
    positions, the spline derivatives of the measured coordinates projected mass-orthogonally,
    inverse dynamics), the samples stacked as frames. The model stays the run's (its lengths are
    trial averages, which the noise hardly moves) and so does the projection's metric.
    **Returns:** ``(column names, (N, T, C) moments)`` (`moment_columns`)."""
    model, topo = result.model, result.model.topology
    t = np.asarray(result.t)
    N, T = draws.n, len(t)
    step = float(np.median(np.diff(t)))
    t_all = t[0] + step * np.arange(N * T)  # uniform: frames are solved one by one
    stacked = {p: np.asarray(v).reshape(N * T, 3) for p, v in draws.points.items()}
    kin = consistent_kinematics(model, stacked, t_all, throw=False)
    measured = np.asarray(spline_kinematics(topo, stacked, t_all).q)
    n = measured.shape[1]
    columns = measured.reshape(N, T, n).transpose(1, 0, 2).reshape(T, N * n)
    _, qd, qdd = interpolate(t, columns)  # each sample's own splines

    def frames(a):
        return np.asarray(a).reshape(T, N, n).transpose(1, 0, 2).reshape(N * T, n)

    reference = Kinematics(topo, t_all, measured, frames(qd), frames(qdd))
    projected = mass_orthogonal_kinematics(model, result.inertia, kin, reference, throw=False)
    ground = {s: tuple(np.asarray(a).reshape(N * T, 3) for a in fm) for s, fm in draws.ground.items()}
    loads = ground_loads(topo, ground)
    out = []
    if draws.inertia is None:
        res = inverse_dynamics(model, result.inertia, projected, loads, throw=False)
        cols = moment_columns(res, topo.drivers, result.joints)
        names = tuple(cols)
        out = np.stack([cols[c] for c in names], axis=-1).reshape(N, T, len(names))
        return names, out
    for k, inertia in enumerate(draws.inertia):
        sl = slice(k * T, (k + 1) * T)
        kin_k = Kinematics(topo, t, projected.q[sl], projected.qd[sl], projected.qdd[sl])
        loads_k = replace(loads, force=loads.force[sl], point=loads.point[sl], moment=loads.moment[sl])
        cols = moment_columns(
            inverse_dynamics(model, inertia, kin_k, loads_k, throw=False), topo.drivers, result.joints
        )
        out.append(np.stack(list(cols.values()), axis=-1))
    return tuple(cols), np.stack(out)


def nominal_columns(result) -> tuple[tuple[str, ...], np.ndarray]:
    """The run's own moment columns, `(T, C)`."""
    cols = moment_columns(result.dynamics["mass_orthogonal"], result.model.topology.drivers, result.joints)
    return tuple(cols), np.stack(list(cols.values()), axis=-1)


def monte_carlo(
    result, noise: NoiseModel | None = None, *, samples: int = SAMPLES, seed: int = 0, contributions: bool = True
) -> Uncertainty:
    """The Monte Carlo uncertainty of `result`'s moments (mass-orthogonal variant).

    **Arguments:** `result` (`analyze_trial`, `analyze_sagittal`); `noise` (default
    `NoiseModel()`); `samples` N; `seed`; `contributions`: also run N samples of each source
    alone, for its share (a source's SD alone; they add in variance where the response is
    near-linear).

    **Returns:** an `Uncertainty` with the SD and the 5 / 95 % quantiles of the samples.
    """
    noise = noise or NoiseModel()
    rng = np.random.default_rng(seed)
    start, before = time.perf_counter(), programs.stats()["compiled"]
    names, nominal = nominal_columns(result)
    _, x = propagate(result, draw(result, noise, samples, rng))
    share = {}
    if contributions:
        for s in SOURCES:
            alone = noise.only(s)
            share[s] = np.sqrt(np.mean(np.var(propagate(result, draw(result, alone, samples, rng))[1], axis=0), axis=0))
    q05, q95 = np.quantile(x, [0.05, 0.95], axis=0)
    stats = {
        "samples": samples,
        "seconds": time.perf_counter() - start,
        "programs_compiled": programs.stats()["compiled"] - before,
    }
    return Uncertainty(
        "montecarlo",
        np.asarray(result.t),
        names,
        nominal,
        np.std(x, axis=0, ddof=1),
        q05,
        q95,
        share,
        x,
        noise.as_dict(result.residual),
        stats,
    )
