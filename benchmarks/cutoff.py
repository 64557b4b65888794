"""Benchmark: the automatic cut-off against a 1 Hz sweep of fixed cut-offs and a classic 2D
Newton–Euler, on van den Bogert's ISB simulated running (true moments known).

The trial sampled like a lab: markers at 100 and 200 Hz (every 100th / 50th sample of the
10 kHz data) with 0.5, 1 and 2 mm of white noise on x and y (five seeds each), the plate at
1 kHz. For each trial: the stance RMS error of the hip, knee and ankle moments (default variant)
at every fixed cut-off of the sweep, at the cut-off each method chooses (``auto``: the
default, the residual closest to white, `gaitjax.signal.whiteness_cutoff`; ``residual``:
Winter's residual analysis over the sagittal default band 2–15 Hz; ``sure``: the minimum of
Stein's unbiased estimate of the markers' acceleration error, for comparison only), and the
classic Newton–Euler (`gaitjax.testing.newton_euler`) with markers and plate at the same
cut-off. The best fixed cut-off of a rate and noise is the sweep's least sum of the three
joints' seed-mean RMS.

``python -m benchmarks.cutoff [--rates 100 200] [--noise 0.5 1 2] [--seeds 5] [--sweep 5 30]``.
Prints, per rate and noise, the seed means; ``--json PATH`` writes every number.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import gaitjax  # noqa: E402, F401  (float64)
from gaitjax.examples.isb import SEGMENTS, isb_running  # noqa: E402
from gaitjax.pipeline import analyze_sagittal  # noqa: E402
from gaitjax.pipeline.ground import plate_wrench  # noqa: E402
from gaitjax.signal import butterworth_lowpass  # noqa: E402
from gaitjax.testing.newton_euler import classic_newton_euler  # noqa: E402

JOINTS = ("hip", "knee", "ankle")
PLATE_STEP = 10  # 1 kHz


def lab_trial(rate: float, noise_mm: float, seed: int):
    """The ISB trial at `rate` with `noise_mm` of white noise on x and y: `(t, points, forces,
    force_t, truth (T, 3), stance (T,))`."""
    data = isb_running()
    step = int(round(1e4 / rate))
    rng = np.random.default_rng(seed)
    t = data.t[::step]
    points = {}
    for name, xyz in data.points.items():
        p = xyz[::step].copy()
        p[:, :2] += 1e-3 * noise_mm * rng.standard_normal((len(t), 2))
        points[name] = p
    forces = {"force": data.force[::PLATE_STEP], "cop": data.cop_x[::PLATE_STEP]}
    return t, points, forces, data.t[::PLATE_STEP], data.moments[::step], data.force[::step, 1] > 0


def stance_rms(moments, truth, stance) -> dict[str, float]:
    return {j: float(np.sqrt(np.mean((moments[j][stance] - truth[stance, k]) ** 2))) for k, j in enumerate(JOINTS)}


def engine_rms(trial, cutoff) -> tuple[float, dict[str, float]]:
    """The cut-off used and the default variant's stance RMS per joint."""
    t, points, forces, force_t, truth, stance = trial
    result = analyze_sagittal(points, t, forces, force_t, segments=SEGMENTS, cutoff=cutoff)
    return result.cutoff, stance_rms(result.joint_moments(), truth, stance)


def classic_rms(trial, fc: float) -> dict[str, float]:
    t, points, forces, force_t, truth, stance = trial
    f, m = plate_wrench(forces)
    fs = 1.0 / (t[1] - t[0])
    ms = classic_newton_euler(points, t, f, m[:, 2], fs, fc, force_t, 1e4 / PLATE_STEP, SEGMENTS)
    return stance_rms(ms, truth, stance)


