"""Static layout of an open tree for inverse dynamics: who is proximal to whom across each
joint, and the bodies of each depth (the multipliers' block structure is
`gaitjax.kinematics.solve.tree_structure`'s)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..kinematics.constraints import row_slots
from ..model import Topology

__all__ = ["Layout", "layout"]


@dataclass(frozen=True)
class Layout:
    """**Fields:** `proximal` `(B,)` the body nearer the base across each body's joint (−1 at
    the base); `joint_of` `(B,)` that joint (−1 at the base); `centre` `(B,)` the joint centre
    slot (the base's first point at the base); `levels` the non-base bodies of each depth,
    deepest first; `distal` `(J,)` the distal body of each joint; `slots` `row_slots`."""

    proximal: np.ndarray
    joint_of: np.ndarray
    centre: np.ndarray
    levels: tuple[np.ndarray, ...]
    distal: np.ndarray
    slots: np.ndarray


@lru_cache(maxsize=64)
def layout(topology: Topology) -> Layout:
    level = topology.body_levels
    B = len(topology.bodies)
    proximal = np.full(B, -1)
    joint_of = np.full(B, -1)
    centre = np.full(B, topology.bodies[topology.base].points[0])
    distal = np.zeros(len(topology.joints), int)
    for ji, j in enumerate(topology.joints):
        d, p = (j.child, j.parent) if level[j.child] >= level[j.parent] else (j.parent, j.child)
        distal[ji] = d
        if joint_of[d] == -1 and level[d] == level[p] + 1:
            proximal[d], joint_of[d] = p, ji
            centre[d] = next(s for s in j.shared if s < topology.n_points)
    depth = max(level)
    levels = tuple(np.array([b for b in range(B) if level[b] == L and b != topology.base]) for L in range(depth, 0, -1))
    return Layout(proximal, joint_of, centre, levels, distal, row_slots(topology))
