"""Strides and curves over the gait cycle.

A stride of one side runs from a heel strike to that side's next heel strike; its toe off
splits it into stance and swing. A curve ``y(t)`` is time-normalized to the stride by the
not-a-knot cubic spline through the trial's samples, evaluated at ``t = t_HS + p/100 ·
(t_HS′ − t_HS)`` for ``p = 0, 1, …, 100`` % (`PERCENT`). `gait_cycles` does it for a
pipeline result: the hip and knee extensor and ankle plantarflexor moments of each side (the
net internal moments, positive in extension whatever the model's own sign convention; N·m and
N·m/kg of body mass), and, where the model reports anatomical angles (the whole-body model, zero
in its standing reference pose), the hip and knee flexion and ankle dorsiflexion angles (degrees). The
one-leg sagittal model has no pelvis and no anatomical zero, so its cycles hold the moments only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..signal.spline import evaluate, not_a_knot
from .events import Event, gait_events

__all__ = ["ANGLES", "MOMENTS", "PERCENT", "GaitCycles", "Stride", "gait_cycles", "normalize", "strides"]

PERCENT = np.arange(101.0)
"""The gait cycle's sample points, % of the stride."""

MOMENTS = {"hip": "hip_extensor_moment", "knee": "knee_extensor_moment", "ankle": "ankle_plantarflexor_moment"}
"""Joint → name of its moment over the cycle (positive in extension / plantarflexion)."""

ANGLES = {"hip": "flexion", "knee": "flexion", "ankle": "dorsiflexion"}
"""Joint → the axis of its angle over the cycle (driver ``<joint>_<side>_<axis>``)."""


@dataclass(frozen=True)
class Stride:
    """Heel strike `start` to the next heel strike `end` (s) of `side`; `toe_off` (s, ``None``
    when not detected); `number` counts the side's strides from 1."""

    side: str
    number: int
    start: float
    end: float
    toe_off: float | None

    @property
    def stance_percent(self) -> float:
        """Toe off as % of the stride (NaN without a toe off)."""
        if self.toe_off is None:
            return float("nan")
        return 100.0 * (self.toe_off - self.start) / (self.end - self.start)


def strides(events: list[Event], *, min_duration: float = 0.4, max_duration: float = 2.5) -> list[Stride]:
    """The strides between consecutive heel strikes of each side, of plausible duration (s);
    a stride's toe off is that side's first toe off inside it."""
    out = []
    for side in sorted({e.side for e in events}):
        strikes = [e.time for e in events if e.side == side and e.kind == "heel_strike"]
        offs = [e.time for e in events if e.side == side and e.kind == "toe_off"]
        number = 0
        for start, end in zip(strikes[:-1], strikes[1:], strict=True):
            if not min_duration <= end - start <= max_duration:
                continue
            number += 1
            inside = [o for o in offs if start < o < end]
            out.append(Stride(side, number, start, end, inside[0] if inside else None))
    return out


def normalize(t, y, stride: Stride | list[Stride]) -> np.ndarray:
    """`y` `(T, …)` sampled at times `t` `(T,)`, over `stride` at `PERCENT`: `(101, …)`; over a
    list of strides `(strides, 101, …)`, from one spline fitted once (its cost grows with `T`,
    so a long trial's strides and channels are normalized in one fit, not one per stride)."""
    t = np.asarray(t, dtype=np.float64)
    many = isinstance(stride, list)
    spans = stride if many else [stride]
    times = np.concatenate([s.start + PERCENT / 100.0 * (s.end - s.start) for s in spans])
    y = np.asarray(y, dtype=np.float64)
    out = evaluate(t, not_a_knot(t, y), times).reshape((len(spans), len(PERCENT)) + y.shape[1:])
    return out if many else out[0]


@dataclass(frozen=True)
class GaitCycles:
    """A trial's events, strides and normalized curves.

    **Fields:** `events`, `strides`; `curves`: ``(side, variable)`` → `(strides of the side,
    101)`; `units`: variable → unit."""

    events: list[Event]
    strides: list[Stride]
    curves: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)

    def variables(self) -> list[str]:
        """The normalized variables, in a fixed order."""
        return list(self.units)

    def mean_sd(self, side: str, variable: str) -> tuple[np.ndarray, np.ndarray]:
        """Mean and sample standard deviation (0 for one stride) over the side's strides, `(101,)`."""
        c = self.curves[(side, variable)]
        return c.mean(axis=0), (c.std(axis=0, ddof=1) if len(c) > 1 else np.zeros(c.shape[1]))

    def rows(self, subject: str, trial: str):
        """Long-format rows ``(subject, trial, side, stride, percent, variable, value)``."""
        for (side, variable), c in self.curves.items():
            numbers = [s.number for s in self.strides if s.side == side]
            for number, curve in zip(numbers, c, strict=True):
                for p, v in zip(PERCENT, curve, strict=True):
                    yield subject, trial, side, number, p, variable, v

    def summary(self) -> dict:
        """Plain numbers for `summary.json`: events and strides per side, stance %."""
        out = {}
        for side in sorted({e.side for e in self.events}):
            mine = [s for s in self.strides if s.side == side]
            out[side] = {
                "heel_strikes": sum(e.side == side and e.kind == "heel_strike" for e in self.events),
                "toe_offs": sum(e.side == side and e.kind == "toe_off" for e in self.events),
                "from_plates": sum(e.side == side and e.source == "plate" for e in self.events),
                "strides": len(mine),
                "stance_percent": [round(s.stance_percent, 2) for s in mine],
            }
        return out


def gait_cycles(result, variant: str = "mass_orthogonal", **event_options) -> GaitCycles:
    """Events, strides and the normalized joint curves of a pipeline `Result` (module
    docstring); `event_options` go to `gait_events`."""
    events = gait_events(result.t, result.points, result.ground, **event_options)
    found = strides(events)
    mass = result.subject.get("mass_kg")
    names = [d.name for d in result.model.topology.drivers]
    angles = None if result.angles is None else np.asarray(result.angles)  # the whole-body model's
    curves, units = {}, {}
    for side in result.sides:
        mine = [s for s in found if s.side == side]
        moments = result.joint_moments(variant, side)
        series = {}
        for joint, (_, extension_sign) in result.joints[side].items():
            series[MOMENTS[joint]] = (extension_sign * moments[joint], "N·m")
            if mass:
                series[MOMENTS[joint] + "_per_kg"] = (extension_sign * moments[joint] / mass, "N·m/kg")
            driver = f"{joint}_{side}_{ANGLES[joint]}"
            if angles is not None and driver in names:
                series[f"{joint}_{ANGLES[joint]}_angle"] = (np.degrees(angles[:, names.index(driver)]), "deg")
        units |= {variable: unit for variable, (_, unit) in series.items()}
        if mine:  # every variable of the side through one spline fit
            normalized = normalize(result.t, np.column_stack([y for y, _ in series.values()]), mine)
            curves |= {(side, v): normalized[..., i] for i, v in enumerate(series)}
    return GaitCycles(events, found, curves, units)
