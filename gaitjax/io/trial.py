"""Data objects read from and written to files: marker trials, ground reactions, tables.

All arrays are float64 NumPy in SI units (m, s, N, N·m) in the file's own lab axes; `up`
records which signed axis of those axes points up (`"+z"` for most C3D labs, `"+y"` for
OpenSim). `to_lab` rotates into one of the two conventions downstream code uses:

- `up="y"`: x forward, y up, z right (OpenSim, and the gaitjax models);
- `up="z"`: x forward, y left, z up (ISB, most C3D labs).

**Ground reactions.** `GroundReactions` is the load the ground applies *to the body*, as a
force `F` through the centre of pressure `p` on the floor plane plus a free moment `τ u` about
the vertical `u`: the moment about the lab origin is `M₀ = p × F + τ u`. Given `F` and `M₀` the
floor plane `u·p = h` fixes `p` and `τ`. In a right-handed basis `(a, b, u)` (for z up: x, y, z),

    p_a = (h F_a − M_b) / F_u,    p_b = (M_a + h F_b) / F_u,    τ = M_u − p_a F_b + p_b F_a,

which for a plate at `h = 0` is the familiar COP = (−M_y, M_x) / F_z and T_z = M_z − x F_y + y F_x.
A frame is in contact when the vertical force `F_u` reaches the contact threshold; outside
contact the force and free moment are zero and the centre of pressure is NaN.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import DataFileError, MarkerError, TimeBaseError, UnitsError

__all__ = [
    "LENGTH_UNITS",
    "MAX_FORCE",
    "MAX_LENGTH",
    "MAX_RATE",
    "GroundReactions",
    "MarkerTrial",
    "Table",
    "axis_vector",
    "check_rate",
    "check_values",
    "check_whole_markers",
    "lab_rotation",
    "length_scale",
    "reactions_from_wrench",
    "read_text",
]

LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
#: Magnitudes no gait measurement reaches; beyond them a value is garbage or in the wrong unit.
MAX_LENGTH = 1e3  # m: a coordinate a kilometre from the lab origin
MAX_FORCE = 1e6  # N, and N·m for moments: a hundred tonnes on one plate
MAX_RATE = 1e6  # Hz


def read_text(source: str) -> str:
    """A UTF-8 text file's contents; a missing or undecodable file raises `DataFileError`."""
    if not os.path.isfile(source):
        raise DataFileError(f"{source}: no such file.")
    with open(source, "rb") as fh:
        raw = fh.read()
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        why = f"line {line} is not UTF-8 text ({e.reason} at byte {e.start}); is it a text file?"
        raise DataFileError(f"{source}: {why}") from None


def check_rate(rate, source: str, what: str) -> float:
    """A sampling rate in Hz; refuse one that is not finite, not positive or above `MAX_RATE`."""
    r = float(rate)
    if not (math.isfinite(r) and 0.0 < r <= MAX_RATE):
        raise TimeBaseError(
            f"{source}: {what} is {r:g} Hz; a sampling rate must be finite, positive and at most "
            f"{MAX_RATE:g} Hz. Fix the file's header (or its time column)."
        )
    return r


def check_whole_markers(positions, names, source: str, *, row: str = "frame", numbers=None) -> None:
    """Refuse a marker with only some of its three coordinates in a row of `positions`
    `(N, M, 3)`; the message names the marker and the `row` by `numbers` (default 1 … N)."""
    gaps = np.isnan(positions)
    partial = gaps.any(axis=2) & ~gaps.all(axis=2)
    if partial.any():
        i, m = np.argwhere(partial)[0]
        at = np.arange(1, len(positions) + 1) if numbers is None else np.asarray(numbers)
        raise DataFileError(
            f"{source}: marker {names[m]} has only some of its coordinates at {row} {at[i]}; "
            "leave all three empty for a missing marker."
        )


