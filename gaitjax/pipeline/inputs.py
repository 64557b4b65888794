"""A lab trial's files as `gaitjax analyze` and `gaitjax batch` read them: the marker map first
(its `up` is the default vertical axis of files that do not record one), then the markers, the
plates, the static and range-of-motion trials, in one lab's axes, and the model the map is for
(docs/method.md §15)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

from ..io import GroundReactions, MarkerTrial, read_forces, read_markers
from ..io.errors import TimeBaseError
from ..landmarks import MarkerMap, guess_marker_map, load_marker_map
from .subject import default_model

__all__ = ["LabFiles", "read_lab_files"]


class LabFiles(NamedTuple):
    """What `read_lab_files` read: `markers`, `plates`, `static` and `hip_trial` (or ``None``),
    the `marker_map`, the `model` and why it is that one (`notes`)."""

    markers: MarkerTrial
    plates: list[GroundReactions]
    static: MarkerTrial | None
    hip_trial: MarkerTrial | None
    marker_map: MarkerMap
    model: str
    notes: tuple[str, ...]


def read_lab_files(
    markers,
    forces,
    *,
    static=None,
    hip_trial=None,
    marker_map=None,
    model: str | None = None,
    up: str | None = None,
    units: str | None = None,
) -> LabFiles:
    """Read a trial's files (paths; `marker_map` a bundled map's name or a TOML path, else
    guessed from the marker names).

    The vertical axis of each file: `up` (``"y"``, ``"z"``) when given; else the file's own
    (a C3D's POINT:Y_SCREEN or plates); else, for TRC and CSV markers, the marker map's `up`,
    then y; an OpenSim ``.mot``'s is y, a force CSV's the markers'. Markers and plates in
    different axes are refused. `units`: the length unit of marker files whose header has none.
    `model`: a `MODELS` name, else the map's (`default_model`)."""
    chosen = load_marker_map(marker_map) if marker_map else None
    map_up = _map_up(chosen) if chosen is not None else None

    def trial(path) -> MarkerTrial:
        m = read_markers(path, up, units)
        own = up is not None or Path(str(path)).suffix.lower() == ".c3d"
        return m if own or not map_up else replace(m, up=map_up)

    lab = trial(markers)
    if chosen is None:
        chosen = guess_marker_map(lab)
        map_up = _map_up(chosen)
        if map_up and up is None and Path(str(markers)).suffix.lower() != ".c3d":
            lab = replace(lab, up=map_up)
    notes = []
    if up is None and Path(str(markers)).suffix.lower() != ".c3d":
        notes.append(
            f"vertical axis {lab.up} of {lab.source}: "
            + (f"the up of {chosen.source}" if map_up else "the default of TRC and CSV files")
            + " (--up y|z says otherwise)"
        )
    csv_forces = Path(str(forces)).suffix.lower() == ".csv"
    plates = read_forces(forces, up or (lab.up if csv_forces else None))
    for p in plates:
        if p.up != lab.up:
            raise TimeBaseError(
                f"{p.source}: {p.name}'s vertical axis is {p.up} but that of {lab.source} is {lab.up}; the two "
                "files must share one lab's axes: pass --up with the vertical axis of both"
            )
    static_trial = trial(static) if static else None
    hips = trial(hip_trial) if hip_trial else None
    if model is None:
        model, why = default_model(chosen)
        notes.append(f"model: {model} ({why}; --model chooses another)")
    return LabFiles(lab, plates, static_trial, hips, chosen, model, tuple(notes))


def _map_up(marker_map: MarkerMap) -> str | None:
    """The map's `up` as a signed axis (``"+z"``), or ``None`` when it records none."""
    up = marker_map.up.strip().lower()
    return None if not up else up if up[0] in "+-" else "+" + up
