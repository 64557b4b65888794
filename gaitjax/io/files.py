"""A trial's files by their type: markers from ``.c3d``, ``.trc`` or ``.csv``; ground reactions
from ``.c3d`` (its plates), OpenSim ``.mot`` (with its ExternalLoads ``.xml``) or ``.csv``."""

from __future__ import annotations

from .c3d import read_c3d
from .opensim import read_grf_mot
from .tables import read_csv_markers, read_csv_reactions
from .trc import read_trc
from .trial import GroundReactions, MarkerTrial

__all__ = ["read_forces", "read_markers"]


def read_markers(path, up: str | None = None, units: str | None = None) -> MarkerTrial:
    """The markers of `path`; `up` (``"y"`` or ``"z"``) is the file's vertical axis (C3D: read
    from the file unless given; TRC and CSV: ``y`` unless given); `units` (``"mm"``, ``"cm"``,
    ``"m"``) the length unit of a file whose header declares none."""
    path = str(path)
    ext = path.lower().rsplit(".", 1)[-1]
    signed = None if up is None else "+" + up.lstrip("+")
    if ext == "c3d":
        return read_c3d(path, up=signed, units=units).markers
    if ext == "trc":
        return read_trc(path, units=units, up=signed or "+y")
    if ext == "csv":
        return read_csv_markers(path, units=units, up=signed or "+y")
    raise ValueError(f"{path}: unknown marker file type .{ext}; give a .c3d, .trc or .csv file")


def read_forces(path, up: str | None = None) -> list[GroundReactions]:
    """The ground reactions of every plate in `path`; `up` as in `read_markers` (C3D: read from
    the file unless given; OpenSim ``.mot``: ``y``, OpenSim's, unless given; CSV: ``y`` unless
    given)."""
    path = str(path)
    ext = path.lower().rsplit(".", 1)[-1]
    signed = None if up is None else "+" + up.lstrip("+")
    if ext == "c3d":
        return [p.reactions for p in read_c3d(path, up=signed).plates]
    if ext == "mot":
        return list(read_grf_mot(path, up=signed or "+y").values())
    if ext == "csv":
        return read_csv_reactions(path, up=signed or "+y")
    raise ValueError(f"{path}: unknown force file type .{ext}; give a .c3d, .mot or .csv file")
