"""The whole benchmark in one run: gaitjax against the per-frame NumPy baseline, Pinocchio's RNEA
and OpenSim's IK/ID tools, each measurement in its own subprocess so that its peak memory (RSS)
is its own and XLA's flags can differ; writes ``results.json`` and ``results.md``.

Stages (each a function returning a JSON-able dict):
- `stage_gaitjax`: the 33-body, 44-DOF humanoid (`gaitjax.testing.models.humanoid`) on a
  synthetic gait-like trial (`smooth_motion`, 100 Hz, 5 mm marker noise): consistency
  (`consistent_kinematics`: projection, velocities, accelerations), then inverse dynamics
  (`inverse_dynamics`, one 40 N push on the right hand), and the pipeline's mass-orthogonal
  velocities and accelerations (`mass_orthogonal_kinematics`, tree path); the NumPy per-frame
  implementation of
  the same consistency on an evenly spaced subset of the frames; Pinocchio's RNEA on the
  equivalent model and the exact motion (driver moments and base wrench only).
- `stage_opensim`: OpenSim's InverseKinematicsTool and InverseDynamicsTool on the bundled
  subject01 walking trial, given a Gait2354 ``.osim`` model.
- `stage_bundled_trial`: the bundled walking trial through `gaitjax.pipeline.analyze_trial`.
- `stage_startup`: what a user waits for — `gaitjax analyze --example walking` as a new process
  with an empty program cache (the first run after installing), as new processes with the cache
  it left (every later run), and repeated inside one process (the same-run baseline).

The timing stages run with ``GAITJAX_CACHE=off``, so that their first calls compile.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from importlib import metadata, resources
from pathlib import Path

import numpy as np

from .timing import CompileEvents, Stats, peak_rss_mb, repeat, timed

FLAG_SETS = {"default": "", "fusion-on": "--xla_cpu_use_fusion_emitters=true"}  # gaitjax's default turns them off
SUBJECT = ("gaitjax.examples", "data", "opensim_subject01")
OPENSIM_MASS, ASSUMED_HEIGHT = 72.6, 1.80  # kg (stated by the data set); m (assumed: not stated)
TARGETS = {
    "speedup": 10.0,
    "compile_s": 5.0,
    "peak_mb_10k": 2048.0,
    "consistency_us": 100.0,
    "mass_orthogonal_us": 100.0,
    "dynamics_us": 20.0,
    "first_run_s": 20.0,
    "second_run_s": 3.0,
}


# ------------------------------------------------------------------------------------- stages
def _synthetic_trial(frames: int):
    """The humanoid, its driver motion, times, noisy point trajectories and the hand load."""
    import jax

    from gaitjax.dynamics import Load, make_loads
    from gaitjax.testing.models import humanoid, smooth_motion

    tree = humanoid()
    topo = tree.topology
    theta = smooth_motion(tree, seed=1)
    t = np.arange(frames) / 100.0
    X = np.asarray(jax.jit(jax.vmap(lambda s: tree.pose(theta(s))))(t))
    X = X + 0.005 * np.random.default_rng(0).standard_normal(X.shape)
    points = {n: X[:, i] for i, n in enumerate(topo.slot_names)}
    rng = np.random.default_rng(1)
    force, moment = rng.normal(size=(frames, 3)) * 40.0, rng.normal(size=(frames, 3)) * 3.0
    hand = X[:, topo.slot("hand_r")]
    loads = make_loads(topo, {"push": Load("hand_r", force, hand, moment)})
    return tree, theta, t, points, loads, (force, hand, moment)


def _program(name: str) -> dict:
    """Size and XLA's flop estimate of the compiled chunk program of stage `name` (per frame:
    divided by the program's own chunk)."""
    from gaitjax.programs import FrameProgram

    program = FrameProgram.named(name)
    key, compiled = [(k, e) for k, e in program.executables.items() if hasattr(e, "cost_analysis")][-1]
    chunk = program.chunk_of(dict(key[-1]))
    cost = compiled.cost_analysis() or {}
    return {"hlo_chars": len(compiled.as_text()), "flops_per_frame": float(cost.get("flops", float("nan"))) / chunk}


