"""Plain CSV tables and JSON summaries.

CSV: one header row of column names, each with its unit in brackets (`time [s]`,
`RHEE_x [mm]`; a bare name has no unit), then comma-separated rows; an empty field or `nan` is
NaN. JSON summaries hold plain numbers: NumPy scalars and arrays become floats and lists, and
NaN or infinity becomes `null`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from collections.abc import Mapping

import numpy as np

from .errors import DataFileError, TimeBaseError, UnitsError
from .trial import (
    MAX_FORCE,
    MAX_LENGTH,
    GroundReactions,
    MarkerTrial,
    Table,
    axis_vector,
    check_rate,
    check_values,
    check_whole_markers,
    length_scale,
    reactions_from_wrench,
    read_text,
)

__all__ = ["read_csv", "read_csv_markers", "read_csv_reactions", "table_rows", "write_csv", "write_json_summary"]

_HEAD = re.compile(r"^\s*(?P<name>.*?)\s*(\[(?P<unit>[^\]]*)\])?\s*$", re.DOTALL)


def read_csv(path) -> Table:
    """Read a CSV table with `name [unit]` headers.

    Refused with a `DataFileError` naming the file and the line: a file without data rows, a
    first line that holds numbers or empty or repeated names instead of the columns' names, rows
    of another width or not numeric, infinite values."""
    source = os.fspath(path)
    reader = csv.reader(io.StringIO(read_text(source), newline=""))
    rows, at = [], []  # at: the line each row ends on
    try:
        for r in reader:
            rows.append(r)
            at.append(reader.line_num)
    except csv.Error as e:
        raise DataFileError(f"{source}: line {reader.line_num + 1} is not CSV ({e}).") from None
    if not rows:
        raise DataFileError(f"{source}: empty file.")
    heads = [_HEAD.match(h) for h in rows[0]]
    names = tuple(m["name"] for m in heads)
    units = tuple(m["unit"].strip() if m["unit"] is not None else None for m in heads)
    bad = [n for n in names if not n or _number(n) or names.count(n) > 1 or not n.isprintable()]
    if bad:
        raise DataFileError(
            f"{source}: line 1 should name each column once in printable text (e.g. 'time [s]'), but holds "
            f"{bad[:3]}; is the header row missing or a name repeated?"
        )
    body = [(k, r) for k, r in zip(at[1:], rows[1:], strict=True) if any(x.strip() for x in r)]
    if not body:
        raise DataFileError(f"{source}: no data rows after the column names (line 1).")
    values = np.full((len(body), len(names)), np.nan)
    for i, (k, r) in enumerate(body):
        if len(r) != len(names):
            raise DataFileError(f"{source}: line {k} has {len(r)} fields, the header {len(names)}.")
        try:
            values[i] = [float(x) if x.strip() else np.nan for x in r]
        except ValueError as e:
            raise DataFileError(f"{source}: line {k} is not numeric: {e}.") from None
    check_values(values, names, source, what="column", limit=np.inf, unit="", row="line", numbers=[k for k, _ in body])
    return Table(names, units, values, source)


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


_TIME_UNITS = {None: 1.0, "s": 1.0, "ms": 1e-3}
#: Below this a time column's rate is no motion capture's or force plate's (Hz).
MIN_PLAUSIBLE_RATE = 10.0


def _clock(table: Table) -> tuple[np.ndarray, float]:
    """The `time` column in seconds (``[s]``, ``[ms]``) — finite, two rows or more, increasing
    by one step (within a tenth), at a rate of `MIN_PLAUSIBLE_RATE` or more — and its rate."""
    source = table.source
    unit = table.units[table.names.index("time")]
    t = table.column("time") * _TIME_UNITS[unit]
    check_values(t, ["time"], source, what="column", limit=np.inf, unit="s", nan=False, row="data row")
    back = np.flatnonzero(np.diff(t) <= 0)
    if t.size < 2 or back.size:
        raise TimeBaseError(
            f"{source}: the time column does not increase "
            + (f"(data rows {(back[:5] + 2).tolist()})." if back.size else "(it needs two rows or more).")
        )
    rate = check_rate((t.size - 1) / (t[-1] - t[0]), source, "the rate of the time column")
    if rate < MIN_PLAUSIBLE_RATE:
        in_ms = unit != "ms" and 1000 * rate >= MIN_PLAUSIBLE_RATE
        raise TimeBaseError(
            f"{source}: the time column ({t[0] / _TIME_UNITS[unit]:g}–{t[-1] / _TIME_UNITS[unit]:g} "
            f"{unit or 's'}) gives a rate of {rate:.3g} Hz, below any lab's {MIN_PLAUSIBLE_RATE:g} Hz; "
            + (
                f"the times look like milliseconds ({1000 * rate:g} Hz): label the column 'time [ms]'."
                if in_ms
                else "check the time column and its unit."
            )
        )
    off = np.flatnonzero(np.abs(t - t[0] - np.arange(t.size) / rate) > 0.1 / rate)
    if off.size:
        raise TimeBaseError(
            f"{source}: the time column is not sampled uniformly at {rate:g} Hz: data row {off[0] + 1} is at "
            f"{t[off[0]]:.6g} s instead of {t[0] + off[0] / rate:.6g} s; resample the file (or fix its time column)."
        )
    return t, rate


def table_rows(values, delimiter: str = ",") -> str:
    """The rows of `values` `(N, C)` as text, each value as ``%.12g`` (what `np.savetxt` writes,
    from Python floats: a sixth faster). Format a table once and give the text to `write_csv`
    and (with tabs) `write_sto` when both files hold it."""
    v = np.asarray(values, dtype=np.float64)
    row = delimiter.join(["%.12g"] * v.shape[1]) + "\n"
    return "".join([row % tuple(r) for r in v.tolist()])


def write_csv(path, table: Table, *, rows: str | None = None) -> None:
    """Write a `Table` as CSV with `name [unit]` headers; `rows`: its values already formatted
    (`table_rows`)."""
    head = [f"{n} [{u}]" if u else n for n, u in zip(table.names, table.units, strict=True)]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(head) + "\n")
        fh.write(table_rows(table.values) if rows is None else rows)


def read_csv_markers(path, *, units: str | None = None, up: str = "+y") -> MarkerTrial:
    """Markers from a CSV with a `time [s]` (or `[ms]`) column and `<name>_x`, `_y`, `_z` columns in one
    length unit (`[mm]`, `[m]`, `[cm]`; `units=` only when the header gives none); planar data
    may leave out every `_z` column (z = 0, the sagittal plane of `up="+y"` files). Besides
    `read_csv`'s refusals, a `DataFileError` names the file for: a time column that is missing,
    not in seconds or not uniformly increasing; missing or mixed units; a marker with only some
    coordinates; coordinates infinite or beyond a kilometre."""
    table = read_csv(path)
    source = table.source
    if "time" not in table.names or table.units[table.names.index("time")] not in _TIME_UNITS:
        raise DataFileError(f"{source}: needs a 'time [s]' (or 'time [ms]') column.")
    axes = [n for n in table.names if n[-2:] in ("_x", "_y", "_z")]
    markers = list(dict.fromkeys(n[:-2] for n in axes))
    if not markers:
        raise DataFileError(f"{source}: no '<marker>_x', '_y', '_z' columns; see MarkerTrial.to_table for the layout.")
    planar = not any(n.endswith("_z") for n in axes)  # 2D data: x, y of every marker, z = 0
    cols = []
    for m in markers:
        for c in "xy" if planar else "xyz":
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
    t, rate = _clock(table)
    positions = table.values[:, cols].reshape(t.size, len(markers), 2 if planar else 3) * scale
    if planar:
        positions = np.concatenate([positions, np.zeros_like(positions[..., :1])], axis=-1)
    check_whole_markers(positions, markers, source)
    check_values(positions, markers, source, what="marker", limit=MAX_LENGTH, unit="m")
    return MarkerTrial(tuple(markers), positions, t, rate, source, up.lower(), unit or units)


def read_csv_reactions(path, *, up: str = "+y", threshold: float = 20.0) -> list[GroundReactions]:
    """Ground reactions from a CSV as `GroundReactions.to_table` writes it: a `time [s]` column
    and, per plate or foot `<name>`, `<name>_force_x..z [N]`, `<name>_cop_x..z [m]` (empty or
    NaN outside contact) and `<name>_free_moment_x..z [N.m]`. The floor is at the lowest centre
    of pressure along `up`; frames below `threshold` N of vertical force are out of contact.
    Besides `read_csv_markers`' time and unit refusals: a force that is NaN, values infinite or
    absurd (beyond 10⁶ N, 10⁶ N·m, 1 km), a force reaching `threshold` without a centre of
    pressure."""
    table = read_csv(path)
    source = table.source
    if "time" not in table.names or table.units[table.names.index("time")] not in _TIME_UNITS:
        raise DataFileError(f"{source}: needs a 'time [s]' (or 'time [ms]') column.")
    t, rate = _clock(table)
    names = list(dict.fromkeys(n[: -len("_force_x")] for n in table.names if n.endswith("_force_x")))
    if not names:
        raise DataFileError(f"{source}: no '<name>_force_x' columns; see GroundReactions.to_table for the layout.")
    expected = {"force": "N", "cop": "m", "free_moment": "N.m"}
    limits = {"force": MAX_FORCE, "cop": MAX_LENGTH, "free_moment": MAX_FORCE}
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
            check_values(
                parts[what],
                cols,
                source,
                what="column",
                limit=limits[what],
                unit=unit,
                nan=what != "force",
                row="sample",
            )
        force, cop = parts["force"], parts["cop"]
        lost = np.flatnonzero((force @ u >= threshold) & np.isnan(cop).any(axis=1))
        if lost.size:
            raise DataFileError(
                f"{source}: {name} carries {force[lost[0]] @ u:.1f} N but has no centre of pressure at samples "
                f"{lost[0] + 1}–{lost[-1] + 1}; fill its _cop columns where the force reaches {threshold:g} N."
            )
        floor = float(np.nanmin(cop @ u)) if np.isfinite(cop).any() else 0.0
        moment = np.cross(np.nan_to_num(cop), force) + np.nan_to_num(parts["free_moment"])
        out.append(
            reactions_from_wrench(
                name, t, force, moment, up=up, floor=floor, threshold=threshold, source=source, rate=rate
            )
        )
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
