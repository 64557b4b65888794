"""Benchmark: what the dynamics pass recovers on a whole-body trial whose truth is known.

``python -m benchmarks.fitting_synthetic [--out FILE]``

The truth: the 33-body model of a 1.70 m, 70 kg subject (de Leva's table) moving by
`gaitjax.testing.models.smooth_motion` (1.5 s at 100 Hz), its exact inverse dynamics, and as
the measured load the exact net external wrench, applied to the right foot (so the true base
residual is zero and the right leg carries the body). The data: every point and unit vector of
the exact motion, with Gaussian noise, the right hip centre moved 1 cm forward in the pelvis,
low-passed at 6 Hz as the pipeline does, with each of the filter's ends (odd reflection, the
default; and the curvature continued: `gaitjax.pipeline.condition.ENDS`); the model calibrated on
them (`gaitjax.calibrate`).
The table: each segment's mass 20 % off (up or down at random, the total held at 70 kg) and
every centre of mass 2 cm off on each axis.

For each end and case (noise level) it reports the joint moments' RMS error against the exact ones
(every angle driver; and per region: legs, trunk and head, arms) before and after
`fit_least_squares` of ``("mass", "com", "driver_spline")`` with the weights and bounds of
`gaitjax.fitting.fit_subject`'s pass (in the third case with the residual terms at weight 1
and ``σ_p`` of 2 mm, the size of the noise; in the last two with the corrections'
accelerations weighed, ``w_acc`` 1000; no case compiles what the first did); the same
error with the true segments on the unfitted kinematics (what the data's own errors leave,
whatever the segments); the base residual force's RMS; how many of the 16 segment masses
moved toward the truth. BLAS single-threaded.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from datetime import date  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import gaitjax  # noqa: E402
from gaitjax import fitting  # noqa: E402
from gaitjax.dynamics import BodyInertia, Load, inverse_dynamics, make_loads  # noqa: E402
from gaitjax.kinematics.constraints import base_frame  # noqa: E402
from gaitjax.models.whole_body import SEGMENTS, whole_body  # noqa: E402
from gaitjax.pipeline.condition import ENDS  # noqa: E402
from gaitjax.signal.filter import butterworth_lowpass  # noqa: E402
from gaitjax.testing import ExactTree  # noqa: E402
from gaitjax.testing.models import smooth_motion  # noqa: E402

from .suite import machine  # noqa: E402

RATE, FRAMES, CUTOFF = 100.0, 150, 6.0
#: name → (marker noise (m), hip-centre offset (m), changes to the pass's `Weights`)
CASES = {
    "no noise, no hip offset": (0.0, 0.0, {}),
    "1.5 mm noise, 1 cm hip offset": (0.0015, 0.01, {}),
    "1.5 mm noise, 1 cm hip offset, weights of the noise": (
        0.0015,
        0.01,
        dict(force=1.0, moment=1.0, point_scale=0.002),
    ),
    "no noise, no hip offset, accelerations weighed": (0.0, 0.0, dict(acceleration=1000.0)),
    "1.5 mm noise, 1 cm hip offset, accelerations weighed": (0.0015, 0.01, dict(acceleration=1000.0)),
}
GROUPS = {seg: bodies for seg, (_, bodies, _, _) in SEGMENTS.items()}
REGIONS = {"legs": ("hip_", "knee_", "ankle_"), "arms": ("sternoclavicular", "clavicle", "acromio", "shoulder",
           "elbow", "forearm", "wrist")}  # fmt: skip


def truth(amplitude: float = 0.4, seed: int = 21):
    """The exact trial: model, table, `Kinematics`, the foot's load and the exact moments."""
    wb = whole_body(1.70, 70.0)
    tree, topo = ExactTree(wb.topology, wb.X0), wb.topology
    theta = smooth_motion(tree, amplitude=amplitude, seed=seed)
    t = np.arange(FRAMES) / RATE

    def pose(s):
        return tree.pose(theta(s)).reshape(-1)

    def rates(s):
        q, qd = jax.jvp(pose, (s,), (1.0,))
        return q, qd, jax.jvp(lambda u: jax.jvp(pose, (u,), (1.0,))[1], (s,), (1.0,))[1]

    q, qd, qdd = jax.vmap(rates)(jnp.asarray(t))
    exact = gaitjax.Kinematics(topo, jnp.asarray(t), q, qd, qdd)
    free = inverse_dynamics(tree.model, wb.inertia, exact, None)  # the wrench the body needs
    X = np.asarray(q).reshape(FRAMES, -1, 3)
    hip, ankle = (X[:, topo.point_names.index(n)] for n in ("hip_r", "ankle_r"))  # base moment: about hip_r
    force = np.asarray(free.base_force)
    moment = np.asarray(free.base_moment) + np.cross(hip - ankle, force)
    loads = make_loads(topo, {"plate": Load("foot_r", force=force, point=ankle, moment=moment)})
    result = inverse_dynamics(tree.model, wb.inertia, exact, loads)
    assert float(np.abs(result.base_force).max()) < 1e-6, "the load is not the exact wrench"
    return wb, tree, exact, loads, np.asarray(result.moment)