def check_values(
    values,
    names,
    source: str,
    *,
    what: str,
    limit: float,
    unit: str,
    nan: bool = True,
    row: str = "frame",
    numbers=None,
) -> None:
    """Refuse infinite values, magnitudes above `limit` and, unless `nan` (a missing sample),
    NaN in `values` `(N, C, ...)`; the message names column `names[c]` and the `row`s by
    `numbers` (`(N,)`, e.g. line numbers; by default 1 … N)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return
    flat = v.reshape(v.shape[0], v.shape[1] if v.ndim > 1 else 1, -1)
    with np.errstate(invalid="ignore"):
        bad = np.isinf(flat) | (np.abs(flat) > limit)
    if not nan:
        bad |= np.isnan(flat)
    cols = np.flatnonzero(bad.any(axis=(0, 2)))
    if cols.size:
        c = cols[0]
        rows = np.flatnonzero(bad[:, c].any(axis=1))
        shown = flat[rows[0], c][bad[rows[0], c]][0]
        at = np.arange(1, v.shape[0] + 1) if numbers is None else np.asarray(numbers)
        span = f"{row} {at[rows[0]]}" + (f"–{at[rows[-1]]} ({rows.size} {row}s)" if rows.size > 1 else "")
        value = f"{shown:g} {unit}".strip()
        bound = f" within ±{limit:g} {unit}" if math.isfinite(limit) else ""
        raise DataFileError(
            f"{source}: {what} {names[c]} is {value} at {span}; values must be finite{bound}"
            f"{'' if nan else ', not NaN'}. Check the file's units and scale"
            f"{', and leave missing samples empty' if nan else ''}."
        )


def length_scale(units: str | None, source: str, what: str) -> float:
    """Metres per file unit for a declared length unit; refuse missing or unknown units."""
    key = (units or "").strip().lower()
    if key not in LENGTH_UNITS:
        said = f"declares units {units!r}" if key else "declares no units"
        raise UnitsError(
            f"{source}: {what} {said}; expected one of {sorted(LENGTH_UNITS)}. "
            "Pass units='mm' (or 'm', 'cm'; gaitjax analyze: --units mm) to say what the file holds."
        )
    return LENGTH_UNITS[key]


def axis_vector(axis: str) -> np.ndarray:
    """Unit vector of a signed axis name: `"+z"`, `"-y"`, `"x"` (sign optional, `+` default)."""
    a = axis.strip().lower()
    sign = -1.0 if a.startswith("-") else 1.0
    name = a.lstrip("+-")
    if name not in ("x", "y", "z"):
        raise ValueError(f"axis {axis!r} is not one of x, y, z with an optional sign (e.g. '+z').")
    v = np.zeros(3)
    v["xyz".index(name)] = sign
    return v


def lab_rotation(up: str, forward: str, target: str) -> np.ndarray:
    """Rotation `R` (3×3, det +1) taking file-axes vectors `v` to target axes `R @ v`.

    **Arguments:**
    - `up`, `forward`: the file's signed up and forward (walking) axes, e.g. `"+z"`, `"+x"`.
    - `target`: `"y"` (x forward, y up, z right) or `"z"` (x forward, y left, z up).
    """
    u, f = axis_vector(up), axis_vector(forward)
    if abs(u @ f) > 0:
        raise ValueError(f"forward axis {forward!r} is not perpendicular to the up axis {up!r}.")
    if target == "y":
        rows = (f, u, np.cross(f, u))
    elif target == "z":
        rows = (f, np.cross(u, f), u)
    else:
        raise ValueError(f"target up axis {target!r}: use 'y' (OpenSim) or 'z' (ISB).")
    return np.array(rows)


def _up_basis(up: str) -> np.ndarray:
    """Rows `(a, b, u)`: a right-handed basis of lab axes whose third vector is the up axis."""
    u = axis_vector(up)
    k = int(np.argmax(np.abs(u)))
    e = np.eye(3)
    a, b = (e[(k + 1) % 3], e[(k + 2) % 3]) if u[k] > 0 else (e[(k + 2) % 3], e[(k + 1) % 3])
    return np.array([a, b, u])


def reactions_from_wrench(
    name: str,
    t,
    force,
    moment,
    *,
    up: str,
    floor: float,
    threshold: float,
    source: str = "",
    rate: float | None = None,
) -> GroundReactions:
    """Ground reactions from a wrench: force `(N, 3)` N and moment about the lab origin `(N, 3)`
    N·m, on the floor plane `up·p = floor` (m). See the module docstring for the formulas."""
    t = np.asarray(t, dtype=np.float64)
    force = np.asarray(force, dtype=np.float64)
    moment = np.asarray(moment, dtype=np.float64)
    basis = _up_basis(up)
    fa, fb, fu = (force @ basis.T).T
    ma, mb, mu = (moment @ basis.T).T
    contact = fu >= max(threshold, np.finfo(float).tiny)
    fu_c = np.where(contact, fu, 1.0)
    pa = (floor * fa - mb) / fu_c
    pb = (ma + floor * fb) / fu_c
    tau = mu - pa * fb + pb * fa
    cop = np.column_stack([pa, pb, np.full_like(pa, floor)]) @ basis
    cop[~contact] = np.nan
    free = np.where(contact, tau, 0.0)[:, None] * basis[2]
    return GroundReactions(
        name=name,
        t=t,
        force=np.where(contact[:, None], force, 0.0),
        cop=cop,
        free_moment=free,
        up=up,
        floor=float(floor),
        threshold=float(threshold),
        rate=float(rate) if rate is not None else _rate(t),
        source=source,
    )


def _rate(t: np.ndarray) -> float:
    return float((t.size - 1) / (t[-1] - t[0])) if t.size > 1 and t[-1] > t[0] else float("nan")


@dataclass(frozen=True, eq=False)
class MarkerTrial:
    """Marker trajectories. **Fields:** `names` (M,); `positions` `(T, M, 3)` m, NaN where a
    marker is missing; `t` `(T,)` s; `rate` Hz; `source` file; `up` the file's signed up axis;
    `units` the length unit the file declared; `descriptions` (M,) or empty; `subject` the
    subject measurements the file records, name → value in the file's units (a C3D's
    ``PROCESSING`` group: ``Bodymass`` kg, ``Height`` mm, ``LKneeWidth`` mm, …; zeros, which
    Plug-in Gait writes for what was not measured, left out)."""

    names: tuple[str, ...]
    positions: np.ndarray
    t: np.ndarray
    rate: float
    source: str
    up: str
    units: str
    descriptions: tuple[str, ...] = ()
    subject: dict[str, float] = field(default_factory=dict)

    def index(self, name: str) -> int:
        """Column of a marker; `MarkerError` if it is absent or appears more than once. A label
        the file repeats is named by its occurrence: ``"RKNE#2"`` is the second ``RKNE``."""
        label, _, k = name.rpartition("#")
        if label and k.isdigit() and name not in self.names:
            cols = [i for i, n in enumerate(self.names) if n == label]
            if not 1 <= int(k) <= len(cols):
                raise MarkerError(f"{self.source} has {len(cols)} marker(s) labelled {label!r}, not a #{k}.")
            return cols[int(k) - 1]
        cols = [i for i, n in enumerate(self.names) if n == name]
        if not cols:
            raise MarkerError(
                f"marker {name!r} is not in {self.source} ({len(self.names)} markers: {', '.join(self.names)})."
            )
        if len(cols) > 1:
            desc = [self.descriptions[i] if self.descriptions else "" for i in cols]
            raise MarkerError(
                f"marker {name!r} appears {len(cols)} times in {self.source} (columns "
                f"{cols}, described as {desc}); name one as {name}#1 … {name}#{len(cols)} (e.g. in the marker map)."
            )
        return cols[0]

    def marker(self, name: str) -> np.ndarray:
        """Trajectory `(T, 3)` m of one marker."""
        return self.positions[:, self.index(name)]

    def as_dict(self) -> dict[str, np.ndarray]:
        """Name → `(T, 3)` m, for markers whose name is unique in the trial."""
        unique = [n for n in self.names if self.names.count(n) == 1]
        return {n: self.marker(n) for n in unique}

    def to_lab(self, up: str = "y", forward: str = "+x") -> MarkerTrial:
        """The trial in the `up="y"` (OpenSim) or `up="z"` (ISB) convention; `forward` is the
        file's signed walking axis."""
        r = lab_rotation(self.up, forward, up)
        return replace(self, positions=self.positions @ r.T, up="+" + up)

    def to_table(self) -> Table:
        """Columns `time` (s) and `<marker>_x`, `_y`, `_z` (m)."""
        names = ["time"] + [f"{n}_{c}" for n in self.names for c in "xyz"]
        units = ["s"] + ["m"] * (3 * len(self.names))
        values = np.column_stack([self.t, self.positions.reshape(len(self.t), -1)])
        return Table(tuple(names), tuple(units), values, self.source)