def stage_gaitjax(frames: int, repeats: int, numpy_frames: int) -> dict:
    """gaitjax consistency + inverse dynamics, NumPy consistency and Pinocchio RNEA on `frames`."""
    from scipy.interpolate import CubicSpline

    events = CompileEvents()
    import gaitjax
    from gaitjax.testing.oracle import PinocchioTree, exact_kinematics, random_inertia

    from .numpy_kinematics import NumpyConsistency

    out = {"frames": frames, "xla_flags": os.environ.get("XLA_FLAGS", ""), "rss_after_import_mb": peak_rss_mb()}
    tree, theta, t, points, loads, (force, hand, moment) = _synthetic_trial(frames)
    topo = tree.topology
    model = gaitjax.calibrate(topo, points, t)
    inertia = random_inertia(topo, seed=1)

    def consistency():
        return gaitjax.consistent_kinematics(model, points, t)

    events.reset()
    sol, first = timed(consistency)
    steady = repeat(consistency, repeats)
    out["consistency"] = {
        "first_call_s": first,
        "compile_s": first - steady.median,
        "split_s": events.snapshot(),
        "run": steady.asdict(),
        "max_phi": float(np.max(sol.phi_max)),
        "max_iterations": int(np.max(sol.iterations)),
        "program": _program("consistent_kinematics"),
    }

    from gaitjax.dynamics import mass_orthogonal_kinematics

    measured = gaitjax.spline_kinematics(topo, points, t)

    def mass_orthogonal():
        return mass_orthogonal_kinematics(model, inertia, sol, measured)

    events.reset()
    _, first = timed(mass_orthogonal)
    steady = repeat(mass_orthogonal, repeats)
    out["mass_orthogonal"] = {
        "first_call_s": first,
        "compile_s": first - steady.median,
        "split_s": events.snapshot(),
        "run": steady.asdict(),
        "program": _program("mass_orthogonal_kinematics"),
    }

    def dynamics(kin=sol, m=model):
        return gaitjax.inverse_dynamics(m, inertia, kin, loads)

    events.reset()
    _, first = timed(dynamics)
    steady = repeat(dynamics, repeats)
    out["dynamics"] = {
        "first_call_s": first,
        "compile_s": first - steady.median,
        "split_s": events.snapshot(),
        "run": steady.asdict(),
        "program": _program("inverse_dynamics"),
    }
    out["peak_rss_mb"] = peak_rss_mb()

    n = min(numpy_frames, frames)
    if n:
        ref = NumpyConsistency(model, CubicSpline(t, np.asarray(sol.motion(t))))
        q_meas = np.stack([points[s] for s in topo.slot_names], 1).reshape(frames, -1)
        picks = np.linspace(0, frames - 1, n).astype(int)
        per_frame, worst = [], np.zeros(3)
        for k in picks:
            res, seconds = timed(lambda k=k: ref.project(q_meas[k], t[k]))
            per_frame.append(seconds)
            ours = (sol.q[k], sol.qd[k], sol.qdd[k])
            worst = np.maximum(
                worst,
                [
                    np.max(np.abs(a - np.asarray(b))) / np.max(np.abs(np.asarray(b)))
                    for a, b in zip(res, ours, strict=True)
                ],
            )
        out["numpy"] = {
            "frames_timed": n,
            "mean_per_frame_s": float(np.mean(per_frame)),
            "per_frame": Stats(
                float(np.median(per_frame)), float(np.min(per_frame)), float(np.max(per_frame)), n
            ).asdict(),
            "extrapolated_trial_s": float(np.mean(per_frame)) * frames,
            "max_rel_diff": dict(zip(("q", "qd", "qdd"), map(float, worst), strict=True)),
        }

    pt = PinocchioTree(tree, inertia)
    q, v, a, Q = pt.state(theta, t)
    leaf = [b.name for b in topo.bodies].index("hand_r")
    fext = [pt.external(q[i], leaf, force[i], hand[i], moment[i]) for i in range(frames)]
    taus = []

    def rnea_all():
        taus[:] = [pt.rnea(q[i], v[i], a[i], fext[i]) for i in range(frames)]

    steady = repeat(rnea_all, repeats)
    exact = dynamics(exact_kinematics(tree, theta, t), tree.model)
    angle = np.array([d.kind == "angle" for d in topo.drivers])
    theirs = np.stack([pt.driver_moments(tau, Q[i])[0] for i, tau in enumerate(taus)])
    ours = np.asarray(exact.moment)[:, angle]
    out["pinocchio"] = {
        "run": steady.asdict(),
        "max_rel_diff_driver_moments": float(np.abs(ours - theirs).max() / np.abs(theirs).max()),
    }
    return out


