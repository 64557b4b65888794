"""Benchmark: gaitjax's dynamics pass against OpenSim's residual reduction (RRA) on the walking
example, on RRA's window (0.75–1.25 s) and on gaitjax's measured frames.

``python -m benchmarks.fitting_rra --anchors DIR [--steps N] [--repeat 3] [--out FILE]``

`DIR` holds OpenSim's Gait2354 pipeline files (the scaled model, ``subject01_Setup_RRA.xml``
with its actuators, tasks and control constraints, the trial's ``.trc``, ``_grf.mot``,
``_grf.xml`` and IK ``_ik.mot``); it is copied to a temporary folder (OpenSim writes beside
its setup) and RRA runs there in a child process with OpenSim's Python package. RRA's
figures: the residual actuators ``FX … MZ`` of ``*_Actuation_force.sto`` (N, N·m; OpenSim's
axes: x forward, y up, z right), the joint angles' RMS change from IK (``*_Kinematics_q.sto``
against the IK file), and its joint actuators' RMS difference from OpenSim's inverse dynamics
on the IK motion (``subject01_Setup_InverseDynamics.xml``) over the window: how far residual
reduction moves each joint moment. gaitjax's: `fit_subject` with ``free=("mass", "com", "driver_spline")``
(the first fit compiles; the median of the later ones is the warm time), at the default
weights and with `ACCELERATION`; base residuals of
the ``fitted`` variant (lab axes: x forward, y up, z right), and its moments' RMS change from
the ``consistent`` variant over the window, by OpenSim's coordinate names (`COORDINATES`).
BLAS single-threaded.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from .suite import machine  # noqa: E402

WINDOW = (0.75, 1.25)
#: The pass is also run with its corrections' accelerations weighed (`fit_subject`'s `acceleration`).
ACCELERATION = 1000.0

_RRA = """
import json, sys, time
import opensim as osim
t0 = time.perf_counter()
osim.RRATool(sys.argv[1]).run()
wall = time.perf_counter() - t0
osim.InverseDynamicsTool(sys.argv[2]).run()
print(json.dumps({"wall_s": wall}))
"""

#: gaitjax's driver of each OpenSim Gait2354 coordinate whose joint moment both report.
COORDINATES = {
    f"{joint}_{side}": ours.replace("#", side)
    for side in "rl"
    for joint, ours in (
        ("hip_flexion", "hip_#_flexion"),
        ("hip_adduction", "hip_#_adduction"),
        ("hip_rotation", "hip_#_rotation"),
        ("knee_angle", "knee_#_flexion"),
        ("ankle_angle", "ankle_#_dorsiflexion"),
    )
} | {"lumbar_extension": "lumbar_flexion", "lumbar_bending": "lumbar_bending", "lumbar_rotation": "lumbar_rotation"}


def read_sto(path: Path) -> tuple[list[str], np.ndarray]:
    """Column names and rows of an OpenSim storage file (header up to ``endheader``)."""
    lines = path.read_text().splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    names = lines[end + 1].split("\t")
    rows = np.array([[float(x) for x in line.split()] for line in lines[end + 2 :] if line.strip()])
    return [n.strip() for n in names], rows


def run_rra(anchors: Path) -> dict:
    """RRA in a copy of `anchors`: wall time, residual peaks and RMS, joint-angle changes."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "rra"
        shutil.copytree(anchors, work)
        setup = work / "subject01_Setup_RRA.xml"
        out = subprocess.run(
            [sys.executable, "-c", _RRA, setup.name, "subject01_Setup_InverseDynamics.xml"],
            cwd=work,
            capture_output=True,
            text=True,
            check=True,
        )
        wall = json.loads(out.stdout.strip().splitlines()[-1])["wall_s"]
        results = work / "ResultsRRA"
        names, rows = read_sto(next(results.glob("*_Actuation_force.sto")))
        F = rows[:, [names.index(c) for c in ("FX", "FY", "FZ")]]
        M = rows[:, [names.index(c) for c in ("MX", "MY", "MZ")]]
        qn, q = read_sto(next(results.glob("*_Kinematics_q.sto")))
        ikn, ik = read_sto(next(work.glob("*_ik.mot")))
        change = {}
        for j, name in enumerate(qn[1:], start=1):
            if name in ikn and not name.startswith("pelvis_t"):
                ref = np.interp(q[:, 0], ik[:, 0], ik[:, ikn.index(name)])
                change[name] = float(np.sqrt(np.mean((q[:, j] - ref) ** 2)))
        idn, inverse = read_sto(work / "ResultsInverseDynamics" / "inverse_dynamics.sto")
        moved = {}
        for name in COORDINATES:  # RRA's joint actuators against ID's moments on the IK motion
            ref = np.interp(rows[:, 0], inverse[:, 0], inverse[:, idn.index(f"{name}_moment")])
            moved[name] = float(np.sqrt(np.mean((rows[:, names.index(name)] - ref) ** 2)))
    return {
        "wall_s": wall,
        "window": _figures(F, M),
        "angle_rms_change_deg": change,
        "moment_rms_change_from_id_nm": moved,
    }


