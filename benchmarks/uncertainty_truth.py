"""Benchmark: the moments' 90 % band against a whole-body truth.

``python -m benchmarks.uncertainty_truth [--seeds 20] [--samples 40] [--cutoff 6] [--out FILE]``

The truth is `benchmarks.fitting_synthetic`'s: the 33-body model of a 1.70 m, 70 kg subject
(de Leva's table) moving by `gaitjax.testing.models.smooth_motion` (1.5 s at 100 Hz), the exact
net external wrench on the right foot as its ground reaction, and its exact joint moments. Each
seed perturbs it by the noise model the band states (`gaitjax.uncertainty.NoiseModel`): 1 mm of
white noise on every coordinate of every point (the unit vectors exact), the segment table the
analysis believes 5 % off in each mass (the total held) and 1 cm in each centre of mass, the
centre of pressure shifted by N(0, 3 mm) along the floor; the points are low-passed at one
cut-off and the trial goes through the pipeline's steps 4–5 (`solve_variants`) into a `Result`,
whose Monte Carlo band (N samples through the run's programs) is then measured:

- against the **noise-free answer** (the same pipeline on the exact points and table): what the
  band claims to cover;
- against the **truth**, with the band of those sources, and with the cut-off's spread too
  (`NoiseModel.cutoff_sd`, its default);
- the filter's bias (noise-free answer against the truth), RMS over every frame and over the
  interior frames (15 from each end);

for each of the filter's ends (odd reflection, the default; the curvature continued:
`gaitjax.pipeline.condition.ENDS`).

Reported per angle driver of the legs, and over the legs', the trunk and head's and the arms'
drivers. BLAS single-threaded.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from datetime import date  # noqa: E402
from pathlib import Path  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from gaitjax.dynamics import BodyInertia  # noqa: E402
from gaitjax.pipeline.condition import ENDS  # noqa: E402
from gaitjax.pipeline.ground import ground_loads  # noqa: E402
from gaitjax.pipeline.result import Result  # noqa: E402
from gaitjax.pipeline.subject import Subject, subject_model  # noqa: E402
from gaitjax.pipeline.variants import Stages, solve_variants  # noqa: E402
from gaitjax.signal import butterworth_lowpass  # noqa: E402
from gaitjax.uncertainty import CUTOFF_SD, NoiseModel, moment_columns, monte_carlo  # noqa: E402

from .fitting_synthetic import FRAMES, RATE, REGIONS, truth  # noqa: E402
from .suite import machine  # noqa: E402

NOISE = NoiseModel(marker_sd=1e-3, hip_centre_sd={}, mass_cv=0.05, com_sd=0.01, cop_sd=0.003, cutoff_sd=0.0)
LEGS = ("hip_r_flexion", "hip_r_adduction", "knee_r_flexion", "ankle_r_dorsiflexion", "hip_l_flexion", "knee_l_flexion")
INTERIOR = 15  # frames left out at each end for the interior figures


class PointsRefilter:
    """The trial's noisy points low-passed again at another cut-off (the unit vectors exact, the
    ground reaction exact and unfiltered): `Result.refilter` for the cut-off source."""

    def __init__(self, topology, noisy, exact, ground, ends):
        self.topology, self.noisy, self.exact, self.ground, self.ends = topology, noisy, exact, ground, ends

    def at(self, fc: float):
        return filtered(self.topology, self.noisy, self.exact, fc, self.ends), self.ground


def filtered(topology, noisy, exact, fc: float, ends: str) -> dict[str, np.ndarray]:
    """Every slot: the points of `noisy` low-passed at `fc` with the filter's `ends`, the unit
    vectors of `exact`."""
    return {
        n: butterworth_lowpass(noisy[:, i], RATE, fc, pad=ends) if n in topology.point_names else exact[:, i]
        for i, n in enumerate(topology.slot_names)
    }


def analysed(wb, t, data, inertia, ground, fc: float, ends: str, refilter=None) -> Result:
    """The pipeline's steps 4–5 on the filtered `data` with the segment table `inertia`."""
    topo = wb.topology
    describe = subject_model("whole-body")
    joints = {s: describe.joints(s) for s in "rl"}
    subject = Subject(topo, data, inertia, "rl", joints, {}, wb.anatomical)
    stage = Stages(None)
    solved = solve_variants(subject, t, ground_loads(topo, ground), stage)
    points = {n: data[n] for n in topo.point_names}
    result = Result.of(t, (fc, fc), None, points, ground, subject, solved, {}, stage, ())
    vectors = type("Vectors", (), {"vectors": {v: data[v] for v in topo.vector_names}})()
    return replace(result, landmarks=vectors, refilter=refilter, ends=ends)


def believed_table(wb, rng) -> BodyInertia:
    """The table the analysis believes: each mass × (1 + 5 % z), the total held; each centre of
    mass + 1 cm z per axis; the inertia about it scaled with the mass."""
    m0 = np.asarray(wb.inertia.mass)
    mass = m0 * (1 + NOISE.mass_cv * rng.standard_normal(m0.shape))
    mass *= m0.sum() / mass.sum()
    com = np.asarray(wb.inertia.com) + NOISE.com_sd * rng.standard_normal(wb.inertia.com.shape) * (m0 > 0)[:, None]
    ratio = np.where(m0 > 0, mass / np.where(m0 > 0, m0, 1.0), 1.0)
    return BodyInertia(jnp.asarray(mass), jnp.asarray(com), wb.inertia.inertia * ratio[:, None, None])