def measured(wb, exact, noise: float, hip: float, ends: str, seed: int = 22) -> dict[str, np.ndarray]:
    """Noisy, offset, filtered trajectories of every point and unit vector (the filter's `ends`)."""
    topo = wb.topology
    X = np.asarray(exact.q).reshape(FRAMES, -1, 3)
    X = X + noise * np.random.default_rng(seed).standard_normal(X.shape)
    pelvis = topo.bodies[topo.base]
    frames = jax.vmap(base_frame)(
        jnp.asarray(X[:, pelvis.points[1]] - X[:, pelvis.points[0]]), jnp.asarray(X[:, pelvis.vector])
    )
    R0 = np.asarray(base_frame(wb.X0[pelvis.points[1]] - wb.X0[pelvis.points[0]], wb.X0[pelvis.vector]))
    forward = R0.T @ np.array([hip, 0.0, 0.0])  # forward at the standing pose, in the pelvis frame
    X[:, topo.point_names.index("hip_r")] += np.einsum("tij,j->ti", np.asarray(frames), forward)
    return {n: butterworth_lowpass(X[:, i], RATE, CUTOFF, pad=ends) for i, n in enumerate(topo.slot_names)}


def table(wb, seed: int = 23) -> BodyInertia:
    """Masses 20 % off per segment (the total held), centres of mass 2 cm off on each axis."""
    rng = np.random.default_rng(seed)
    names = [b.name for b in wb.topology.bodies]
    factor = np.ones(len(names))
    for bodies in GROUPS.values():
        factor[[names.index(b) for b in bodies]] = 1 + 0.2 * rng.choice([-1, 1])
    m0 = np.asarray(wb.inertia.mass)
    mass = m0 * factor * m0.sum() / (m0 * factor).sum()
    com = np.asarray(wb.inertia.com) + 0.02 * rng.choice([-1, 1], wb.inertia.com.shape) * (m0 > 0)[:, None]
    ratio = np.where(m0 > 0, mass / np.where(m0 > 0, m0, 1.0), 1.0)
    return BodyInertia(jnp.asarray(mass), jnp.asarray(com), wb.inertia.inertia * ratio[:, None, None])


