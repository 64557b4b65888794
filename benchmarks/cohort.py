"""A cohort: 24 copies of the walking trial, each with its own marker noise, the program cache
warm — one `gaitjax analyze` process per trial, `gaitjax batch` in one process and on local Dask
clusters of one and two workers, against OpenSim's IK and ID a process per trial, one and two at
a time; and the cost per trial as the cohort grows to 200 trials. A stage of `python -m benchmarks`.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from .timing import Stats
from .user_run import ASSUMED_HEIGHT, OPENSIM_MASS, SUBJECT


def stage_cohort(trials: int = 24, osim: str | None = None, largest: int = 200) -> dict:
    """A cohort of `trials` copies of the bundled walking trial (151 frames; each with its own
    2 mm of extra marker noise): one `gaitjax analyze` process per trial, against `gaitjax
    batch` in one process and on local Dask clusters of 1 and 2 workers (every table; and on 2
    workers with each trial's plots too), and the peer — OpenSim's IK and ID, a process per
    trial, one and two at a time — given its model `osim`. The program cache is warm (the cohort
    of a lab that has run gaitjax before); a batch's wall time includes starting its workers.
    The cost per trial as the cohort grows, up to `largest` trials, on 2 workers."""
    import time

    from gaitjax.io import read_trc, write_csv

    data = resources.files(SUBJECT[0]).joinpath(*SUBJECT[1:])
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        env = dict(os.environ, GAITJAX_CACHE_DIR=str(root / "cache"), OPENBLAS_NUM_THREADS="1")
        env.pop("GAITJAX_CACHE", None)
        for name in ("subject01_walk1_grf.mot", "subject01_walk1_grf.xml", "subject01_static.trc"):
            shutil.copy(data / name, root / name)
        walk = read_trc(data / "subject01_walk1.trc")
        lines = [
            f"[subjects.S01]\nmass = {OPENSIM_MASS}\nheight = {ASSUMED_HEIGHT}\n"
            'static = "subject01_static.trc"\nmarker_map = "opensim-gait2354"\n'
        ]
        rng = np.random.default_rng(0)
        for k in range(max(trials, largest)):
            noisy = walk.positions + 0.002 * rng.standard_normal(walk.positions.shape)
            write_csv(root / f"walk{k:03d}.csv", dataclasses.replace(walk, positions=noisy).to_table())
            lines.append(
                f'[subjects.S01.trials.walk{k:03d}]\nmarkers = "walk{k:03d}.csv"\nforces = "subject01_walk1_grf.mot"\n'
            )
        (root / "cohort.toml").write_text("\n".join(lines[: trials + 1]))
        sizes = sorted({max(1, trials // 4), max(1, trials // 2), trials, largest})
        for n in sizes:  # the first n trials: the cost per trial as the cohort grows
            (root / f"cohort{n}.toml").write_text("\n".join(lines[: n + 1]))

        def process(*args) -> float:
            start = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, "-m", "gaitjax.cli", *args], env=env, capture_output=True, text=True, timeout=1800
            )
            if proc.returncode:
                raise RuntimeError((proc.stderr.strip().splitlines() or ["(no output)"])[-1])
            return time.perf_counter() - start

        analyze = [
            "--static",
            str(root / "subject01_static.trc"),
            "--marker-map",
            "opensim-gait2354",
            "--mass",
            str(OPENSIM_MASS),
            "--height",
            str(ASSUMED_HEIGHT),
        ]
        one = lambda k: process(  # noqa: E731
            "analyze",
            "--markers",
            str(root / f"walk{k:03d}.csv"),
            "--forces",
            str(root / "subject01_walk1_grf.mot"),
            *analyze,
            "--out",
            str(root / f"a{k}"),
        )
        one(0)  # fills the program cache
        sequential = [one(k) for k in range(trials)]
        runs = {"sequential_processes_s": sum(sequential)}
        for label, extra in (
            ("batch_s", []),
            ("batch_1_worker_s", ["--workers", "1"]),
            ("batch_2_workers_s", ["--workers", "2"]),
            ("batch_2_workers_plots_s", ["--workers", "2", "--plots"]),
        ):
            runs[label] = process(
                "batch", str(root / "cohort.toml"), "--out", str(root / label), "--no-progress", *extra
            )
        in_worker = _trial_seconds(root / "batch_2_workers_s")
        in_worker_plots = _trial_seconds(root / "batch_2_workers_plots_s")
        rows = (root / "batch_2_workers_s" / "cohort" / "summary.csv").read_text().splitlines()[1:]
        peer = _opensim_cohort(osim, trials, root / "opensim") if osim else None
        if peer is not None:
            runs |= {"opensim_processes_s": peer["one_at_a_time_s"], "opensim_two_at_a_time_s": peer["two_at_a_time_s"]}
        growing = {}
        for n in sizes:
            label = f"growing_{n}"
            wall = process(
                "batch", str(root / f"cohort{n}.toml"), "--out", str(root / label), "--no-progress", "--workers", "2"
            )
            growing[n] = {"wall_s": wall, "per_trial_s": wall / n, "in_worker_s": _trial_seconds(root / label)}
    return {
        "trials": trials,
        "ok": sum(",ok," in r for r in rows),
        "per_process_s": Stats.of(sequential).asdict(),
        **runs,
        "trials_per_minute": {k.removesuffix("_s"): 60 * trials / v for k, v in runs.items()},
        "in_worker_s": in_worker,
        "in_worker_plots_s": in_worker_plots,
        "opensim": peer or {"status": "not run: no --osim model"},
        "growing_2_workers": growing,
    }


def _opensim_cohort(osim: str, trials: int, root: Path) -> dict:
    """OpenSim's IK then ID on the walking trial `trials` times, a new process per trial (as a
    lab scripts it: `benchmarks.peer`), one at a time and two at a time; wall seconds."""
    import time
    from concurrent.futures import ThreadPoolExecutor

    from .peer import copy_trial

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join(
        filter(None, (str(Path(__file__).resolve().parent.parent), env.get("PYTHONPATH")))
    )

    def trial(folder: Path) -> float:
        folder.mkdir(parents=True)
        copy_trial(folder)
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "benchmarks.peer", str(Path(osim).resolve()), str(folder)],
            env=env,
            cwd=folder,  # OpenSim's log goes there
            check=True,
            capture_output=True,
            timeout=600,
        )
        return time.perf_counter() - start

    out = {}
    for name, at_once in (("one_at_a_time", 1), ("two_at_a_time", 2)):
        start = time.perf_counter()
        with ThreadPoolExecutor(at_once) as pool:
            each = list(pool.map(trial, (root / f"{name}-{k}" for k in range(trials))))
        out[f"{name}_s"] = time.perf_counter() - start
        out[f"{name}_per_process_s"] = Stats.of(each).asdict()
    return {"status": "ok"} | out


def _trial_seconds(out: Path) -> dict:
    """Median seconds of a trial inside its worker (reading, analysis, tables and plots), from
    the cohort's ``summary.csv``."""
    import csv

    with open(out / "cohort" / "summary.csv", newline="") as fh:
        seconds = [float(r["seconds"]) for r in csv.DictReader(fh) if r["status"] == "ok"]
    return Stats.of(seconds).asdict()
