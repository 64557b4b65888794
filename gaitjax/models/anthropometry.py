"""Segment inertial parameters scaled to a subject: de Leva (1996), Table 4, males.

Source: P. de Leva, "Adjustments to Zatsiorsky–Seluyanov's segment inertia parameters",
*J. Biomechanics* 29(9):1223–1230, 1996, Table 4 (males; reference stature 1741 mm, mass
73.0 kg). For each segment it gives, between two named endpoints, the mean length, the mass as a
percentage of body mass, the centre of mass as a percentage of the length from the first
endpoint, and the sagittal, transverse and longitudinal radii of gyration about the centre of
mass as percentages of the length.

Scaling (how lengths follow from height):

- every length is the table's mean length times ``height / 1.741 m`` (geometric similarity);
- every mass is the table's percentage times the subject's mass;
- the centre of mass lies on the segment axis at the table's percentage of the (scaled or
  measured) length; each radius of gyration is the table's percentage of that length, so a
  principal moment is ``I = m (r L)²``.

Axes: the *longitudinal* radius is about the segment axis (first endpoint → second); the
*sagittal* radius is about the antero-posterior axis and the *transverse* radius about the
medio-lateral axis (de Leva's sagittal and transverse axes). In the lab frame of a standing
subject (x forward, y up, z right) a vertical segment therefore has ``I = diag(m (r_sag L)²,
m (r_long L)², m (r_trans L)²)``.

Overrides from direct measurements (`load_overrides`): a TOML table per segment, e.g.

```toml
[segments.thigh_r]     # measured parameters replace the table's
length = 0.43          # m, between the segment's two points
mass = 9.5             # kg
com = 0.42             # fraction of the length from the segment's first (proximal) point
inertia = [0.16, 0.03, 0.16]   # kg m², principal moments about the COM: x, y, z of the
                               # standing reference pose (x forward, y up, z right); one
                               # number: the medio-lateral (z) moment only, as planar data give
```
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

__all__ = [
    "AnthropometryError",
    "TableRow",
    "DE_LEVA_MALE",
    "STATURE",
    "SegmentOverride",
    "check_subject",
    "load_overrides",
    "scaled_length",
    "part_inertia",
]

STATURE = 1.741  # m, de Leva's reference stature (males)
HEIGHT_RANGE = (0.5, 2.5)  # m: outside this a height is a unit error or a typo
MASS_RANGE = (10.0, 300.0)  # kg


class AnthropometryError(ValueError):
    """Bad subject data or overrides: the message names what, where and how to fix it."""


@dataclass(frozen=True)
class TableRow:
    """One row of de Leva (1996) Table 4 (males). Lengths in mm; the rest in % (of body mass
    or of the segment length)."""

    endpoints: str
    length: float
    mass: float
    com: float
    r_sag: float
    r_trans: float
    r_long: float


#: de Leva (1996), J. Biomech. 29:1223, Table 4, males (p. 1228). Endpoints: VERT vertex,
#: CERV cervicale (C7), XYPH xiphion, OMPH omphalion, MIDH mid-point of the hip joint centres,
#: SJC/EJC/WJC shoulder/elbow/wrist joint centres, MET3 3rd metacarpale, HJC/KJC hip/knee joint
#: centres, LMAL lateral malleolus, HEEL heel, TTIP tip of the longest toe.
DE_LEVA_MALE: dict[str, TableRow] = {
    "head": TableRow("VERT–CERV", 242.9, 6.94, 50.02, 30.3, 31.5, 26.1),
    "upper_trunk": TableRow("CERV–XYPH", 242.1, 15.96, 50.66, 50.5, 32.0, 46.5),
    "middle_trunk": TableRow("XYPH–OMPH", 215.5, 16.33, 45.02, 48.2, 38.3, 46.8),
    "lower_trunk": TableRow("OMPH–MIDH", 145.7, 11.17, 61.15, 61.5, 55.1, 58.7),
    "upper_arm": TableRow("SJC–EJC", 281.7, 2.71, 57.72, 28.5, 26.9, 15.8),
    "forearm": TableRow("EJC–WJC", 268.9, 1.62, 45.74, 27.6, 26.5, 12.1),
    "hand": TableRow("WJC–MET3", 86.2, 0.61, 79.00, 62.8, 51.3, 40.1),
    "thigh": TableRow("HJC–KJC", 422.2, 14.16, 40.95, 32.9, 32.9, 14.9),
    "shank": TableRow("KJC–LMAL", 434.0, 4.33, 44.59, 25.5, 24.9, 10.3),
    "foot": TableRow("HEEL–TTIP", 258.1, 1.37, 44.15, 25.7, 24.5, 12.4),
}


@dataclass(frozen=True)
class SegmentOverride:
    """Directly measured properties of one segment (``None``: from the table)."""

    length: float | None = None
    mass: float | None = None
    com: float | None = None  # fraction of the length from the first point
    inertia: float | tuple[float, float, float] | None = None  # one number: about z only


def check_subject(height: float, mass: float) -> None:
    """Refuse a height (m) or mass (kg) that is not positive or not humanly plausible."""
    for what, value, (lo, hi), unit, hint in (
        ("height", height, HEIGHT_RANGE, "m", "give it in metres (e.g. 1.70, not 170)"),
        ("mass", mass, MASS_RANGE, "kg", "give it in kilograms (e.g. 70.0)"),
    ):
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise AnthropometryError(f"subject {what} must be a finite number in {unit}, got {value!r}")
        if value <= 0:
            raise AnthropometryError(f"subject {what} must be positive, got {value:g} {unit}")
        if not lo <= value <= hi:
            raise AnthropometryError(
                f"subject {what} {value:g} {unit} is outside the plausible range {lo:g}–{hi:g} {unit}; {hint}"
            )


def scaled_length(part: str, height: float) -> float:
    """The table length of `part` (m) scaled to `height` (m)."""
    return DE_LEVA_MALE[part].length * 1e-3 * height / STATURE


def part_inertia(part: str, mass: float, length: float, axis: np.ndarray, ap: np.ndarray):
    """Mass (kg), COM offset along the axis (m from the first endpoint) and inertia tensor about
    the COM (kg m², in the frame of `axis` and `ap`) of table `part` for a subject of `mass`,
    segment length `length` (m), unit longitudinal `axis` and unit antero-posterior `ap`."""
    row = DE_LEVA_MALE[part]
    m = row.mass * 1e-2 * mass
    ml = np.cross(ap, axis)  # right-handed (ap, axis, ml) — the lab's (x, y, z) when standing
    ml = ml / np.linalg.norm(ml)
    moments = m * (np.array([row.r_sag, row.r_long, row.r_trans]) * 1e-2 * length) ** 2
    E = np.stack([ap, axis, ml], axis=1)
    return m, row.com * 1e-2 * length, E @ np.diag(moments) @ E.T


def load_overrides(source: str | Path | Mapping, segments) -> dict[str, SegmentOverride]:
    """Per-segment overrides from a TOML file (path) or the same structure already parsed: a
    ``segments`` table holding one table per segment (see the module docstring).

    `segments`: the model's segment names. Raises `AnthropometryError` for a file that is not
    UTF-8 TOML, an unknown segment or key, or a value out of range (finite positive numbers no
    larger than a whole subject's: length ≤ 2.5 m, mass ≤ 300 kg, inertia ≤ 300 kg × (2.5 m)²;
    `com` a fraction in [0, 1]; `inertia` one or three numbers)."""
    if isinstance(source, Mapping):
        data, where = source, "overrides"
    else:
        path = Path(source)
        if not path.is_file():
            raise AnthropometryError(f"segment overrides file {str(path)!r} does not exist")
        where = str(path)
        raw = path.read_bytes()
        try:
            data = tomllib.loads(raw.decode("utf-8"))
        except UnicodeDecodeError as e:
            line = raw[: e.start].count(b"\n") + 1
            raise AnthropometryError(f"{where}: not valid TOML (line {line} is not UTF-8 text: {e.reason})") from None
        except tomllib.TOMLDecodeError as e:
            raise AnthropometryError(f"{where}: not valid TOML ({e})") from None
        except RecursionError:
            raise AnthropometryError(f"{where}: not valid TOML (arrays or tables nested too deeply)") from None
    if set(data) != {"segments"} or not isinstance(data["segments"], Mapping) or not data["segments"]:
        raise AnthropometryError(
            f"{where}: expected only [segments.<name>] tables (e.g. [segments.thigh_r]), got top-level "
            f"keys {sorted(data)}"
        )
    out = {}
    known = list(segments)
    for seg, table in data["segments"].items():
        if seg not in known:
            raise AnthropometryError(f"{where}: unknown segment [{seg}]; the model's segments are {known}")
        if not isinstance(table, Mapping):
            raise AnthropometryError(f"{where}: [{seg}] must be a table of length/mass/com/inertia")
        bad = set(table) - {"length", "mass", "com", "inertia"}
        if bad or not table:
            raise AnthropometryError(
                f"{where}: [{seg}] has unknown keys {sorted(bad)}; allowed: length, mass, com, inertia"
                if bad
                else f"{where}: [{seg}] is empty; give its length, mass, com or inertia, or leave it out"
            )
        values = {}
        for key, v in table.items():
            if key == "inertia":
                if _positive(v, key):
                    values[key] = float(v)
                    continue
                ok = isinstance(v, list) and len(v) == 3 and all(_positive(x, key) for x in v)
                if not ok:
                    raise AnthropometryError(
                        f"{where}: [{seg}] inertia must be one positive number (about the medio-lateral "
                        f"axis) or three (kg m², each at most {_LARGEST[key]:g}), got {v!r}"
                    )
                values[key] = tuple(float(x) for x in v)
            elif key == "com":
                if not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v <= 1.0):
                    raise AnthropometryError(
                        f"{where}: [{seg}] com is the fraction of the length from the proximal point, "
                        f"in [0, 1]; got {v!r}"
                    )
                values[key] = float(v)
            else:
                if not _positive(v, key):
                    unit = "m" if key == "length" else "kg"
                    raise AnthropometryError(
                        f"{where}: [{seg}] {key} must be a positive number of {unit}, at most {_LARGEST[key]:g} "
                        f"(a whole subject's), got {v!r}"
                    )
                values[key] = float(v)
        out[seg] = SegmentOverride(**values)
    return out


#: The largest override of each kind: a whole subject's length, mass and moment of inertia.
_LARGEST = {"length": HEIGHT_RANGE[1], "mass": MASS_RANGE[1], "inertia": MASS_RANGE[1] * HEIGHT_RANGE[1] ** 2}


def _positive(x, key: str) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and 0 < x <= _LARGEST[key]
