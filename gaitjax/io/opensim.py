"""OpenSim storage files (`.sto`, `.mot`) and ground reactions with their ExternalLoads `.xml`.

A storage file has a header ended by `endheader` — the file's name on the first line, then
`version=1`, `nRows=` (data rows), `nColumns=` (columns including time), `inDegrees=yes|no` —
then a tab-separated line of column names starting with `time`, then the rows. OpenSim files are
SI (N, m, N·m, s; angles per `inDegrees`) and y-up.

A ground-reaction `.mot` gives each external force three column triples, named by the
ExternalLoads `.xml`: `<force_identifier>{x,y,z}` (N), `<point_identifier>{x,y,z}` (m) and
`<torque_identifier>{x,y,z}` (N·m), e.g. `ground_force_v`, `ground_force_p`, `ground_torque_`.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .errors import DataFileError, TimeBaseError
from .tables import table_rows
from .trial import MAX_FORCE, MAX_LENGTH, GroundReactions, Table, axis_vector, check_rate, check_values, read_text

__all__ = ["read_grf_mot", "read_sto", "write_grf_mot", "write_sto"]

BODIES = {"right": "calcn_r", "left": "calcn_l"}


def read_sto(path) -> Table:
    """Read an OpenSim `.sto`/`.mot` file into a `Table` (units unknown: `None`).

    Refused with a `DataFileError` naming the file and the line: no `endheader`; nRows or
    nColumns that are not whole numbers or disagree with the data; inDegrees other than yes/no;
    column names that are empty, repeated or do not start with `time`; rows of another width or
    not numeric; infinite values; a time that is missing or does not increase."""
    source = os.fspath(path)
    lines = read_text(source).splitlines()
    try:
        end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    except StopIteration:
        raise DataFileError(f"{source}: no 'endheader' line; not an OpenSim storage file.") from None
    header = []
    for i, ln in enumerate(lines[:end]):
        if "=" in ln:
            k, v = ln.split("=", 1)
            header.append((k.strip(), v.strip()))
        elif i == 0 and ln.strip():
            header.append(("name", ln.strip()))
    if end + 1 >= len(lines):
        raise DataFileError(f"{source}: no column names after 'endheader' (line {end + 1}).")
    names = tuple(n.strip() for n in lines[end + 1].split("\t") if n.strip())
    if not names or names[0] != "time" or len(set(names)) < len(names):
        repeated = sorted({n for n in names if names.count(n) > 1})
        raise DataFileError(
            f"{source}: line {end + 2} names the columns {list(names[:4])}{'…' if len(names) > 4 else ''}"
            + (f", repeating {repeated}" if repeated else "")
            + "; a storage file's tab-separated column names are distinct and start with 'time'."
        )
    at = [i + 1 for i in range(end + 2, len(lines)) if lines[i].strip()]  # line numbers of the rows
    body = [lines[k - 1].split() for k in at]
    bad = [k for k, r in zip(at, body, strict=True) if len(r) != len(names)]
    if bad:
        raise DataFileError(
            f"{source}: line {bad[0]} has {len(lines[bad[0] - 1].split())} values but line {end + 2} names "
            f"{len(names)} columns."
        )
    if not body:
        raise DataFileError(f"{source}: no data rows after the column names (line {end + 2}).")
    h = dict(header)
    for key, n in (("nRows", len(body)), ("nColumns", len(names))):
        if key in h and not (h[key].isdecimal() and int(h[key]) == n):
            raise DataFileError(f"{source}: header says {key}={h[key]} but the file has {n}.")
    if h.get("inDegrees", "no").lower() not in ("yes", "no"):
        raise DataFileError(f"{source}: header says inDegrees={h['inDegrees']}; use yes or no.")
    values = np.empty((len(body), len(names)))
    for i, (k, r) in enumerate(zip(at, body, strict=True)):
        try:
            values[i] = [float(x) for x in r]
        except ValueError as e:
            raise DataFileError(f"{source}: line {k} is not numeric ({e}).") from None
    check_values(values, names, source, what="column", limit=np.inf, unit="", row="line", numbers=at)
    check_values(values[:, 0], names, source, what="column", limit=np.inf, unit="s", nan=False, row="line", numbers=at)
    back = np.flatnonzero(np.diff(values[:, 0]) <= 0)
    if back.size:
        raise TimeBaseError(
            f"{source}: time does not increase at line {at[back[0] + 1]} ({values[back[0] + 1, 0]:g} s after "
            f"{values[back[0], 0]:g} s)" + (f" and {back.size - 1} more" if back.size > 1 else "") + "."
        )
    return Table(names, (None,) * len(names), values, source, tuple(header))


def write_sto(
    path, table: Table, *, name: str | None = None, in_degrees: bool = False, rows: str | None = None
) -> None:
    """Write a `Table` whose first column is `time` as an OpenSim storage file; `rows`: its
    values already formatted, tab-separated (`gaitjax.io.tables.table_rows`)."""
    if not table.names or table.names[0] != "time":
        raise DataFileError(f"{path}: the first column must be 'time', not {table.names[:1]}.")
    n, c = table.values.shape
    head = [
        name or Path(path).name,
        "version=1",
        f"nRows={n}",
        f"nColumns={c}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        "endheader",
        "\t".join(table.names),
    ]
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(head) + "\n")
        fh.write(table_rows(table.values, "\t") if rows is None else rows)


def _clock(t: np.ndarray, source: str) -> tuple[np.ndarray, float]:
    """Times (increasing) snapped to `t₀ + k / rate` when they are uniform to within rounding."""
    if t.size < 2:
        raise TimeBaseError(f"{source}: a single row has no sampling rate; ground reactions need two or more.")
    rate = check_rate((t.size - 1) / (t[-1] - t[0]), source, "the rate of the time column")
    grid = t[0] + np.arange(t.size) / rate
    return (grid if np.all(np.abs(t - grid) <= 0.1 / rate) else t), rate


def read_grf_mot(path, external_loads=None, *, threshold: float = 20.0, up: str = "+y") -> dict[str, GroundReactions]:
    """Read a ground-reaction `.mot` into per-foot `GroundReactions`, named by its `.xml`.

    **Arguments:**
    - `path`: the `.mot` file.
    - `external_loads`: its OpenSim ExternalLoads `.xml`; by default the same name with `.xml`.
    - `threshold`: contact threshold on the vertical force (N); outside contact the force and
      torque are zero and the centre of pressure NaN.
    - `up`: the file's signed vertical axis: OpenSim's ``"+y"`` unless the file was written in
      another lab's axes.

    **Returns:** ExternalForce name (e.g. `"right"`, `"left"`) → `GroundReactions`. Besides
    `read_sto`'s refusals: an `.xml` that is not well-formed or has no enabled, uniquely named
    ExternalForce with its three identifiers; columns it names that the `.mot` lacks; forces,
    points and torques that are NaN, infinite or absurd (beyond 10⁶ N, 10⁶ N·m, 1 km).
    """
    source = os.fspath(path)
    xml = Path(external_loads) if external_loads is not None else Path(source).with_suffix(".xml")
    if not xml.is_file():
        raise DataFileError(
            f"{source}: no ExternalLoads file {xml} says which columns act on which foot; pass external_loads=."
        )
    vertical = axis_vector(up)
    table = read_sto(source)
    t, rate = _clock(table.column("time"), source)
    try:
        forces = list(ET.parse(xml).getroot().iter("ExternalForce"))
    except ET.ParseError as e:
        raise DataFileError(f"{xml}: not a well-formed ExternalLoads XML file ({e}).") from None
    out = {}
    for ef in forces:
        if (ef.findtext("isDisabled") or "").strip().lower() == "true":
            continue
        name = ef.get("name")
        if not name or name in out:
            raise DataFileError(
                f"{xml}: an ExternalForce {'has no name' if not name else f'named {name!r} appears twice'}; give each "
                "foot's ExternalForce its own name=."
            )
        ids = [(ef.findtext(k) or "").strip() for k in ("force_identifier", "point_identifier", "torque_identifier")]
        if not all(ids):
            raise DataFileError(
                f"{xml}: ExternalForce {name!r} lacks a force_identifier, point_identifier or torque_identifier "
                f"(got {ids})."
            )
        cols = []
        for ident, limit, unit in zip(ids, (MAX_FORCE, MAX_LENGTH, MAX_FORCE), ("N", "m", "N·m"), strict=True):
            names = [f"{ident}{c}" for c in "xyz"]
            missing = [n for n in names if n not in table.names]
            if missing:
                raise DataFileError(f"{source}: columns {missing} named by {xml} are not in the file.")
            cols.append(np.column_stack([table.column(n) for n in names]))
            check_values(cols[-1], names, source, what="column", limit=limit, unit=unit, nan=False, row="data row")
        force, cop, torque = cols
        on = force @ vertical >= threshold
        body = (ef.findtext("applied_to_body") or "").strip()
        out[name] = GroundReactions(
            name=name,
            t=t,
            force=np.where(on[:, None], force, 0.0),
            cop=np.where(on[:, None], cop, np.nan),
            free_moment=np.where(on[:, None], torque, 0.0),
            up=up,
            floor=float(np.median(cop[on] @ vertical)) if on.any() else 0.0,
            threshold=float(threshold),
            rate=rate,
            source=source,
            notes=(f"applied to {body}",) if body else (),
        )
    if not out:
        raise DataFileError(f"{xml}: no enabled ExternalForce entries.")
    return out


def write_grf_mot(path, feet: Mapping[str, GroundReactions], *, bodies: Mapping[str, str] = BODIES) -> Path:
    """Write per-foot reactions (y up, one clock) as an OpenSim `.mot` plus its ExternalLoads
    `.xml` (same name); the first foot's columns are `ground_*`, the next `1_ground_*`, …
    A centre of pressure outside contact (NaN) is written as 0 with zero force.

    **Returns:** the path of the `.xml`.
    """
    path = Path(path)
    sides = list(feet)
    ref = feet[sides[0]]
    names, cols = ["time"], [ref.t]
    root = ET.Element("OpenSimDocument", Version="40000")
    loads = ET.SubElement(root, "ExternalLoads", name="external_loads")
    objects = ET.SubElement(loads, "objects")
    for i, s in enumerate(sides):
        gr = feet[s]
        if gr.up != "+y":
            raise DataFileError(f"{path}: {s} reactions have up axis {gr.up}; OpenSim is y-up, use to_lab(up='y').")
        if gr.t.shape != ref.t.shape or not np.allclose(gr.t, ref.t):
            raise TimeBaseError(f"{path}: {s} and {sides[0]} reactions are on different clocks; resample first.")
        if s not in bodies:
            raise DataFileError(f"{path}: no body for side {s!r}; pass bodies={{{s!r}: 'calcn_…'}}.")
        pre = "ground_" if i == 0 else f"{i}_ground_"
        ids = (f"{pre}force_v", f"{pre}force_p", f"{pre}torque_")
        for ident, x in zip(ids, (gr.force, np.nan_to_num(gr.cop), gr.free_moment), strict=True):
            names += [f"{ident}{c}" for c in "xyz"]
            cols += list(x.T)
        ef = ET.SubElement(objects, "ExternalForce", name=s)
        for tag, text in (
            ("applied_to_body", bodies[s]),
            ("force_expressed_in_body", "ground"),
            ("point_expressed_in_body", "ground"),
            ("force_identifier", ids[0]),
            ("point_identifier", ids[1]),
            ("torque_identifier", ids[2]),
        ):
            ET.SubElement(ef, tag).text = text
    ET.SubElement(loads, "groups")
    ET.SubElement(loads, "datafile").text = path.name
    write_sto(path, Table(tuple(names), (None,) * len(names), np.column_stack(cols)))
    xml = path.with_suffix(".xml")
    ET.indent(root)
    ET.ElementTree(root).write(xml, encoding="UTF-8", xml_declaration=True)
    return xml