@dataclass(frozen=True, eq=False)
class GroundReactions:
    """Load of the ground on the body through one plate or one foot, in the lab frame.

    **Fields:** `name` (`"plate 1"`, `"right"`); `t` `(N,)` s; `force` `(N, 3)` N; `cop`
    `(N, 3)` m, NaN outside contact; `free_moment` `(N, 3)` N·m along the vertical; `up` signed up
    axis; `floor` height of the floor plane along `up` (m); `threshold` contact threshold on the
    vertical force (N); `rate` Hz; `source` file. Force and free moment are zero outside contact.
    """

    name: str
    t: np.ndarray
    force: np.ndarray
    cop: np.ndarray
    free_moment: np.ndarray
    up: str
    floor: float
    threshold: float
    rate: float
    source: str = ""
    notes: tuple[str, ...] = field(default=())

    @property
    def contact(self) -> np.ndarray:
        """`(N,)` bool: frames where the vertical force reaches the threshold."""
        return np.isfinite(self.cop[:, 0])

    def moment(self, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Moment `(N, 3)` N·m of the reaction about a lab point (m), `(3,)` or `(N, 3)`."""
        arm = np.nan_to_num(self.cop - np.asarray(point, dtype=np.float64))
        return np.cross(arm, self.force) + self.free_moment

    def to_lab(self, up: str = "y", forward: str = "+x") -> GroundReactions:
        """The reactions in the `up="y"` (OpenSim) or `up="z"` (ISB) convention."""
        r = lab_rotation(self.up, forward, up)
        return replace(
            self,
            force=self.force @ r.T,
            cop=self.cop @ r.T,
            free_moment=self.free_moment @ r.T,
            up="+" + up,
        )

    def to_table(self) -> Table:
        """Columns `time` and `<name>_force_x..z` (N), `_cop_x..z` (m), `_free_moment_x..z` (N.m)."""
        pre = self.name.replace(" ", "_")
        names = ["time"]
        units = ["s"]
        for what, unit in (("force", "N"), ("cop", "m"), ("free_moment", "N.m")):
            names += [f"{pre}_{what}_{c}" for c in "xyz"]
            units += [unit] * 3
        values = np.column_stack([self.t, self.force, self.cop, self.free_moment])
        return Table(tuple(names), tuple(units), values, self.source)


@dataclass(frozen=True, eq=False)
class Table:
    """Named columns. **Fields:** `names` (C,); `units` (C,), `None` where unknown; `values`
    `(N, C)` float64; `source` file; `header` extra header entries (OpenSim storage files)."""

    names: tuple[str, ...]
    units: tuple[str | None, ...]
    values: np.ndarray
    source: str = ""
    header: tuple[tuple[str, str], ...] = ()

    def column(self, name: str) -> np.ndarray:
        """One column `(N,)`."""
        if name not in self.names:
            raise DataFileError(
                f"column {name!r} is not in {self.source or 'the table'} (columns: {', '.join(self.names)})."
            )
        return self.values[:, self.names.index(name)]