def stage_opensim(osim: str | None) -> dict:
    """OpenSim's IK then ID tools on the bundled subject01 walk (needs a Gait2354 ``.osim``)."""
    try:
        import opensim
    except ImportError:
        return {"status": "not run: opensim is not installed (pip install opensim)"}
    info = {"version": opensim.__version__}
    if osim is None:
        return info | {
            "status": (
                "not run: no Gait2354 .osim model available: the opensim wheel ships none and the bundled "
                "trial has markers, forces and the marker set only; pass --osim PATH (e.g. the "
                "subject01_simbody.osim of the OpenSim Gait2354_Simbody example)"
            )
        }
    work = Path(tempfile.mkdtemp(prefix="gaitjax-opensim-"))
    with resources.as_file(resources.files(SUBJECT[0]).joinpath(*SUBJECT[1:])) as data:
        for name in (
            "subject01_walk1.trc",
            "subject01_walk1_grf.mot",
            "subject01_walk1_grf.xml",
            "gait2354_Scale_MarkerSet.xml",
        ):
            shutil.copy(Path(data) / name, work / name)
    model = opensim.Model(str(osim))
    if model.getMarkerSet().getSize() == 0:  # a scaled model carries its own placed markers
        model.updateMarkerSet(opensim.MarkerSet(str(work / "gait2354_Scale_MarkerSet.xml")))
    model.initSystem()
    markers = opensim.TimeSeriesTableVec3(str(work / "subject01_walk1.trc"))
    times = markers.getIndependentColumn()
    t0, t1, frames = times[0], times[-1], len(times)

    ik = opensim.InverseKinematicsTool()
    ik.setModel(model)
    ik.setMarkerDataFileName(str(work / "subject01_walk1.trc"))
    ik.setStartTime(t0)
    ik.setEndTime(t1)
    ik.setResultsDir(str(work))
    ik.setOutputMotionFileName(str(work / "ik.mot"))
    _, ik_s = timed(ik.run)

    idt = opensim.InverseDynamicsTool()
    idt.setModel(model)
    idt.setCoordinatesFileName(str(work / "ik.mot"))
    idt.setExternalLoadsFileName(str(work / "subject01_walk1_grf.xml"))
    idt.setLowpassCutoffFrequency(6.0)
    excluded = opensim.ArrayStr()
    excluded.append("Muscles")
    idt.setExcludedForces(excluded)
    idt.setStartTime(t0)
    idt.setEndTime(t1)
    idt.setResultsDir(str(work))
    idt.setOutputGenForceFileName("id.sto")
    _, id_s = timed(idt.run)
    shutil.rmtree(work, ignore_errors=True)
    return info | {
        "status": "ok",
        "model": str(osim),
        "frames": frames,
        "ik_s": ik_s,
        "id_s": id_s,
        "peak_rss_mb": peak_rss_mb(),
    }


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