def acceleration_sure_cutoff(trial) -> float:
    """For comparison: the minimum over cut-offs of Stein's unbiased estimate of the markers'
    acceleration error, summed over the coordinates,
    ``‖D (S − I) y‖² + 2 σ² tr(Dᵀ D S) − σ² tr(Dᵀ D)`` (`D` the second difference, `S` the
    filter, `σ` each coordinate's noise from its fourth differences, 1.4826 MAD / √70)."""
    t, points = trial[0], trial[1]
    fs = 1.0 / (t[1] - t[0])
    x = np.concatenate([p[:, :2] for p in points.values()], axis=1)
    n = len(x)
    d4 = np.diff(x, n=4, axis=0)
    sigma2 = np.sum((1.4826 * np.median(np.abs(d4 - np.median(d4, axis=0)), axis=0)) ** 2 / 70.0)
    grid = np.arange(2.0, fs / 4 + 1e-9, 0.25)
    risk = []
    for fc in grid:
        m = 4 * int(np.ceil(3 * fs / fc)) + 9
        impulse = np.zeros(m)
        impulse[m // 2] = 1.0
        s0, s1, s2 = butterworth_lowpass(impulse, fs, float(fc))[m // 2 : m // 2 + 3]
        r = x - butterworth_lowpass(x, fs, float(fc))
        risk.append(np.sum(np.diff(r, n=2, axis=0) ** 2) + sigma2 * (n - 2) * (2 * (6 * s0 - 8 * s1 + 2 * s2) - 6))
    return float(grid[int(np.argmin(risk))])


def run(rates, noises, seeds, sweep):
    out = []
    for rate in rates:
        for noise in noises:
            for seed in range(seeds):
                trial = lab_trial(rate, noise, seed)
                row = {"rate_hz": rate, "noise_mm": noise, "seed": seed, "sweep": {}, "methods": {}}
                for fc in sweep:
                    row["sweep"][f"{fc:g}"] = engine_rms(trial, float(fc))[1]
                choices = {"auto": "auto", "residual": "residual", "sure": acceleration_sure_cutoff(trial)}
                for name, choice in choices.items():
                    fc, rms = engine_rms(trial, choice)
                    row["methods"][name] = {"cutoff_hz": fc, "engine": rms, "classic": classic_rms(trial, fc)}
                out.append(row)
    return out


def report(rows, sweep):
    keys = sorted({(r["rate_hz"], r["noise_mm"]) for r in rows})
    for rate, noise in keys:
        group = [r for r in rows if (r["rate_hz"], r["noise_mm"]) == (rate, noise)]
        mean = {f: {j: np.mean([r["sweep"][f"{f:g}"][j] for r in group]) for j in JOINTS} for f in sweep}
        best = min(sweep, key=lambda f: sum(mean[f].values()))
        print(f"\n{rate:g} Hz, {noise:g} mm ({len(group)} seeds): sweep (seed means, hip/knee/ankle N·m)")
        print("  " + "; ".join(f"{f:g}: {m['hip']:.1f}/{m['knee']:.1f}/{m['ankle']:.1f}" for f, m in mean.items()))
        print(f"  best fixed (least sum) {best:g} Hz: " + " / ".join(f"{mean[best][j]:.2f}" for j in JOINTS))
        for name in group[0]["methods"]:
            fc = [r["methods"][name]["cutoff_hz"] for r in group]
            eng = {j: np.mean([r["methods"][name]["engine"][j] for r in group]) for j in JOINTS}
            cla = {j: np.mean([r["methods"][name]["classic"][j] for r in group]) for j in JOINTS}
            print(
                f"  {name:9s} fc {np.mean(fc):5.2f} ({min(fc):.2f}–{max(fc):.2f}) Hz: "
                + " / ".join(f"{eng[j]:.2f}" for j in JOINTS)
                + "  vs best: "
                + " / ".join(f"{eng[j] / mean[best][j]:.2f}" for j in JOINTS)
                + "  vs classic: "
                + " / ".join(f"{eng[j] / cla[j]:.2f}" for j in JOINTS)
            )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 200.0])
    parser.add_argument("--noise", type=float, nargs="+", default=[0.5, 1.0, 2.0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--sweep", type=float, nargs=2, default=[5.0, 30.0], metavar=("LO", "HI"))
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    sweep = np.arange(args.sweep[0], args.sweep[1] + 0.5, 1.0)
    start = time.perf_counter()
    rows = run(args.rates, args.noise, args.seeds, sweep)
    report(rows, sweep)
    print(f"\n{len(rows)} trials in {time.perf_counter() - start:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
