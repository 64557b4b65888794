"""TRC marker files (tab-separated; the format OpenSim and Motion Analysis write).

Header: line 1 `PathFileType 4 (X/Y/Z) <name>`; lines 2–3 keys and values (DataRate,
CameraRate, NumFrames, NumMarkers, Units, OrigDataRate, OrigDataStartFrame, OrigNumFrames);
line 4 `Frame# Time` and the marker names, each over three columns; line 5 `X1 Y1 Z1 …`. Rows
follow (a blank line may come first), each with `2 + 3 × NumMarkers` fields (empty ones after
them are ignored); an empty field (or `nan`) is a missing coordinate, and a marker is missing
with all three or none.
"""

from __future__ import annotations

import os

import numpy as np

from .errors import DataFileError, TimeBaseError
from .trial import MAX_LENGTH, MarkerTrial, check_rate, check_values, check_whole_markers, length_scale

__all__ = ["read_trc"]


def read_trc(path, *, units: str | None = None, up: str = "+y") -> MarkerTrial:
    """Read a TRC file into metres.

    **Arguments:**
    - `path`: the file.
    - `units`: the length unit, only if the header has none (`"mm"`, `"m"`, `"cm"`).
    - `up`: the lab's signed up axis, which TRC files do not record (OpenSim data: `"+y"`).

    **Returns:** a `MarkerTrial`; times are `t₀ + k / DataRate`, checked against the Time column.
    A header without a positive DataRate, NumFrames or NumMarkers, rows that are not NumFrames or
    not `2 + 3 × NumMarkers` fields wide, a missing or irregular Time, markers with only some
    coordinates, and infinite or absurd coordinates (beyond a kilometre) raise a `DataFileError`
    naming the file and the line.
    """
    source = os.fspath(path)
    if not os.path.isfile(source):
        raise DataFileError(f"{source}: no such file.")
    with open(source, encoding="utf-8", errors="replace") as fh:
        lines = fh.read().splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise DataFileError(f"{source}: not a TRC file (line 1 should start with 'PathFileType').")
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    head = {k.strip(): v.strip() for k, v in zip(keys, vals, strict=False)}
    declared = head.get("Units") or None
    if declared and units and declared.lower() != units.lower():
        raise DataFileError(f"{source}: header says Units={declared} but units={units!r} was passed.")
    scale = length_scale(declared or units, source, "the header (Units)")
    try:
        rate = float(head["DataRate"])
        n_frames, n_markers = int(head["NumFrames"]), int(head["NumMarkers"])
    except (KeyError, ValueError) as e:
        raise DataFileError(f"{source}: header line 3 lacks DataRate, NumFrames or NumMarkers ({e}).") from None
    rate = check_rate(rate, source, "DataRate (header line 3)")
    if n_frames < 1 or n_markers < 1:
        raise DataFileError(
            f"{source}: header line 3 says NumFrames={n_frames} and NumMarkers={n_markers}; a TRC file holds at "
            "least one frame of one marker."
        )
    names = [n.strip() for n in lines[3].split("\t")[2:] if n.strip()]
    if len(names) != n_markers:
        raise DataFileError(f"{source}: header says NumMarkers={n_markers} but line 4 names {len(names)} markers.")
    at = [i + 1 for i in range(5, len(lines)) if lines[i].strip()]  # line numbers of the rows
    if len(at) != n_frames:
        raise DataFileError(
            f"{source}: header says NumFrames={n_frames} but the file has {len(at)} rows; a truncated file or a "
            "wrong header."
        )
    width = 2 + 3 * n_markers
    data = np.empty((n_frames, width))
    for i, k in enumerate(at):
        r = lines[k - 1].split("\t")
        if len(r) < width or any(x.strip() for x in r[width:]):
            raise DataFileError(
                f"{source}: line {k} has {len(r)} fields; NumMarkers={n_markers} needs {width} (Frame#, Time and "
                "X, Y, Z per marker), so a column is missing or extra."
            )
        try:
            data[i] = [float(x) if x.strip() else np.nan for x in r[:width]]
        except ValueError as e:
            raise DataFileError(f"{source}: line {k} (frame {r[0]}) is not numeric: {e}.") from None
    check_values(data[:, 1], ["Time"], source, what="column", limit=np.inf, unit="s", nan=False, row="line", numbers=at)
    t0 = data[0, 1]
    t = t0 + np.arange(n_frames) / rate
    off = np.flatnonzero(np.abs(data[:, 1] - t) > 0.1 / rate)
    if off.size:
        raise TimeBaseError(
            f"{source}: the Time column disagrees with DataRate={rate:g} Hz at frames {off[0] + 1}–{off[-1] + 1} "
            f"(e.g. {data[off[0], 1]:.6g} s instead of {t[off[0]]:.6g} s); fix the header or the times."
        )
    positions = data[:, 2:].reshape(n_frames, n_markers, 3) * scale
    check_whole_markers(positions, names, source, row="line", numbers=at)
    check_values(positions, names, source, what="marker", limit=MAX_LENGTH, unit="m", row="line", numbers=at)
    return MarkerTrial(tuple(names), positions, t, rate, source, up.lower(), declared or units)