def stage_cohort(trials: int = 24) -> dict:
    """A cohort of `trials` copies of the bundled walking trial (151 frames; each with its own
    2 mm of extra marker noise), every table and plot written: one `gaitjax analyze` process per
    trial, against `gaitjax batch` in one process and on local Dask clusters of 1 and 2 workers.
    The program cache is warm for all of them (the cohort of a lab that has run gaitjax before);
    a batch's wall time includes starting its workers."""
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
        for k in range(trials):
            noisy = walk.positions + 0.002 * rng.standard_normal(walk.positions.shape)
            write_csv(root / f"walk{k:02d}.csv", dataclasses.replace(walk, positions=noisy).to_table())
            lines.append(
                f'[subjects.S01.trials.walk{k:02d}]\nmarkers = "walk{k:02d}.csv"\nforces = "subject01_walk1_grf.mot"\n'
            )
        (root / "cohort.toml").write_text("\n".join(lines))
        sizes = sorted({max(1, trials // 4), max(1, trials // 2), trials})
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
            str(root / f"walk{k:02d}.csv"),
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
        ):
            runs[label] = process(
                "batch", str(root / "cohort.toml"), "--out", str(root / label), "--no-progress", *extra
            )
        growing = {}
        for n in sizes:
            label = f"growing_{n}"
            wall = process(
                "batch", str(root / f"cohort{n}.toml"), "--out", str(root / label), "--no-progress", "--workers", "2"
            )
            growing[n] = {"wall_s": wall, "per_trial_s": wall / n, "in_worker_s": _trial_seconds(root / label)}
        rows = (root / "batch_s" / "cohort" / "summary.csv").read_text().splitlines()[1:]
        in_worker = _trial_seconds(root / "batch_2_workers_s")
    return {
        "trials": trials,
        "ok": sum(",ok," in r for r in rows),
        "per_process_s": Stats.of(sequential).asdict(),
        **runs,
        "trials_per_minute": {k.removesuffix("_s"): 60 * trials / v for k, v in runs.items()},
        "in_worker_s": in_worker,
        "growing_2_workers": growing,
    }


def _trial_seconds(out: Path) -> dict:
    """Median seconds of a trial inside its worker (reading, analysis, tables and plots), from
    the cohort's ``summary.csv``."""
    import csv

    with open(out / "cohort" / "summary.csv", newline="") as fh:
        seconds = [float(r["seconds"]) for r in csv.DictReader(fh) if r["status"] == "ok"]
    return Stats.of(seconds).asdict()


def stage_frame_profile(frames: int = 1024, repeats: int = 5) -> dict:
    """Where a frame of the consistency program goes: each piece of `solve_frame` compiled on
    its own and run like the program (vmapped, chunks of `CHUNK` frames) on the synthetic
    trial's consistent poses, and the Newton iterations the trial's frames took."""
    import jax

    import gaitjax
    from gaitjax.kinematics import driver_conditioning, driver_histories, gamma, local_jacobian, nu, phi
    from gaitjax.kinematics.solve import linear_solver
    from gaitjax.programs import CHUNK

    tree, _, t, points, _, _ = _synthetic_trial(frames)
    model = gaitjax.calibrate(tree.topology, points, t)
    sol = gaitjax.consistent_kinematics(model, points, t)
    theta = driver_histories(model, np.asarray(sol.q))
    rate = np.gradient(theta, t, axis=0)
    args = (np.asarray(sol.q), np.asarray(sol.qd), theta, rate, np.asarray(t))

    def motion(th, thd, s0):  # the program's Taylor polynomial of the drivers' spline
        return lambda s: th + (s - s0) * thd

    def factorization(q, th, thd, s0):
        return linear_solver(model, motion(th, thd, s0), "tree")[0](q, s0)

    pieces = {
        "Φ": lambda q, qd, th, thd, s0: phi(model, motion(th, thd, s0), q, s0),
        "Φ and its nonzero gradients (local_jacobian)": lambda q, qd, th, thd, s0: local_jacobian(
            model, motion(th, thd, s0), q, s0
        ),
        "factorization: gradients + block inverses": lambda q, qd, th, thd, s0: factorization(q, th, thd, s0)[1],
        "ν": lambda q, qd, th, thd, s0: nu(model, motion(th, thd, s0), q, s0),
        "γ": lambda q, qd, th, thd, s0: gamma(model, motion(th, thd, s0), q, qd, s0),
        "driver conditioning": lambda q, qd, th, thd, s0: driver_conditioning(model, q),
    }

    def per_frame(fn, inputs) -> float:
        run = jax.jit(jax.vmap(fn))
        chunks = [tuple(a[i : i + CHUNK] for a in inputs) for i in range(0, frames - CHUNK + 1, CHUNK)]
        jax.block_until_ready(run(*chunks[0]))
        return repeat(lambda: [jax.block_until_ready(run(*c)) for c in chunks], repeats).median / (len(chunks) * CHUNK)

    out = {name: per_frame(fn, args) for name, fn in pieces.items()}
    factors = jax.jit(jax.vmap(lambda q, th, thd, s0: factorization(q, th, thd, s0)[1]))
    solve = linear_solver(model, motion(theta[0], rate[0], t[0]), "tree")[1]
    fac = factors(args[0][:CHUNK], theta[:CHUNK], rate[:CHUNK], args[4][:CHUNK])
    run = jax.jit(jax.vmap(solve))
    jax.block_until_ready(run(fac, args[1][:CHUNK]))
    calls = repeat(lambda: [jax.block_until_ready(run(fac, args[1][:CHUNK])) for _ in range(frames // CHUNK)], repeats)
    out["forward substitution (one right-hand side)"] = calls.median / frames
    iterations = np.asarray(sol.iterations)
    return {
        "frames": frames,
        "chunk": CHUNK,
        "us_per_frame": {k: v * 1e6 for k, v in out.items()},
        "iterations": {str(k): int(n) for k, n in zip(*np.unique(iterations, return_counts=True), strict=True)},
        "mean_iterations": float(iterations.mean()),
    }


STAGES = {
    "gaitjax": stage_gaitjax,
    "opensim": stage_opensim,
    "bundled-trial": stage_bundled_trial,
    "startup": stage_startup,
    "cohort": stage_cohort,
    "frame-profile": stage_frame_profile,
}


# ------------------------------------------------------------------------------ orchestration
def run_child(stage: str, flags: str = "", timeout: float = 600.0, **kwargs) -> dict:
    """Run one stage in a fresh interpreter (its own XLA flags and peak RSS); failures are
    reported as the row's status, not raised."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "out.json"
        cmd = [
            sys.executable,
            "-m",
            "benchmarks",
            "--child",
            stage,
            "--child-out",
            str(path),
            "--child-args",
            json.dumps(kwargs),
        ]
        root = str(Path(__file__).resolve().parent.parent)
        env = dict(
            os.environ,
            XLA_FLAGS=flags,
            OPENBLAS_NUM_THREADS="1",
            GAITJAX_CACHE="off",
            PYTHONPATH=os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))),
        )
        try:  # cwd: files that tools leave behind (OpenSim's opensim.log) go with the temporary folder
            proc = subprocess.run(cmd, env=env, cwd=tmp, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"status": f"failed: timed out after {timeout:.0f} s"}
        if proc.returncode or not path.exists():
            tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            return {"status": f"failed (exit {proc.returncode}): {tail}"}
        result = json.loads(path.read_text())
    return {"status": "ok"} | result


def child_main(stage: str, out: str, kwargs: str) -> None:
    """Entry point of a child process: run `stage` and write its dict as JSON to `out`."""
    Path(out).write_text(json.dumps(STAGES[stage](**json.loads(kwargs)), indent=1))


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def machine() -> dict:
    """CPU model, cores, memory and the versions that matter."""
    cpu = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        ),
        platform.processor(),
    )
    mem = next(
        (
            int(line.split()[1]) // 1024
            for line in Path("/proc/meminfo").read_text().splitlines()
            if line.startswith("MemTotal")
        ),
        None,
    )
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_mb": mem,
        "python": platform.python_version(),
        **{k: _version(k) for k in ("jax", "jaxlib", "numpy", "scipy", "pin", "opensim", "gaitjax")},
    }


def targets(runs: list[dict], startup: dict) -> dict:
    """Issue 13's targets, per XLA flag set: per-frame times at 1,000 and 10,000 frames, the
    cold compile of the three stages, and the user's first and later runs (gaitjax's flags)."""
    out = {}
    for label in FLAG_SETS:
        row = {}
        for r in (r for r in runs if r.get("status") == "ok" and r["flags"] == label):
            n = r["frames"]
            for stage, key in (
                ("consistency", "consistency_us"),
                ("mass_orthogonal", "mass_orthogonal_us"),
                ("dynamics", "dynamics_us"),
            ):
                us = r[stage]["run"]["median"] / n * 1e6
                row[f"{key}_{n}"] = {"value": us, "met": us <= TARGETS[key]}
            if n == 1000:
                compile_s = sum(r[k]["compile_s"] for k in ("consistency", "mass_orthogonal", "dynamics"))
                row["compile_s"] = {"value": compile_s, "met": compile_s <= TARGETS["compile_s"]}
                if "numpy" in r:
                    speedup = r["numpy"]["extrapolated_trial_s"] / r["consistency"]["run"]["median"]
                    row["speedup_vs_numpy_1000"] = {"value": speedup, "met": speedup >= TARGETS["speedup"]}
            if n == 10000:
                row["peak_mb_10000"] = {"value": r["peak_rss_mb"], "met": r["peak_rss_mb"] <= TARGETS["peak_mb_10k"]}
        out[label] = row
    if startup.get("status") == "ok":
        first, second = startup["first_run_s"], startup["second_run"]["median"]
        out["default"] |= {
            "first_run_s": {"value": first, "met": first <= TARGETS["first_run_s"]},
            "second_run_s": {"value": second, "met": second <= TARGETS["second_run_s"]},
        }
    return out


def plan(quick: bool, frames: list[int], numpy_frames: int, repeats: int) -> list[tuple[str, str, dict]]:
    """``(label, XLA flags, stage kwargs)`` of every gaitjax child to run."""
    labels = ["default"] if quick else list(FLAG_SETS)
    return [
        (
            label,
            FLAG_SETS[label],
            {"frames": n, "repeats": repeats if n <= 1000 else min(repeats, 3), "numpy_frames": numpy_frames},
        )
        for n in frames
        for label in labels
    ]


def run(
    quick: bool, frames: list[int], numpy_frames: int, repeats: int, osim: str | None, out: Path, say=print
) -> dict:
    """Every stage, each in a child process; writes ``results.json`` and ``results.md`` to `out`."""
    started = datetime.datetime.now(datetime.timezone.utc)
    results = {
        "date": started.strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine(),
        "quick": quick,
        "load_average_start": os.getloadavg(),
        "runs": [],
    }
    for label, flags, kwargs in plan(quick, frames, numpy_frames, repeats):
        say(f"gaitjax, {kwargs['frames']} frames, XLA flags {label} ...")
        results["runs"].append(run_child("gaitjax", flags, **kwargs) | {"flags": label, "frames": kwargs["frames"]})
        say("  " + _run_line(results["runs"][-1]))
    say("OpenSim IK + ID ...")
    results["opensim"] = run_child("opensim", osim=osim)
    say(f"  {results['opensim']['status']}")
    say("gaitjax analyze --example walking: first run, later runs, repeats in one process ...")
    results["startup"] = run_child("startup", timeout=1800)
    say("  " + _startup_line(results["startup"]))
    say("a cohort of 24 walking trials: analyze processes, batch, batch on 1 and 2 Dask workers ...")
    results["cohort"] = run_child("cohort", timeout=3600)
    say(f"  {results['cohort']['status']}")
    say("where a consistency frame goes ...")
    results["frame_profile"] = run_child("frame-profile")
    say(f"  {results['frame_profile']['status']}")
    say("bundled trial through the whole-body pipeline ...")
    results["bundled_trial"] = run_child("bundled-trial")
    say(f"  {results['bundled_trial']['status']}")
    results["targets"] = targets(results["runs"], results["startup"])
    results["load_average_end"] = os.getloadavg()
    results["wall_s"] = (datetime.datetime.now(datetime.timezone.utc) - started).total_seconds()
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "results.md").write_text(markdown(results))
    say(f"wrote {out / 'results.json'} and {out / 'results.md'}")
    return results


# ------------------------------------------------------------------------------------ report
def _us(stats: dict, n: int) -> str:
    """``median (min–max)`` µs per frame."""
    return f"{stats['median'] / n * 1e6:,.1f} ({stats['min'] / n * 1e6:,.1f}–{stats['max'] / n * 1e6:,.1f})"


def _run_line(r: dict) -> str:
    if r.get("status") != "ok":
        return r.get("status", "?")
    n = r["frames"]
    return (
        f"consistency {_us(r['consistency']['run'], n)} µs/frame, compile {r['consistency']['compile_s']:.1f} s; "
        f"mass-orthogonal {_us(r['mass_orthogonal']['run'], n)} µs/frame; "
        f"ID {_us(r['dynamics']['run'], n)} µs/frame, compile {r['dynamics']['compile_s']:.1f} s; "
        f"peak {r['peak_rss_mb']:.0f} MB"
    )


def _startup_line(s: dict) -> str:
    if s.get("status") != "ok":
        return s.get("status", "?")
    return (
        f"first run {s['first_run_s']:.1f} s; later runs {s['second_run']['median']:.2f} s "
        f"({s['second_run']['min']:.2f}–{s['second_run']['max']:.2f}); in one process "
        f"{s['in_process']['median']:.2f} s; peak {s['peak_rss_mb']:,.0f} MB"
    )


def _frame_profile_lines(fp: dict, runs: list[dict]) -> list[str]:
    """The "Inside a consistency frame" section: the pieces, and the frame they add up to."""
    lines = ["", "## Inside a consistency frame", ""]
    if fp.get("status") != "ok":
        return lines + [f"{fp['status']}."]
    us, n = fp["us_per_frame"], fp["mean_iterations"]
    factor, sub = us["factorization: gradients + block inverses"], us["forward substitution (one right-hand side)"]
    counts = {
        "factorization: gradients + block inverses": n + 1,
        "forward substitution (one right-hand side)": n + 2,
        "Φ": 2,
    }
    total = sum(v * counts.get(k, 1) for k, v in us.items() if k != "Φ and its nonzero gradients (local_jacobian)")
    measured = [r["consistency"]["run"]["median"] / r["frames"] * 1e6 for r in runs if r["flags"] == "default"]
    histogram = ", ".join(f"{k}: {v}" for k, v in fp["iterations"].items())
    lines += [
        f"Each piece of `solve_frame` compiled on its own and run as the program runs it (vmapped, chunks of "
        f"{fp['chunk']} frames; {fp['frames']:,} frames of the synthetic trial, default flags). The trial's "
        f"frames took {n:.2f} Newton iterations on average ({histogram} "
        "frames); a frame factors ``Φ_q`` once per iteration and once more at the solution (the "
        "check that stops the loop, and the factorization ``q̇`` and ``q̈`` use), and runs one "
        "substitution per iteration and two more:",
        "",
        "| piece | µs/frame | times per frame | µs/frame in all |",
        "|---|---:|---:|---:|",
    ]
    for k, v in us.items():
        if k == "Φ and its nonzero gradients (local_jacobian)":
            lines.append(f"| {k} (part of the factorization) | {v:.1f} | | |")
        else:
            c = counts.get(k, 1)
            lines.append(f"| {k} | {v:.1f} | {c:.2f} | {v * c:.0f} |")
    lines += [
        f"| **sum** | | | **{total:.0f}** |",
        "",
        f"The sum against the whole program's {', '.join(f'{m:.0f}' for m in measured)} µs/frame (table above): "
        f"the factorizations are {factor * (n + 1) / total:.0%} of it, the substitutions "
        f"{sub * (n + 2) / total:.0%}.",
    ]
    return lines


def markdown(res: dict) -> str:
    """`results.md`: machine, the timing table, ratios, targets, the profile, OpenSim and the
    bundled trial."""
    m = res["machine"]
    la = lambda x: " ".join(f"{v:.1f}" for v in x)  # noqa: E731
    lines = [
        "# gaitjax benchmark results",
        "",
        f"Generated by `python -m benchmarks{' --quick' if res['quick'] else ''}` on {res['date']}; "
        f"whole run {res['wall_s']:.0f} s.",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, {m['memory_mb']} MB; Python {m['python']}, jax {m['jax']} "
        f"(jaxlib {m['jaxlib']}), numpy {m['numpy']}, pin {m['pin']}, opensim {m['opensim']}. "
        f"`OPENBLAS_NUM_THREADS=1`. Load average (1, 5, 15 min) at start {la(res['load_average_start'])}, "
        f"at end {la(res['load_average_end'])}: the machine is shared, so read medians and the min–max spread.",
        "",
        "Model: the 33-body, 44-DOF humanoid of `gaitjax.testing.models` (26 revolute + 6 universal joints, "
        "free base; 138 natural coordinates), synthetic gait-like motion at 100 Hz with 5 mm noise. "
        "Consistency = Newton–Raphson projection + velocities + accelerations (`consistent_kinematics`); "
        "ID = `inverse_dynamics` (multipliers, driver moments, every reaction, base residual; tree path). "
        "Times are µs per frame, median (min–max) of whole-trial calls after compilation. Compile = first "
        "call − median steady call. Peak = the process's peak RSS (each row is its own process).",
        "",
        "| frames | XLA flags | consistency µs/frame | compile s | mass-orthogonal q̇, q̈ µs/frame | compile s "
        "| ID µs/frame | compile s | NumPy µs/frame† | NumPy ÷ gaitjax | Pinocchio RNEA µs/frame | gaitjax ID ÷ RNEA "
        "| peak RSS MB |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in res["runs"]:
        if r.get("status") != "ok":
            lines.append(f"| {r['frames']} | {r['flags']} | {r['status']} |||||||||||")
            continue
        n, c, d, p = r["frames"], r["consistency"], r["dynamics"], r["pinocchio"]
        npy = r.get("numpy")
        np_cell = f"{npy['per_frame']['median'] * 1e6:,.0f} (mean {npy['mean_per_frame_s'] * 1e6:,.0f})" if npy else "–"
        ratio = f"{npy['extrapolated_trial_s'] / c['run']['median']:.1f}×" if npy else "–"
        lines.append(
            f"| {n:,} | {r['flags']} | {_us(c['run'], n)} | {c['compile_s']:.1f} | "
            f"{_us(r['mass_orthogonal']['run'], n)} | {r['mass_orthogonal']['compile_s']:.1f} | {_us(d['run'], n)} | "
            f"{d['compile_s']:.1f} | {np_cell} | {ratio} | {_us(p['run'], n)} | "
            f"{d['run']['median'] / p['run']['median']:.1f}× | {r['peak_rss_mb']:,.0f} |"
        )
    ok = [r for r in res["runs"] if r.get("status") == "ok"]
    if ok:
        npy = next((r["numpy"] for r in ok if "numpy" in r), None)
        lines += (
            [
                "",
                f"† NumPy: `benchmarks/numpy_kinematics.py`, the same algorithm a frame at a time, timed on "
                f"{npy['frames_timed'] if npy else 0} evenly spaced frames of each trial and extrapolated per frame "
                "(median and mean per frame; the ratio uses the mean × frames against gaitjax's median trial time). "
                "It agrees with gaitjax (max|Δ| ÷ max|gaitjax| per frame) to "
                + ", ".join(
                    f"{k} {max(r['numpy']['max_rel_diff'][k] for r in ok if 'numpy' in r):.0e}"
                    for k in ("q", "qd", "qdd")
                )
                + " (q̈: its γ is a central second difference, inexact where it straddles a spline knot). "
                "Pinocchio: `pin.rnea` in a Python loop over the frames of the exact motion, external wrench on the "
                "hand prepared beforehand; it returns driver moments and the base wrench, not the intersegmental "
                "reactions gaitjax also reports. gaitjax's driver moments on the same exact motion agree with it to "
                f"{max(r['pinocchio']['max_rel_diff_driver_moments'] for r in ok):.1e} (relative, max over frames).",
                "",
            ]
            if npy
            else [""]
        )
    lines += ["## Targets (issue 13)", "", "| target | XLA flags | value | met? |", "|---|---|---:|---|"]
    names = {
        "speedup_vs_numpy_1000": ("≥ 10× faster than NumPy per frame, 1,000 frames", "{:.1f}×"),
        "compile_s": ("compile of the three stages ≤ 5 s cold", "{:.1f} s"),
        "peak_mb_10000": ("10,000 frames within 2 GB peak RSS", "{:,.0f} MB"),
        "first_run_s": ("walking example, first run after install ≤ 20 s", "{:.1f} s"),
        "second_run_s": ("walking example, later runs (new process) ≤ 3 s", "{:.2f} s"),
    }
    for n in (1000, 10000):
        names |= {
            f"consistency_us_{n}": (f"consistency ≤ 100 µs/frame, {n:,} frames", "{:.0f} µs"),
            f"mass_orthogonal_us_{n}": (f"mass-orthogonal ≤ 100 µs/frame, {n:,} frames", "{:.0f} µs"),
            f"dynamics_us_{n}": (f"inverse dynamics ≤ 20 µs/frame, {n:,} frames", "{:.0f} µs"),
        }
    for label, row in res["targets"].items():
        for key, value in row.items():
            text, fmt = names[key]
            lines.append(f"| {text} | {label} | {fmt.format(value['value'])} | {'met' if value['met'] else 'MISSED'} |")
    st = res["startup"]
    lines += ["", "## What a user waits for", ""]
    if st.get("status") == "ok":
        stages = ", ".join(f"{k} {v:.2f}" for k, v in st["stages_s_last_in_process"].items())
        lines += [
            "`gaitjax analyze --example walking` (151 frames, the four kinematic variants, every table and plot), "
            "wall clock of the whole process:",
            "",
            "| run | seconds |",
            "|---|---:|",
            f"| first, new process, empty program cache (as after installing) | {st['first_run_s']:.1f} |",
            f"| later, new process, programs loaded from the cache (median of {st['second_run']['repeats']}) | "
            f"{st['second_run']['median']:.2f} ({st['second_run']['min']:.2f}–{st['second_run']['max']:.2f}) |",
            f"| repeated inside one process (the same-run baseline; median of {st['in_process']['repeats']}) | "
            f"{st['in_process']['median']:.2f} ({st['in_process']['min']:.2f}–{st['in_process']['max']:.2f}) |",
            "",
            f"A later run costs {st['second_run']['median'] / st['in_process']['median']:.1f}× the in-process "
            f"repeat: Python and JAX imports and loading the programs. Stages of the last in-process run "
            f"(s): {stages}. Peak RSS of these processes: {st['peak_rss_mb']:,.0f} MB.",
        ]
    else:
        lines.append(f"{st['status']}.")
    lines += [
        "",
        "## Where the time goes",
        "",
        "First-call time split by JAX's monitoring events (trace → lower to StableHLO → XLA compile), "
        "and the size of the optimized XLA program of one chunk of frames (characters of HLO text; XLA's flop "
        "estimate per frame). Every trial length runs the same chunk program.",
        "",
        "| frames | XLA flags | stage | trace s | lower s | XLA compile s | steady run s | HLO chars | kFLOP/frame |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in ok:
        for stage in ("consistency", "mass_orthogonal", "dynamics"):
            s = r[stage]
            lines.append(
                f"| {r['frames']:,} | {r['flags']} | {stage} | {s['split_s']['trace']:.2f} | "
                f"{s['split_s']['lower']:.2f} | {s['split_s']['xla_compile']:.2f} | "
                f"{s['run']['median']:.3f} | {s['program']['hlo_chars']:,} | "
                f"{s['program']['flops_per_frame'] / 1e3:.0f} |"
            )
    lines += _frame_profile_lines(res.get("frame_profile", {"status": "not run"}), ok)
    co = res.get("cohort", {"status": "not run"})
    lines += ["", "## A cohort", ""]
    if co.get("status") == "ok":
        per = co["trials_per_minute"]
        lines += [
            f"{co['trials']} copies of the walking trial (151 frames, each with its own noise; {co['ok']} analysed "
            "by batch), every table and plot written, program cache warm:",
            "",
            "| how | wall s | trials per minute | ÷ processes |",
            "|---|---:|---:|---:|",
            f"| one `gaitjax analyze` process per trial (median {co['per_process_s']['median']:.2f} s each) | "
            f"{co['sequential_processes_s']:.1f} | {per['sequential_processes']:.0f} | 1.0× |",
            *(
                f"| {how} | {co[key + '_s']:.1f} | {per[key]:.0f} | {per[key] / per['sequential_processes']:.1f}× |"
                for how, key in (
                    ("`gaitjax batch`, one process", "batch"),
                    ("`gaitjax batch --workers 1`", "batch_1_worker"),
                    ("`gaitjax batch --workers 2`", "batch_2_workers"),
                )
            ),
            "",
            f"Inside a worker a trial takes {co['in_worker_s']['median']:.2f} s (median; reading, analysis, "
            "tables and plots); the rest of a batch's wall time is starting the cluster and its workers "
            "(importing JAX, loading the programs) and the cohort's own tables and plots. The cost per trial "
            "as the cohort grows (`--workers 2`, the first n trials):",
            "",
            "| trials | wall s | s per trial | trials per minute | s per trial inside a worker |",
            "|---:|---:|---:|---:|---:|",
            *(
                f"| {n} | {g['wall_s']:.1f} | {g['per_trial_s']:.2f} | {60 / g['per_trial_s']:.0f} | "
                f"{g['in_worker_s']['median']:.2f} |"
                for n, g in co["growing_2_workers"].items()
            ),
        ]
    else:
        lines.append(f"{co['status']}.")
    o = res["opensim"]
    lines += ["", "## OpenSim", ""]
    if o.get("status") == "ok":
        lines.append(
            f"OpenSim {o['version']}, model `{Path(o['model']).name}`, bundled subject01 walk "
            f"({o['frames']} frames): InverseKinematicsTool {o['ik_s']:.2f} s "
            f"({o['ik_s'] / o['frames'] * 1e3:.1f} ms/frame), InverseDynamicsTool {o['id_s']:.2f} s "
            f"({o['id_s'] / o['frames'] * 1e3:.1f} ms/frame); "
            f"peak RSS {o['peak_rss_mb']:,.0f} MB."
        )
    else:
        lines.append(f"OpenSim {o.get('version', '')}: {o['status']}.")
    b = res["bundled_trial"]
    lines += ["", "## Bundled trial through the whole-body pipeline", ""]
    if b.get("status") == "ok":
        stages = ", ".join(f"{k} {v:.2f} s" for k, v in b["stages_s"].items())
        lines.append(
            f"`gaitjax.pipeline.analyze_trial` on the OpenSim subject01 walk ({b['frames']} frames, "
            f"height {b['height_m_assumed']} m assumed): {b['total_s']:.1f} s including compilation "
            f"({stages}); peak RSS {b['peak_rss_mb']:,.0f} MB."
        )
    else:
        lines.append(f"{b['status']}.")
    return "\n".join(lines) + "\n"