def run_case(wb, exact, loads, true_moment, noise: float, hip: float, weights: dict, ends: str) -> dict:
    topo = wb.topology
    data = measured(wb, exact, noise, hip, ends)
    model = gaitjax.calibrate(topo, data, exact.t)
    trial = fitting.make_trial(topo, data, exact.t, loads)
    wrong = table(wb)

    def problem(inertia):
        return fitting.fit_problem(
            model,
            [trial],
            inertia=inertia,
            free=("mass", "com", "driver_spline"),
            groups=GROUPS,
            weights=replace(fitting.PASS_WEIGHTS, **weights),
            hold_mass=True,
        )

    pass_ = problem(wrong)
    start = time.perf_counter()
    report = fitting.fit_least_squares(pass_, steps=fitting.PASS_STEPS, bounds=pass_.bounds(**fitting.PASS_BOUNDS))
    seconds = time.perf_counter() - start

    def dynamics(p, params):
        out = p.evaluate(params)[0]
        model_, inertia = p.apply(params)
        kin = gaitjax.Kinematics(topo, trial.t, out["q"], out["qd"], out["qdd"])
        return inverse_dynamics(model_, inertia, kin, loads), inertia

    angles = [i for i, d in enumerate(topo.drivers) if d.kind == "angle"]
    regions = {r: [i for i in angles if topo.drivers[i].name.startswith(prefixes)] for r, prefixes in REGIONS.items()}
    regions["trunk and head"] = [i for i in angles if not any(i in v for v in regions.values())]

    def errors(res) -> dict:
        e = np.asarray(res.moment) - true_moment
        out = {"all joints": float(np.sqrt(np.mean(e[:, angles] ** 2)))}
        return out | {r: float(np.sqrt(np.mean(e[:, idx] ** 2))) for r, idx in regions.items()}

    (before, _), (after, fitted) = dynamics(pass_, pass_.initial), dynamics(pass_, report.params)
    true_segments, _ = dynamics(problem(wb.inertia), problem(wb.inertia).initial)
    names = [b.name for b in topo.bodies]

    def segment_masses(inertia) -> np.ndarray:
        m = np.asarray(inertia.mass)
        return np.array([sum(m[names.index(b)] for b in bodies) for bodies in GROUPS.values()])

    m_true, m_start, m_fit = (segment_masses(i) for i in (wb.inertia, wrong, fitted))

    def rms(a) -> float:
        return float(np.sqrt(np.mean(np.square(a))))

    return {
        "noise_mm": 1e3 * noise,
        "hip_offset_mm": 1e3 * hip,
        "weights": {k: getattr(pass_.weights, k) for k in ("force", "moment", "point_scale", "acceleration")},
        "moment_rms_error_nm": {
            "before": errors(before),
            "after": errors(after),
            "true_segments_unfitted_kinematics": errors(true_segments),
        },
        "true_moment_rms_nm": rms(true_moment[:, angles]),
        "base_force_rms_n": {
            "before": rms(before.base_force),
            "after": rms(after.base_force),
            "true_segments": rms(true_segments.base_force),
        },
        "segment_masses_toward_truth": int(np.sum(np.abs(m_fit - m_true) < np.abs(m_start - m_true))),
        "segments": len(GROUPS),
        "fit": {"status": report.status, "steps": report.steps, "seconds": seconds},
    }


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.fitting_synthetic", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "fitting_synthetic.json")
    args = parser.parse_args()
    wb, _, exact, loads, true_moment = truth()
    cases = {
        ends: {name: run_case(wb, exact, loads, true_moment, *levels, ends) for name, levels in CASES.items()}
        for ends in ENDS
    }
    result = {"date": date.today().isoformat(), "machine": machine(), "cases": cases}
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    for ends, by_case in cases.items():
        for name, case in by_case.items():
            e, f = case["moment_rms_error_nm"], case["base_force_rms_n"]
            print(
                f"{name}, {ends} ends: moment RMS error {e['before']['all joints']:.1f} → "
                f"{e['after']['all joints']:.1f} N·m (true segments, unfitted kinematics: "
                f"{e['true_segments_unfitted_kinematics']['all joints']:.1f}); base force RMS {f['before']:.0f} → "
                f"{f['after']:.1f} N; masses toward the truth {case['segment_masses_toward_truth']} of "
                f"{case['segments']}"
            )


if __name__ == "__main__":
    main()
