"""Benchmark: one fit of lengths, angles and segment masses of the 33-body model (all terms on)
— time per gradient step and in total — against the same objective's central finite-difference
gradient (2 evaluations per parameter) in the same run.

Synthetic trial: exact gait-like motion, 5 mm noise on the data, the base carrying a ground
reaction. ``--trial bundled``: the OpenSim walking trial through `analyze_trial`, then the
problem `gaitjax fit` solves (segment masses and centres of mass against the base residuals).
``python -m benchmarks.fitting [--trial synthetic|bundled] [--frames 20] [--steps 30]
[--repeat 5]``. BLAS is single-threaded. Prints medians and ratios.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import gaitjax  # noqa: E402, F401  (float64)
from gaitjax import fitting  # noqa: E402
from gaitjax.dynamics import Load, make_loads  # noqa: E402
from gaitjax.models.whole_body import SEGMENTS, whole_body  # noqa: E402
from gaitjax.testing import ExactTree  # noqa: E402
from gaitjax.testing.models import smooth_motion  # noqa: E402


def _problem(frames: int) -> fitting.FitProblem:
    wb = whole_body(1.70, 70.0)
    tree = ExactTree(wb.topology, wb.X0)
    t = np.arange(frames) / 100.0
    X = np.asarray(jax.jit(jax.vmap(lambda s: tree.pose(smooth_motion(tree, seed=1)(s))))(jnp.asarray(t)))
    X = X + 0.005 * np.random.default_rng(2).standard_normal(X.shape)
    base = wb.topology.bodies[wb.topology.base]
    weight = np.tile([0.0, 70.0 * 9.81, 0.0], (frames, 1))
    loads = make_loads(wb.topology, {"ground": Load(base.name, force=weight, point=X[:, base.points[0]])})
    data = {n: X[:, i] for i, n in enumerate(wb.topology.slot_names)}
    trial = fitting.make_trial(wb.topology, data, t, loads)
    groups = {name: bodies for name, (_, bodies, _, _) in SEGMENTS.items()}
    return fitting.fit_problem(
        tree.model, [trial], inertia=wb.inertia, free=("lengths", "angles", "mass"), groups=groups
    )


def _bundled() -> tuple[fitting.FitProblem, fitting.Bounds]:
    from gaitjax.examples import walking_example
    from gaitjax.fitting import subject_problem

    problem, bounds, _ = subject_problem(walking_example().analyze())
    return problem, bounds


def _fd_gradient(problem: fitting.FitProblem, params: fitting.Parameters) -> list[float]:
    """Central differences of ``J`` along every parameter, step 10⁻⁶ of its scale."""
    out = []
    for kind, value in params.items():
        h = 1e-6 * np.asarray(getattr(problem.scales, kind))
        for i in range(value.size):
            e = np.zeros(value.size)
            e[i] = h.ravel()[i]
            step = jnp.asarray(e.reshape(value.shape))
            plus = params.map(lambda k, v, s=step, kk=kind: v + s if k == kk else v)
            minus = params.map(lambda k, v, s=step, kk=kind: v - s if k == kk else v)
            out.append(float((problem.value(plus) - problem.value(minus)) / (2 * h.ravel()[i])))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trial", choices=["synthetic", "bundled"], default="synthetic")
    parser.add_argument("--frames", type=int, default=20, help="frames of the synthetic trial")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    problem, bounds = _bundled() if args.trial == "bundled" else (_problem(args.frames), None)
    params = problem.initial
    n = sum(v.size for _, v in params.items())
    frames = len(problem.trials[0].t)
    print(
        f"33-body model, {args.trial} trial, {frames} frames, {n} parameters {params}; OPENBLAS_NUM_THREADS="
        f"{os.environ['OPENBLAS_NUM_THREADS']}"
    )

    t0 = time.perf_counter()
    jax.block_until_ready(problem.value_and_grad(params))
    t1 = time.perf_counter()
    jax.block_until_ready(problem.value(params))
    t2 = time.perf_counter()
    print(f"compile: value and gradient {t1 - t0:.1f} s, value {t2 - t1:.1f} s")

    def timed(fn):
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            jax.block_until_ready(fn())
            times.append(time.perf_counter() - start)
        return float(np.median(times))

    t_value = timed(lambda: problem.value(params))
    t_grad = timed(lambda: problem.value_and_grad(params))
    start = time.perf_counter()
    fd = _fd_gradient(problem, params)
    t_fd = time.perf_counter() - start
    grad = np.concatenate([np.ravel(g) for _, g in problem.value_and_grad(params)[1].items()])
    error = np.max(np.abs(grad - np.array(fd))) / np.max(np.abs(grad))
    print(
        f"objective: {1e3 * t_value:.1f} ms; gradient (implicit, reverse mode): {1e3 * t_grad:.1f} ms "
        f"= {t_grad / t_value:.1f} objectives"
    )
    print(
        f"finite-difference gradient: {t_fd:.2f} s ({2 * n} objectives) = {t_fd / t_grad:.0f}× the "
        f"autodiff gradient; max |difference| / max |gradient| = {error:.1e}"
    )

    start = time.perf_counter()
    report = fitting.fit(problem, steps=args.steps, bounds=bounds)
    total = time.perf_counter() - start
    print(
        f"fit: {report.steps} steps in {total:.2f} s ({1e3 * total / max(report.steps, 1):.1f} ms per step, "
        f"optimizer update compile included); the same steps with finite-difference gradients: "
        f"≈ {report.steps * t_fd:.0f} s"
    )
    print(report.summary())


if __name__ == "__main__":
    main()
