"""Inverse dynamics with every reaction force, all frames, of the 33-body, 44-DOF humanoid:
gaitjax's tree path against Pinocchio's RNEA on the equivalent model, in the same run.

    python -m benchmarks.dynamics [--frames 1000] [--repeats 5]

Runs itself twice, with XLA's default CPU fusion and with
``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false``; BLAS single-threaded. Prints median µs/frame.
Pinocchio's figure is the per-call time of `pin.rnea` in a Python loop over the frames (driver
moments and base wrench only: RNEA does not report the intersegmental reactions).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

from .timing import repeat, timed  # noqa: E402

FLAG = "--xla_cpu_use_fusion_emitters=false"


def run(frames: int, repeats: int) -> None:
    import gaitjax  # noqa: F401
    from gaitjax.dynamics import Load, inverse_dynamics, make_loads
    from gaitjax.testing.oracle import PinocchioTree, exact_kinematics, random_inertia
    from gaitjax.testing.models import humanoid, smooth_motion

    tree = humanoid()
    topo = tree.topology
    theta = smooth_motion(tree, seed=3)
    t = np.linspace(0.0, frames / 100.0, frames)
    kin = exact_kinematics(tree, theta, t)
    inertia = random_inertia(topo, seed=1)
    rng = np.random.default_rng(0)
    X = np.asarray(kin.q).reshape(frames, -1, 3)
    force, moment = rng.normal(size=(frames, 3)) * 40.0, rng.normal(size=(frames, 3)) * 3.0
    point = X[:, topo.slot("hand_r")]
    loads = make_loads(topo, {"push": Load("hand_r", force, point, moment)})

    _, compile_s = timed(lambda: inverse_dynamics(tree.model, inertia, kin, loads, method="tree"))
    ours = repeat(lambda: inverse_dynamics(tree.model, inertia, kin, loads, method="tree"), repeats).median

    pt = PinocchioTree(tree, inertia)
    q, v, a, Q = pt.state(theta, t)
    leaf = [b.name for b in topo.bodies].index("hand_r")
    fext = [pt.external(q[i], leaf, force[i], point[i], moment[i]) for i in range(frames)]

    def rnea_all():
        for i in range(frames):
            pt.rnea(q[i], v[i], a[i], fext[i])

    theirs = repeat(rnea_all, repeats).median
    flags = os.environ.get("XLA_FLAGS", "") or "(default)"
    print(f"XLA_FLAGS {flags}: {frames} frames, {topo}")
    print(
        f"  gaitjax tree (moments, all reactions, residuals): {ours / frames * 1e6:8.1f} µs/frame "
        f"(first call incl. compile {compile_s:.1f} s)"
    )
    print(f"  Pinocchio RNEA (moments, base wrench):           {theirs / frames * 1e6:8.1f} µs/frame")
    print(f"  ratio gaitjax / RNEA: {ours / theirs:.1f}×")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        run(args.frames, args.repeats)
        return
    for flags in ("", FLAG):
        env = dict(os.environ, XLA_FLAGS=flags)
        cmd = [
            sys.executable,
            "-m",
            "benchmarks.dynamics",
            "--child",
            "--frames",
            str(args.frames),
            "--repeats",
            str(args.repeats),
        ]
        subprocess.run(cmd, env=env, check=True)


if __name__ == "__main__":
    main()
