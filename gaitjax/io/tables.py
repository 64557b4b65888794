"""Plain CSV tables and JSON summaries.

CSV: one header row of column names, each with its unit in brackets (`time [s]`,
`RHEE_x [mm]`; a bare name has no unit), then comma-separated rows; an empty field or `nan` is
NaN. JSON summaries hold plain numbers: NumPy scalars and arrays become floats and lists, and
NaN or infinity becomes `null`.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from collections.abc import Mapping

import numpy as np

from .errors import DataFileError, TimeBaseError, UnitsError
from .trial import GroundReactions, MarkerTrial, Table, axis_vector, length_scale, reactions_from_wrench

__all__ = ["read_csv", "read_csv_markers", "read_csv_reactions", "write_csv", "write_json_summary"]

_HEAD = re.compile(r"^\s*(?P<name>.*?)\s*(\[(?P<unit>[^\]]*)\])?\s*$")


def read_csv(path) -> Table:
    """Read a CSV table with `name [unit]` headers."""
    source = os.fspath(path)
    with open(source, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise DataFileError(f"{source}: empty file.")
    heads = [_HEAD.match(h) for h in rows[0]]
    names = tuple(m["name"] for m in heads)
    units = tuple(m["unit"].strip() if m["unit"] is not None else None for m in heads)
    body = [r for r in rows[1:] if any(x.strip() for x in r)]
    values = np.full((len(body), len(names)), np.nan)
    for i, r in enumerate(body):
        if len(r) != len(names):
            raise DataFileError(f"{source}: row {i + 2} has {len(r)} fields, the header {len(names)}.")
        try:
            values[i] = [float(x) if x.strip() else np.nan for x in r]
        except ValueError as e:
            raise DataFileError(f"{source}: row {i + 2} is not numeric: {e}.") from None
    return Table(names, units, values, source)


def write_csv(path, table: Table) -> None:
    """Write a `Table` as CSV with `name [unit]` headers."""
    head = [f"{n} [{u}]" if u else n for n, u in zip(table.names, table.units, strict=True)]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(head) + "\n")
        np.savetxt(fh, table.values, fmt="%.12g", delimiter=",")


def read_csv_markers(path, *, units: str | None = None, up: str = "+y") -> MarkerTrial:
    """Markers from a CSV with a `time [s]` column and `<name>_x`, `_y`, `_z` columns in one
    length unit (`[mm]`, `[m]`, `[cm]`; `units=` only when the header gives none)."""
    table = read_csv(path)
    source = table.source
    if "time" not in table.names or table.units[table.names.index("time")] not in (None, "s"):
        raise DataFileError(f"{source}: needs a 'time [s]' column.")
    axes = [n for n in table.names if n[-2:] in ("_x", "_y", "_z")]
    markers = list(dict.fromkeys(n[:-2] for n in axes))
    cols = []
    for m in markers:
        for c in "xyz":
            if f"{m}_{c}" not in table.names:
                raise DataFileError(f"{source}: marker {m!r} has no column {m}_{c}.")
            cols.append(table.names.index(f"{m}_{c}"))
    declared = {table.units[i] for i in cols}
    if len(declared - {None}) > 1:
        raise DataFileError(f"{source}: marker columns mix units {sorted(declared - {None})}; use one.")
    unit = next(iter(declared - {None}), None)
    if None in declared and unit is not None:
        bare = [table.names[i] for i in cols if table.units[i] is None]
        raise DataFileError(f"{source}: columns {bare[:3]}… have no unit while others are [{unit}].")
    if unit and units and unit.lower() != units.lower():
        raise DataFileError(f"{source}: columns are in [{unit}] but units={units!r} was passed.")
    scale = length_scale(unit or units, source, f"marker columns (e.g. {table.names[cols[0]]})")
    t = table.column("time")
    steps = np.diff(t)
    if t.size < 2 or np.any(steps <= 0):
        raise TimeBaseError(f"{source}: the time column does not increase (rows {np.flatnonzero(steps <= 0)[:5] + 2}).")
    rate = float((t.size - 1) / (t[-1] - t[0]))
    positions = table.values[:, cols].reshape(t.size, len(markers), 3) * scale
    return MarkerTrial(tuple(markers), positions, t, rate, source, up.lower(), unit or units)


def read_csv_reactions(path, *, up: str = "+y", threshold: float = 20.0) -> list[GroundReactions]:
    """Ground reactions from a CSV as `GroundReactions.to_table` writes it: a `time [s]` column
    and, per plate or foot `<name>`, `<name>_force_x..z [N]`, `<name>_cop_x..z [m]` (empty or
    NaN outside contact) and `<name>_free_moment_x..z [N.m]`. The floor is at the lowest centre
    of pressure along `up`; frames below `threshold` N of vertical force are out of contact."""
    table = read_csv(path)
    source = table.source
    if "time" not in table.names:
        raise DataFileError(f"{source}: needs a 'time [s]' column.")
    t = table.column("time")
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise TimeBaseError(f"{source}: the time column does not increase.")
    names = list(dict.fromkeys(n[: -len("_force_x")] for n in table.names if n.endswith("_force_x")))
    if not names:
        raise DataFileError(f"{source}: no '<name>_force_x' columns; see GroundReactions.to_table for the layout.")
    expected = {"force": "N", "cop": "m", "free_moment": "N.m"}
    u = axis_vector(up)
    out = []
    for name in names:
        parts = {}
        for what, unit in expected.items():
            cols = [f"{name}_{what}_{c}" for c in "xyz"]
            missing = [c for c in cols if c not in table.names]
            if missing:
                raise DataFileError(f"{source}: plate {name!r} lacks column(s) {missing}.")
            units = {table.units[table.names.index(c)] for c in cols}
            if units - {unit, unit.replace(".", "·")}:
                raise UnitsError(f"{source}: {name} {what} columns are in {sorted(map(str, units))}; expected [{unit}]")
            parts[what] = np.column_stack([table.column(c) for c in cols])
        force, cop = parts["force"], parts["cop"]
        floor = float(np.nanmin(cop @ u)) if np.isfinite(cop).any() else 0.0
        moment = np.cross(np.nan_to_num(cop), force) + np.nan_to_num(parts["free_moment"])
        rate = float((t.size - 1) / (t[-1] - t[0]))
        out.append(reactions_from_wrench(name, t, force, moment, up=up, floor=floor, threshold=threshold,
                                         source=source, rate=rate))  # fmt: skip
    return out


def _plain(x):
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (str, bool)) or x is None:
        return x
    if isinstance(x, (np.ndarray, list, tuple)):
        return [_plain(v) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    raise DataFileError(f"cannot write {type(x).__name__} to a JSON summary; use numbers, strings, lists, dicts.")


def write_json_summary(path, summary: Mapping) -> None:
    """Write a mapping of numbers, strings, lists and arrays as JSON (NaN → `null`)."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(_plain(summary), fh, indent=2, allow_nan=False)
        fh.write("\n")
