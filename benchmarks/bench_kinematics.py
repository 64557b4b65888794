"""Kinematic consistency (projection + velocities + accelerations) of the 33-body, 44-DOF model
over 1000 frames: gaitjax (tree path, and the dense reference path) against the per-frame
NumPy implementation of the same algorithm, in the same run.

    python -m benchmarks.bench_kinematics [--frames 1000] [--numpy-frames 100]

Set ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` in the environment to compare XLA's CPU
fusion settings. BLAS runs single-threaded (``OPENBLAS_NUM_THREADS=1``) for both sides.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.interpolate import CubicSpline  # noqa: E402

import gaitjax  # noqa: E402
from gaitjax.kinematics.consistency import _consistency, _inputs  # noqa: E402
from gaitjax.testing.models import humanoid, smooth_motion  # noqa: E402

from .numpy_kinematics import NumpyConsistency  # noqa: E402
from .timing import repeat  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--numpy-frames", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    tree = humanoid()
    theta = smooth_motion(tree, seed=1)
    t = np.arange(args.frames) / 100.0
    X = np.asarray(jax.jit(jax.vmap(lambda s: tree.pose(theta(s))))(t))
    X = X + 0.005 * np.random.default_rng(0).standard_normal(X.shape)
    data = {n: X[:, i] for i, n in enumerate(tree.topology.slot_names)}
    model = gaitjax.calibrate(tree.topology, data, t)
    print(f"model: {tree.topology}")
    print(f"trial: {args.frames} frames, 5 mm noise; XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")

    P, V, given, tt = _inputs(tree.topology, data, t)
    results = {}
    for method in ("tree", "dense"):
        start = time.perf_counter()
        compiled = _consistency.lower(model, P, V, tt, given, method, 1e-12, 20).compile()
        compile_s = time.perf_counter() - start
        sol = compiled(model, P, V, tt)
        run = repeat(lambda c=compiled: c(model, P, V, tt), args.repeats)
        med, lo, hi = run.median, run.min, run.max
        results[method] = sol
        print(f"gaitjax {method:5s}: compile {compile_s:5.2f} s; run {med * 1e3 / args.frames:8.3f} ms/frame "
              f"(median of {args.repeats}; min {lo * 1e3 / args.frames:.3f}, max {hi * 1e3 / args.frames:.3f}); "
              f"max|Φ| {float(np.max(sol.phi_max)):.1e}, iterations ≤ {int(np.max(sol.iterations))}")

    sol = results["tree"]
    motion = CubicSpline(t, np.asarray(sol.motion(t)))
    ref = NumpyConsistency(model, motion)
    n = min(args.numpy_frames, args.frames)
    q_meas = X.reshape(args.frames, -1)
    start = time.perf_counter()
    out = [ref.project(q_meas[k], t[k]) for k in range(n)]
    numpy_s = (time.perf_counter() - start) / n
    err = max(float(np.max(np.abs(o[0] - np.asarray(sol.q[k])))) for k, o in enumerate(out))
    err_qd = max(float(np.max(np.abs(o[1] - np.asarray(sol.qd[k])))) for k, o in enumerate(out))
    print(f"numpy per-frame: {numpy_s * 1e3:8.3f} ms/frame over {n} frames "
          f"(agrees with gaitjax: |Δq| ≤ {err:.1e}, |Δq̇| ≤ {err_qd:.1e})")
    tree_med = repeat(lambda: _consistency(model, P, V, tt, given, "tree", 1e-12, 20), args.repeats).median
    print(f"ratio numpy / gaitjax tree (tree re-timed after numpy): {numpy_s / (tree_med / args.frames):.1f}×")


if __name__ == "__main__":
    main()
