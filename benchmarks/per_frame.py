"""Per frame, after compilation: the 33-body, 44-DOF humanoid (`gaitjax.testing.models.humanoid`)
on a synthetic gait-like trial (`smooth_motion`, 100 Hz, 5 mm marker noise) — consistency
(`consistent_kinematics`: projection, velocities, accelerations), the pipeline's mass-orthogonal
velocities and accelerations (`mass_orthogonal_kinematics`, tree path) and inverse dynamics
(`inverse_dynamics`, one 40 N push on the right hand) — against the same-run baselines: the
per-frame NumPy implementation of the same consistency on an evenly spaced subset of the frames
(`benchmarks.numpy_kinematics`) and Pinocchio's RNEA on the equivalent model and the exact motion
(driver moments and base wrench only). A stage of `python -m benchmarks`.
"""

from __future__ import annotations

import os

import numpy as np

from .timing import CompileEvents, Stats, peak_rss_mb, repeat, timed


def synthetic_trial(frames: int):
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
    tree, theta, t, points, loads, (force, hand, moment) = synthetic_trial(frames)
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
