"""Monte Carlo: perturbed copies of a trial through the run's own compiled programs, as more frames.

Each sample is the trial with every source of the `NoiseModel` drawn once: a cut-off, at which
the trial is low-passed again by the run's own stages (`Result.refilter`; the cut-offs are
`CUTOFF_LEVELS` equiprobable levels of the log-normal, so the trial is filtered that many times
for any number of samples), white marker noise through the Butterworth filter at the sample's
cut-off, a constant offset of each hip centre and of each foot's centre of pressure, segment
masses (total held) and centres of mass. The samples' points are stacked along the frame axis and go through the
same per-frame programs as the run (`consistent_kinematics`, the mass-orthogonal projection,
`inverse_dynamics`), so no sample compiles anything; only the cubic splines of the derivatives
are fitted per sample (as columns of one fit). docs/method.md §17.
"""

from __future__ import annotations

import time
from dataclasses import replace
from statistics import NormalDist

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

__all__ = ["CUTOFF_LEVELS", "Draws", "cutoff_levels", "draw", "monte_carlo", "propagate", "refiltered"]

SAMPLES = 100
"""Monte Carlo samples by default."""

CUTOFF_LEVELS = 8
"""Distinct cut-offs of a Monte Carlo (`cutoff_levels`)."""


class Draws:
    """N perturbed copies of a run's inputs: `points` name → `(N, T, 3)` (m), `ground` side →
    (force, moment about the origin) `(N, T, 3)`, `inertia` a `BodyInertia` per sample (or
    ``None``: the run's, for all), `cutoff` `(N,)` each sample's markers' cut-off (Hz)."""

    def __init__(self, points, ground, inertia, cutoff):
        self.points, self.ground, self.inertia, self.cutoff = points, ground, inertia, cutoff

    @property
    def n(self) -> int:
        return next(iter(self.points.values())).shape[0]


def cutoff_levels(fc: float, sd: float, fs: float, levels: int = CUTOFF_LEVELS) -> np.ndarray:
    """`levels` equiprobable cut-offs (Hz) of ``fc · exp(sd · z)``, ``z`` standard normal: each
    the conditional mean of its share of ``z``, scaled so that the levels' SD of ``log`` is
    `sd`; capped at 0.45 `fs` (below Nyquist)."""
    normal = NormalDist()
    edges = np.array([-np.inf] + [normal.inv_cdf(k / levels) for k in range(1, levels)] + [np.inf])
    density = np.array([0.0 if np.isinf(e) else normal.pdf(e) for e in edges])
    means = levels * (density[:-1] - density[1:])
    z = means / np.sqrt(np.mean(means**2))
    return np.minimum(fc * np.exp(sd * z), 0.45 * fs)


def refiltered(result, cutoffs) -> Draws:
    """`result`'s points (with the marker map's vectors) and ground reaction for each of the
    `cutoffs` `(N,)` (Hz): the run's own plus the change the run's stages make when they
    low-pass the trial at that cut-off instead of the run's (`Result.refilter`), so a sample
    at the run's cut-off is the run. **Returns:** `Draws` with the run's segments."""
    topo = result.model.topology
    cutoffs = np.asarray(cutoffs, dtype=np.float64)
    vectors = result.landmarks.vectors if result.landmarks is not None else {}
    own = {p: result.points[p] for p in topo.point_names if p in result.points}
    own |= {v: vectors[v] for v in topo.vector_names if v in vectors}

    def copies(x):
        return np.repeat(np.asarray(x)[None], len(cutoffs), axis=0)

    points = {p: copies(x) for p, x in own.items()}
    ground = {s: tuple(copies(a) for a in fm) for s, fm in result.ground.items()}
    shifted = np.flatnonzero(cutoffs != result.cutoff)
    if shifted.size:
        if result.refilter is None:
            raise ValueError(
                "this result keeps no unfiltered trial to low-pass again (Result.refilter): analyse it with "
                "gaitjax.pipeline, or set the cut-off's SD to 0 (NoiseModel(cutoff_sd=0), --cutoff-sd 0)"
            )
        base_points, base_ground = result.refilter.at(result.cutoff)
        for c in np.unique(cutoffs[shifted]):
            k = cutoffs == c
            at_points, at_ground = result.refilter.at(float(c))
            for p in points:
                points[p][k] += at_points[p] - base_points[p]
            for s, fm in ground.items():
                for a, at, base in zip(fm, at_ground[s], base_ground[s], strict=True):
                    a[k] += at - base
    return Draws(points, ground, None, cutoffs)


def hip_methods(result) -> dict[str, str]:
    """Hip point → the estimator that placed it (a lab trial's), else empty."""
    return dict((result.subject.get("hip_centres") or {}).get("method", {}))


def draw(result, noise: NoiseModel, n: int, rng: np.random.Generator) -> Draws:
    """`n` perturbed copies of `result`'s filtered points (with the marker map's unit vectors the
    model was given, perturbed by the cut-off only), ground reaction and segments."""
    t = np.asarray(result.t)
    fs = 1.0 / float(np.median(np.diff(t)))
    cutoffs = np.full(n, float(result.cutoff))
    if noise.cutoff_sd > 0:
        cutoffs = cutoff_levels(result.cutoff, noise.cutoff_sd, fs)[rng.integers(CUTOFF_LEVELS, size=n)]
    draws = refiltered(result, cutoffs)
    names = [p for p in result.model.topology.point_names if p in result.points]
    X = np.stack([np.asarray(result.points[p]) for p in names], axis=1)  # (T, P, 3)
    moving = varying(X.reshape(len(t), -1)).reshape(X.shape[1:])  # planar data: z stays 0
    sd = noise.marker_noise(result.residual)
    offsets = np.zeros((n, *X.shape))
    if sd > 0:
        white = sd * rng.standard_normal(offsets.shape) * moving
        for c in np.unique(cutoffs):  # through the filter at each sample's cut-off
            offsets[cutoffs == c] = butterworth_lowpass(white[cutoffs == c], fs, float(c), axis=1, pad=result.ends)
    methods = hip_methods(result)
    for k, p in enumerate(names):
        s = noise.hip_centre_sd.get(methods.get(p), 0.0)
        if s > 0:
            offsets[:, :, k] += s * rng.standard_normal((n, 1, 3)) * moving[k]
    points = dict(draws.points)
    for k, p in enumerate(names):
        points[p] = points[p] + offsets[:, :, k]
    ground = {}
    for s, (f, m) in draws.ground.items():
        d = noise.cop_sd * rng.standard_normal((n, 1, 3)) * np.array([1.0, 0.0, 1.0])  # on the floor (y up)
        ground[s] = (f, m + np.cross(d, f))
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
    return Draws(points, ground, inertia, cutoffs)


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

    **Returns:** an `Uncertainty` with the SD and the 5 / 95 % quantiles of the samples (at the
    order statistics ``p (N + 1)``: a 90 % band for a new draw, whatever N).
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
    # The order statistics at p (N + 1): a new draw falls between them with probability 0.90
    # (NumPy's default, at 1 + p (N − 1), covers 0.856 of draws at N = 40, 0.882 at N = 100).
    q05, q95 = np.quantile(x, [0.05, 0.95], axis=0, method="weibull")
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
