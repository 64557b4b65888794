"""A classic 2D Newton–Euler inverse dynamics (Winter 2009, ch. 5): the baseline the engine is
measured against on the ISB running data, independent of it (NumPy only).

Foot → shank → thigh: each segment's centre of mass from its proximal and distal points, its
angle from the line between them, accelerations by central differences of central differences
(`np.gradient`) of the filtered points, the distal load carried up from the plate.
"""

from __future__ import annotations

import numpy as np

from ..signal import butterworth_lowpass, resample

__all__ = ["classic_newton_euler"]

CHAIN = (  # joint, segment, proximal point, distal point
    ("ankle", "foot_r", "ankle_r", "toe_r"),
    ("knee", "shank_r", "knee_r", "ankle_r"),
    ("hip", "thigh_r", "hip_r", "knee_r"),
)


def _cross2(a, b):
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def classic_newton_euler(points, t, force, moment, fs, fc, force_t, fs_plate, segments) -> dict[str, np.ndarray]:
    """Hip, knee and ankle moments (N·m, on the distal segment, counter-clockwise positive).

    **Arguments:** `points` name → `(T, 2|3)` m (x forward, y up) at times `t` (rate `fs`);
    `force` `(F, 2|3)` N and `moment` `(F,)` N·m about the lab origin at `force_t` (rate
    `fs_plate`); `fc`: the one cut-off (Hz) markers and plate are low-passed at before
    anything else (``None``: not filtered); `segments`: name → ``mass``, ``inertia``, ``com``
    (fraction of the proximal → distal line) as `gaitjax.examples.isb.SEGMENTS`.
    """
    lp = (lambda x, f: x) if fc is None else (lambda x, f: butterworth_lowpass(x, f, fc))
    P = {n: lp(np.asarray(x)[:, :2], fs) for n, x in points.items()}
    Fd = resample(force_t, lp(np.asarray(force)[:, :2], fs_plate), t)
    Md = resample(force_t, lp(np.asarray(moment), fs_plate), t)  # distal load, about the lab origin
    g = np.array([0.0, -9.81])

    def dd(x):
        return np.gradient(np.gradient(x, t, axis=0), t, axis=0)

    out = {}
    for joint, seg, prox, dist in CHAIN:
        s = segments[seg]
        u = P[dist] - P[prox]
        c = P[prox] + s["com"] * u
        Fp = s["mass"] * (dd(c) - g) - Fd
        alpha = dd(np.unwrap(np.arctan2(u[:, 1], u[:, 0])))
        Mp = s["inertia"] * alpha - Md - _cross2(-c, Fd) - _cross2(P[prox] - c, Fp)
        out[joint] = Mp
        Fd, Md = -Fp, -Mp - _cross2(P[prox], Fp)
    return out
