"""What a user waits for: `gaitjax analyze --example walking` as a new process with an empty
program cache (the first run after installing), as new processes with the cache it left (every
later run), and repeated inside one process (the same-run baseline); and the bundled walking
trial through `gaitjax.pipeline.analyze_trial`, stage by stage. Stages of `python -m benchmarks`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from importlib import resources
from pathlib import Path

from .timing import Stats, peak_rss_mb, timed

SUBJECT = ("gaitjax.examples", "data", "opensim_subject01")
OPENSIM_MASS, ASSUMED_HEIGHT = 72.6, 1.80  # kg (stated by the data set); m (assumed: not stated)


def stage_bundled_trial() -> dict:
    """The bundled OpenSim walking trial through the whole-body pipeline, if this gaitjax has it."""
    from gaitjax import pipeline

    if not hasattr(pipeline, "analyze_trial"):
        return {"status": "not available in this version (no gaitjax.pipeline.analyze_trial)"}
    from gaitjax.io import read_grf_mot, read_trc
    from gaitjax.landmarks import builtin_map

    with resources.as_file(resources.files(SUBJECT[0]).joinpath(*SUBJECT[1:])) as data:
        data = Path(data)
        trial, static = read_trc(data / "subject01_walk1.trc"), read_trc(data / "subject01_static.trc")
        plates = list(read_grf_mot(data / "subject01_walk1_grf.mot", data / "subject01_walk1_grf.xml").values())
    result, seconds = timed(
        lambda: pipeline.analyze_trial(
            trial,
            plates,
            marker_map=builtin_map("opensim-gait2354"),
            mass=OPENSIM_MASS,
            height=ASSUMED_HEIGHT,
            static=static,
        )
    )
    return {
        "status": "ok",
        "frames": len(result.t),
        "total_s": seconds,
        "height_m_assumed": ASSUMED_HEIGHT,
        "stages_s": {k: float(v) for k, v in result.timings.items()},
        "peak_rss_mb": peak_rss_mb(),
    }


_REPEAT_IN_PROCESS = """
import sys, time
from gaitjax.cli import main
times = []
for _ in range(int(sys.argv[2])):
    start = time.perf_counter()
    main(["analyze", "--example", "walking", "--out", sys.argv[1]])
    times.append(time.perf_counter() - start)
print("TIMES", *times)
"""


def stage_startup(repeats: int = 5) -> dict:
    """`gaitjax analyze --example walking` (outputs and plots included) as the user runs it: a
    new process on an empty program cache (the first run after installing), `repeats` new
    processes on the cache it left, and `repeats` runs inside one process after its first."""
    import resource
    import time

    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, GAITJAX_CACHE_DIR=str(Path(tmp) / "cache"), OPENBLAS_NUM_THREADS="1")
        env.pop("GAITJAX_CACHE", None)

        def process(*args) -> tuple[float, str]:
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True, timeout=900)
            if proc.returncode:
                raise RuntimeError(proc.stderr.strip().splitlines()[-1])
            return time.perf_counter() - start, proc.stdout

        cli = ("-m", "gaitjax.cli", "analyze", "--example", "walking", "--out", str(Path(tmp) / "out"))
        first, _ = process(*cli)
        later = [process(*cli)[0] for _ in range(repeats)]
        _, text = process("-c", _REPEAT_IN_PROCESS, str(Path(tmp) / "out"), str(repeats + 1))
        inside = [float(x) for x in next(ln for ln in text.splitlines() if ln.startswith("TIMES")).split()[2:]]
        summary = json.loads((Path(tmp) / "out" / "summary.json").read_text())
    return {
        "first_run_s": first,
        "second_run": Stats.of(later).asdict(),
        "in_process": Stats.of(inside).asdict(),
        "stages_s_last_in_process": summary["timings_s"],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
    }