def _figures(F, M) -> dict:
    def peak(a):
        return np.abs(a).max(axis=0).round(1).tolist()

    def rms(a):
        return np.sqrt(np.mean(a**2, axis=0)).round(1).tolist()

    return {"force_peak_n": peak(F), "force_rms_n": rms(F), "moment_peak_nm": peak(M), "moment_rms_nm": rms(M)}


def run_gaitjax(steps: int | None, repeat: int, acceleration: float = 0.0) -> dict:
    """The dynamics pass on the bundled walking trial (its corrections' accelerations weighed by
    `acceleration`): times, and the figures of the window and of the measured frames before (the
    ``consistent`` variant) and after (``fitted``)."""
    import gaitjax  # noqa: F401  (float64)
    from gaitjax.examples import walking_example
    from gaitjax.fitting import fit_subject

    result = walking_example().analyze()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fitted, sf = fit_subject(result, free=("mass", "com", "driver_spline"), steps=steps, acceleration=acceleration)
        times.append(time.perf_counter() - t0)
    t = result.t
    window = (t >= WINDOW[0] - 1e-9) & (t <= WINDOW[1] + 1e-9)
    measured = np.asarray(sf.frames) > 0
    out = {"first_fit_s": times[0], "warm_fit_s": float(np.median(times[1:])) if repeat > 1 else None}
    for name, frames in (("window", window), ("measured", measured), ("window_measured", window & measured)):
        for when, v in (("before", "consistent"), ("after", "fitted")):
            d = fitted.dynamics[v]
            F, M = np.asarray(d.base_force)[frames], np.asarray(d.base_moment)[frames]
            out.setdefault(name, {})[when] = _figures(F, M)
    c = sf.changes
    drivers = [d.name for d in result.model.topology.drivers]
    moved = np.asarray(fitted.dynamics["fitted"].moment) - np.asarray(fitted.dynamics["consistent"].moment)
    rms = np.sqrt(np.mean(moved[window] ** 2, axis=0))
    out["window_moment_rms_change_nm"] = {name: float(rms[drivers.index(ours)]) for name, ours in COORDINATES.items()}
    out |= {
        "marker_rmse_mm": c["marker_rmse_mm"],
        "max_angle_rms_change_deg": max(
            v
            for d, v in zip(result.model.topology.drivers, c["driver_rms_change"]["per_driver"].values(), strict=True)
            if d.kind != "position"
        ),
        "total_mass_kg": c["total_mass_kg"],
        "status": sf.report.status,
        "steps": sf.report.steps,
    }
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--anchors", type=Path, required=True, help="folder of OpenSim's Gait2354 RRA files")
    parser.add_argument("--steps", type=int, help="most Levenberg–Marquardt steps (default: fit_subject's)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--skip-rra", action="store_true")
    parser.add_argument("--out", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    here = machine()
    out = {
        "run": {
            "utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
            "machine": f"{here['cpu']}, {here['cores']} cores",
            "load_average": os.getloadavg(),
        }
    }
    if not args.skip_rra:
        out["opensim_rra"] = run_rra(args.anchors)
    out["gaitjax"] = run_gaitjax(args.steps, args.repeat)
    out[f"gaitjax_acceleration_{ACCELERATION:g}"] = run_gaitjax(args.steps, args.repeat, ACCELERATION)
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