def coverage(wb, exact, loads, true_moment, ends: str, args) -> dict:
    """The rows of one filter's `ends`: per leg driver and per region, the share of frames the
    band covers (all frames and the interior) and the filter's bias."""
    topo = wb.topology
    t = np.asarray(exact.t)
    X = np.asarray(exact.q).reshape(FRAMES, -1, 3)
    force, point, moment = (np.asarray(a)[:, 0] for a in (loads.force, loads.point, loads.moment))
    zero = np.zeros_like(force)
    exact_ground = {"r": (force, moment + np.cross(point, force)), "l": (zero, zero)}
    reference = analysed(wb, t, filtered(topo, X, X, args.cutoff, ends), wb.inertia, exact_ground, args.cutoff, ends)
    res = reference.dynamics["mass_orthogonal"]
    names = tuple(moment_columns(res, topo.drivers, reference.joints))
    free = moment_columns(res, topo.drivers, reference.joints)
    true = moment_columns(replace(res, moment=jnp.asarray(true_moment)), topo.drivers, reference.joints)
    free, true = (np.stack([np.asarray(c[n]) for n in names], axis=-1) for c in (free, true))
    points = [topo.slot_names.index(n) for n in topo.point_names]
    covered = {"noise_free": [], "truth": [], "truth_with_cutoff": []}
    for seed in range(args.seeds):
        rng = np.random.default_rng(1000 + seed)
        noisy = X.copy()
        noisy[:, points] += NOISE.marker_sd * rng.standard_normal(noisy[:, points].shape)
        inertia = believed_table(wb, rng)
        shift = NOISE.cop_sd * rng.standard_normal(3) * np.array([1.0, 0.0, 1.0])
        ground = {"r": (force, exact_ground["r"][1] + np.cross(shift, force)), "l": (zero, zero)}
        refilter = PointsRefilter(topo, noisy, X, ground, ends)
        data = filtered(topo, noisy, X, args.cutoff, ends)
        result = analysed(wb, t, data, inertia, ground, args.cutoff, ends, refilter)
        for key, noise in (("noise_free", NOISE), ("truth_with_cutoff", replace(NOISE, cutoff_sd=CUTOFF_SD))):
            u = monte_carlo(result, noise, samples=args.samples, seed=seed, contributions=False)
            assert u.names == names and u.stats["programs_compiled"] == 0
            if key == "noise_free":
                covered["noise_free"].append((u.q05 <= free) & (free <= u.q95))
                covered["truth"].append((u.q05 <= true) & (true <= u.q95))
            else:
                covered[key].append((u.q05 <= true) & (true <= u.q95))
    covered = {k: np.array(v) for k, v in covered.items()}  # (seeds, T, C)
    angle_drivers = {d.name for d in topo.drivers if d.kind == "angle"}
    angles = [n for n in names if n in angle_drivers]
    regions = {r: [n for n in angles if n.startswith(prefixes)] for r, prefixes in REGIONS.items()}
    regions["trunk and head"] = [n for n in angles if not any(n in v for v in regions.values())]
    bias = free - true

    def share(mask, cols, frames=slice(None)):
        return float(mask[:, frames][:, :, [names.index(c) for c in cols]].mean())

    def rms(a, cols, frames=slice(None)):
        return float(np.sqrt(np.mean(a[frames][:, [names.index(c) for c in cols]] ** 2)))

    inside = slice(INTERIOR, -INTERIOR)
    out = {"columns": {}, "regions": {}}
    for label, cols in [(c, [c]) for c in LEGS] + [(r, v) for r, v in regions.items()]:
        row = {k: share(m, cols) for k, m in covered.items()}
        row |= {f"{k}_interior": share(m, cols, inside) for k, m in covered.items()}
        row |= {"bias_rms_nm": rms(bias, cols), "bias_rms_interior_nm": rms(bias, cols, inside)}
        out["columns" if label in LEGS else "regions"][label] = row
    return out


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.uncertainty_truth", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--samples", type=int, default=40)
    parser.add_argument("--cutoff", type=float, default=6.0, help="the markers' cut-off, Hz")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "uncertainty_truth.json")
    args = parser.parse_args()
    start = time.perf_counter()
    wb, _, exact, loads, true_moment = truth()
    out = {
        "date": date.today().isoformat(),
        "machine": machine(),
        "seeds": args.seeds,
        "samples": args.samples,
        "cutoff_hz": args.cutoff,
        "cutoff_sd": CUTOFF_SD,
        "ends": {ends: coverage(wb, exact, loads, true_moment, ends, args) for ends in ENDS},
        "seconds": 0.0,
    }
    out["seconds"] = time.perf_counter() - start
    print(f"{args.seeds} seeds × {args.samples} samples, cut-off {args.cutoff:g} Hz, {out['seconds']:.0f} s")
    for ends, rows in out["ends"].items():
        print(
            f"{ends + ' ends':22s} {'noise-free':>10s} {'truth':>7s} {'+cut-off':>9s}   interior (frames "
            f"{INTERIOR}..−{INTERIOR})             filter bias RMS, N·m (all / interior)"
        )
        for label, row in {**rows["columns"], **rows["regions"]}.items():
            print(
                f"{label:22s} {row['noise_free']:10.2f} {row['truth']:7.2f} {row['truth_with_cutoff']:9.2f}   "
                f"{row['noise_free_interior']:.2f} / {row['truth_interior']:.2f} / "
                f"{row['truth_with_cutoff_interior']:.2f}   {row['bias_rms_nm']:.2f} / "
                f"{row['bias_rms_interior_nm']:.2f}"
            )
    args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
