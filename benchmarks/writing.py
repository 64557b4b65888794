"""``python -m benchmarks.writing``: how long a long trial's outputs take to write.

The bundled walking trial (151 frames at 60 Hz) is played forward and back until it has
``--frames`` frames (10,000 by default: 167 s; every seam continuous in position, the plates
likewise), run once through the whole-body pipeline, then its outputs are written ``--repeats``
times (`gaitjax.report.write_outputs`), timed as a whole and per group of files (tables, gait
cycles, plots). The same-run baseline is the gait cycles' time normalization done as it was
before one spline fit per side served every stride and variable: one fit per stride and
variable.

    OPENBLAS_NUM_THREADS=1 python -m benchmarks.writing [--frames 10000] [--repeats 3] [--no-baseline]

Prints one JSON document (the machine's load average with it: the figures are wall-clock).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from .timing import Stats  # noqa: E402


def there_and_back(x: np.ndarray, n: int) -> np.ndarray:
    """`x` `(T, …)` played forward, backward, forward, … to `n` samples (continuous at every
    seam: the sample at a turn is not repeated)."""
    period = 2 * (len(x) - 1)
    k = np.arange(n) % period
    return x[np.where(k < len(x), k, period - k)]


def long_trial(frames: int):
    """The walking example stretched to `frames` marker frames: ``(markers, plates, example)``."""
    from gaitjax.examples import walking_example

    ex = walking_example()
    m = ex.markers
    markers = replace(m, positions=there_and_back(m.positions, frames), t=np.arange(frames) / m.rate)
    plates = []
    for p in ex.plates:
        n = (frames - 1) * round(p.rate / m.rate) + 1
        stretched = {k: there_and_back(getattr(p, k), n) for k in ("force", "cop", "free_moment")}
        plates.append(replace(p, t=np.arange(n) / p.rate, **stretched))
    return markers, plates, ex


def per_stride_normalization(result) -> float:
    """Seconds of the baseline: every stride and variable of `gait_cycles` normalized by a
    spline fitted to that variable alone for that stride, as the cycles were computed before."""
    from gaitjax.cycles import MOMENTS, gait_events, strides
    from gaitjax.signal.spline import evaluate, not_a_knot

    found = strides(gait_events(result.t, result.points, result.ground))
    start = time.perf_counter()
    for side in result.sides:
        moments = result.joint_moments("mass_orthogonal", side)
        series = [moments[j] for j in result.joints[side] if j in MOMENTS]
        series += [y / result.subject["mass_kg"] for y in series]
        if result.angles is not None:
            series += list(np.asarray(result.angles)[:, :3].T)  # as many angle curves as the cycles have
        for s in (s for s in found if s.side == side):
            times = s.start + np.arange(101.0) / 100.0 * (s.end - s.start)
            for y in series:
                evaluate(result.t, not_a_knot(result.t, y), times)
    return time.perf_counter() - start


def _mark(marks: list, stage: str) -> None:
    marks.append((stage, time.perf_counter()))


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.writing", description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-baseline", action="store_true", help="skip the per-stride baseline (~10 min)")
    args = parser.parse_args()

    from gaitjax.cycles import gait_cycles
    from gaitjax.landmarks import builtin_map
    from gaitjax.pipeline import analyze_trial
    from gaitjax.report import preload_plotting, write_outputs

    preload_plotting().join()  # matplotlib's import is not the writers' (the CLI overlaps it with the analysis)
    markers, plates, ex = long_trial(args.frames)
    start = time.perf_counter()
    result = analyze_trial(
        markers, plates, marker_map=builtin_map(ex.marker_map), static=ex.static, mass=ex.mass, height=ex.height
    )
    computed = time.perf_counter() - start
    totals, groups = [], {}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeats):
            marks: list[tuple[str, float]] = []
            start = time.perf_counter()
            paths = write_outputs(result, Path(folder) / "out", progress=partial(_mark, marks))
            end = time.perf_counter()
            totals.append(end - start)
            for (stage, t0), (_, t1) in zip(marks, marks[1:] + [("end", end)], strict=True):
                groups.setdefault(stage, []).append(t1 - t0)
        megabytes = sum(os.path.getsize(p) for p in paths) / 1e6
    cycles = gait_cycles(result)
    out = {
        "frames": args.frames,
        "strides": {s: sum(x.side == s for x in cycles.strides) for s in ("r", "l")},
        "analysis_s (compilation included)": computed,
        "write_outputs_s": Stats.of(totals).asdict(),
        "per_group_s": {k: Stats.of(v).asdict() for k, v in groups.items()},
        "files": len(paths),
        "megabytes": round(megabytes, 1),
        "baseline: cycles normalized one spline per stride and variable, s": (
            None if args.no_baseline else per_stride_normalization(result)
        ),
        "load_average_1_5_15": os.getloadavg(),
        "cpus": os.cpu_count(),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
