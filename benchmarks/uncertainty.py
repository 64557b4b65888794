"""Benchmark: the moments' uncertainty on the walking example (151 frames, the 33-body model).

Times, after a first call that loads or compiles every program: the run itself
(`walking_example().analyze()`), the Monte Carlo of N samples (`gaitjax.uncertainty.monte_carlo`,
without and with each source's share), the linearized estimate (`linearized`), each the median
of ``--repeats`` calls; the programs compiled per sample (must be 0); the first call of the
linearized estimate (its program's compile or load); and the table of which source dominates
the hip, knee and ankle moments of each side, by both methods, with each one's RMS SD.

``python -m benchmarks.uncertainty [--samples 100] [--repeats 3] [--json PATH]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import gaitjax  # noqa: E402, F401  (float64)
from gaitjax import programs  # noqa: E402
from gaitjax.examples import walking_example  # noqa: E402
from gaitjax.uncertainty import linearized, monte_carlo  # noqa: E402

from .timing import Stats  # noqa: E402

COLUMNS = ("hip_{s}_flexion", "hip_{s}_adduction", "knee_{s}_flexion", "ankle_{s}_dorsiflexion")


def timed(fn, repeats: int):
    """`(Stats, last value)` of `repeats` calls of `fn`."""
    seconds, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        seconds.append(time.perf_counter() - start)
    return Stats.of(seconds), out


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.uncertainty", description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", help="write every number here")
    args = parser.parse_args()
    example = walking_example()
    start = time.perf_counter()
    result = example.analyze()
    first_run = time.perf_counter() - start
    start = time.perf_counter()
    linearized(result)
    first_linear = time.perf_counter() - start
    monte_carlo(result, samples=2, contributions=False)  # every program in memory
    run, _ = timed(example.analyze, args.repeats)
    before = programs.stats()["compiled"]
    mc, u_mc = timed(lambda: monte_carlo(result, samples=args.samples, contributions=False), args.repeats)
    mc_shares, u_mc = timed(lambda: monte_carlo(result, samples=args.samples), 1)
    linear, u_lin = timed(lambda: linearized(result), args.repeats)
    compiled = programs.stats()["compiled"] - before
    frames = len(result.t)
    out = {
        "frames": frames,
        "samples": args.samples,
        "first_run_s": first_run,
        "first_linearized_s": first_linear,
        "run_s": run.asdict(),
        "monte_carlo_s": mc.asdict(),
        "monte_carlo_us_per_sample_frame": 1e6 * mc.median / (args.samples * frames),
        "monte_carlo_with_shares_s": mc_shares.asdict(),
        "linearized_s": linear.asdict(),
        "programs_compiled_while_propagating": compiled,
        "programs_compiled_per_sample": compiled / (args.samples * (args.repeats + 5)),
        "dominant": {},
    }
    print(f"walking example: {frames} frames; run {run.median:.2f} s (first {first_run:.1f} s)")
    print(
        f"Monte Carlo N = {args.samples}: {mc.median:.2f} s ({out['monte_carlo_us_per_sample_frame']:.0f} µs per "
        f"sample-frame), with each source's share {mc_shares.median:.1f} s; linearized {linear.median:.2f} s "
        f"(first call {first_linear:.1f} s); programs compiled while propagating: {compiled}"
    )
    print(f"{'column':24s} {'linear SD':>10s} {'MC SD':>8s}  dominant (linear / MC), N·m RMS over the trial")
    for side in result.sides:
        for pattern in COLUMNS:
            name = pattern.format(s=side)
            lin, mcs = u_lin.summary(), u_mc.summary()
            row = {
                "linear_sd": lin["sd_rms"][name],
                "montecarlo_sd": mcs["sd_rms"][name],
                "linear": {s: c[name] for s, c in lin["contributions_sd_rms"].items()},
                "montecarlo": {s: c[name] for s, c in mcs["contributions_sd_rms"].items()},
            }
            out["dominant"][name] = row
            shares = ", ".join(f"{s} {row['linear'][s]:.2f}" for s in row["linear"])
            print(
                f"{name:24s} {row['linear_sd']:10.2f} {row['montecarlo_sd']:8.2f}  "
                f"{u_lin.dominant()[name]} / {u_mc.dominant()[name]}  ({shares})"
            )
    assert np.isfinite(mc.median)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
