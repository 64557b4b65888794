"""The whole benchmark in one run (`python -m benchmarks`): every stage in its own subprocess, so
that its peak memory (RSS) is its own and XLA's flags can differ; writes ``results.json`` and
``results.md`` (`benchmarks.report`).

Stages, one module each (each stage a function returning a JSON-able dict):
- `benchmarks.per_frame`: consistency, mass-orthogonal q̇/q̈ and inverse dynamics per frame on
  the 33-body humanoid, against NumPy and Pinocchio's RNEA;
- `benchmarks.frame_profile`: where a consistency frame goes;
- `benchmarks.user_run`: `gaitjax analyze --example walking` as a user runs it (first run,
  later runs, repeats in one process), and the bundled trial stage by stage;
- `benchmarks.cohort`: 24 walking trials by processes, `gaitjax batch` and Dask workers, and
  OpenSim's IK and ID a process per trial, one and two at a time;
- `benchmarks.peer`: OpenSim's IK and ID tools on the same trial.
`benchmarks.fitting` and `benchmarks.dynamics` run on their own.

The timing stages run with ``GAITJAX_CACHE=off``, so that their first calls compile.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path

from . import cohort, frame_profile, peer, per_frame, user_run
from .report import markdown, run_line, startup_line

FLAG_SETS = {"default": "", "fusion-on": "--xla_cpu_use_fusion_emitters=true"}  # gaitjax's default turns them off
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


STAGES = {
    "gaitjax": per_frame.stage_gaitjax,
    "opensim": peer.stage_opensim,
    "bundled-trial": user_run.stage_bundled_trial,
    "startup": user_run.stage_startup,
    "cohort": cohort.stage_cohort,
    "frame-profile": frame_profile.stage_frame_profile,
}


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
    """The `TARGETS`, per XLA flag set: per-frame times at 1,000 and 10,000 frames, the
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
        say("  " + run_line(results["runs"][-1]))
    say("OpenSim IK + ID ...")
    results["opensim"] = run_child("opensim", osim=osim)
    say(f"  {results['opensim']['status']}")
    say("gaitjax analyze --example walking: first run, later runs, repeats in one process ...")
    results["startup"] = run_child("startup", timeout=1800)
    say("  " + startup_line(results["startup"]))
    say("a cohort of 24 walking trials: analyze processes, batch, batch on 1 and 2 Dask workers, OpenSim ...")
    results["cohort"] = run_child("cohort", timeout=3600, osim=osim)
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
    previous = out / "results.md"
    previous = previous.read_text(encoding="utf-8") if previous.exists() else ""
    (out / "results.md").write_text(markdown(results, previous))
    say(f"wrote {out / 'results.json'} and {out / 'results.md'}")
    return results
