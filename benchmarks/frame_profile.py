"""Where a consistency frame goes: each piece of the projection (`solve_frame`'s rows' gradients,
the block factorization, the substitutions, the Newton iterations) compiled alone on the
synthetic humanoid trial of `benchmarks.per_frame`, against the whole program. A stage of
`python -m benchmarks`.
"""

from __future__ import annotations

import numpy as np

from .per_frame import synthetic_trial
from .timing import repeat


def stage_frame_profile(frames: int = 1024, repeats: int = 5) -> dict:
    """Where a frame of the consistency program goes: each piece of `solve_frame` compiled on
    its own and run like the program (vmapped, chunks of `CHUNK` frames) on the synthetic
    trial's consistent poses, and the Newton iterations the trial's frames took."""
    import jax

    import gaitjax
    from gaitjax.kinematics import driver_conditioning, driver_histories, gamma, local_jacobian, nu, phi
    from gaitjax.kinematics.solve import linear_solver
    from gaitjax.programs import CHUNK

    tree, _, t, points, _, _ = synthetic_trial(frames)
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
