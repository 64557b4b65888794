"""C3D files through ezc3d: markers, analog channels and force plates of types 1–4.

ezc3d returns analog samples already converted to the channel's units,
`(raw − ANALOG:OFFSET) · ANALOG:SCALE · ANALOG:GEN_SCALE`. Lengths (markers, plate CORNERS and
ORIGIN, type-1 centre of pressure) are in POINT:UNITS and plate moments in N·(POINT:UNITS), the
C3D convention ezc3d also follows; everything is converted to SI here.

**Plate frame.** CORNERS lists the four corners in the lab, numbered by the plate's quadrants
(+x+y, −x+y, −x−y, +x−y), so the plate axes are x ∥ corner 1 − corner 2, y ∥ corner 1 − corner 4
(made orthogonal to x), z = x × y, which points down into the plate; `rotation` has these as
columns. ORIGIN is the vector from the plate's measuring origin O to the centre C of its top
surface, in plate axes; the surface is above O, so its z is negative, and a file with a positive
z stores the opposite vector (a common convention) and is negated.

**Wrench at the surface centre** (plate axes), from the channels `ch`:
- type 1: `ch` = Fx, Fy, Fz, COPx, COPy (about C), Tz: `M_C = (COPx, COPy, 0) × F + (0, 0, Tz)`;
- type 2: `ch` = Fx, Fy, Fz, Mx, My, Mz about O; type 4: the same after `CAL_MATRIX @ ch`;
  `M_C = M_O + F × ORIGIN`;
- type 3 (Kistler, eight channels fx12, fx34, fy14, fy23, fz1..fz4, sensors at (±a, ±b)
  with ORIGIN = (a, b, z₀)): `F = (fx12 + fx34, fy14 + fy23, Σfz)`,
  `M_O = (b(fz1 + fz2 − fz3 − fz4), a(fz2 + fz3 − fz1 − fz4), b(fx34 − fx12) + a(fy14 − fy23))`,
  `M_C = M_O + F × (0, 0, −|z₀|)`. The optional FPCOPPOLY correction is not applied.

In the lab the force is `R F` and the moment about the lab origin `C × R F + R M_C`. A plate can
only push, so when the vertical force is mostly negative the channels give the load on the plate
and both are negated to give the reaction on the body. Centre of pressure and free moment then
follow on the surface plane (`gaitjax.io.trial`).
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

import ezc3d
import numpy as np

from .errors import DataFileError, ForcePlateError, UnitsError
from .trial import (
    MAX_FORCE,
    MAX_LENGTH,
    GroundReactions,
    MarkerTrial,
    axis_vector,
    check_rate,
    check_values,
    length_scale,
    reactions_from_wrench,
)

__all__ = ["AnalogTrial", "C3dTrial", "ForcePlate", "read_c3d"]

_N_CHANNELS = {1: 6, 2: 6, 3: 8, 4: 6}
_COP_MARGIN = 0.05  # m beyond the plate's edge still accepted as on the plate
_COP_OUTSIDE = 0.2  # fraction of contact frames allowed off the plate
_PROCESSORS = {84: "Intel", 85: "DEC"}  # the parameter section's processor types ezc3d reads
_MAX_DIMENSIONS = 7  # of a C3D parameter
_MAX_SUBFRAMES = 0xFFFF  # analog samples per frame: a header word


@dataclass(frozen=True, eq=False)
class AnalogTrial:
    """Analog channels. **Fields:** `names`, `units` (C,); `values` `(N, C)` in those units;
    `t` `(N,)` s; `rate` Hz; `source` file."""

    names: tuple[str, ...]
    units: tuple[str, ...]
    values: np.ndarray
    t: np.ndarray
    rate: float
    source: str

    def channel(self, name: str) -> np.ndarray:
        """One channel `(N,)`."""
        if name not in self.names:
            raise DataFileError(f"analog channel {name!r} is not in {self.source} ({', '.join(self.names)}).")
        return self.values[:, self.names.index(name)]


@dataclass(frozen=True, eq=False)
class ForcePlate:
    """One force plate. **Fields:** `number` (1-based, as in the file); `type`; `channels` the
    analog labels it reads; `corners` `(4, 3)` m in the lab; `origin` `(3,)` m, C − O in plate
    axes as used; `rotation` `(3, 3)` plate → lab; `reactions` at the analog rate."""

    number: int
    type: int
    channels: tuple[str, ...]
    corners: np.ndarray
    origin: np.ndarray
    rotation: np.ndarray
    reactions: GroundReactions


@dataclass(frozen=True, eq=False)
class C3dTrial:
    """A C3D file: `markers`, `analogs`, `plates`, `source`."""

    markers: MarkerTrial
    analogs: AnalogTrial
    plates: tuple[ForcePlate, ...]
    source: str


def _param(params: dict, group: str, name: str):
    g = params.get(group, {})
    return g[name]["value"] if name in g else None


def _declared(params: dict, group: str, otherwise: float) -> float:
    """`group`'s RATE parameter (Hz), or `otherwise` where the file has none."""
    value = _param(params, group, "RATE")
    return float(value[0]) if value is not None and len(value) else float(otherwise)


def _text(params: dict, group: str, name: str, source: str) -> tuple[str, ...]:
    """A text parameter's strings (``()`` when absent); refused when it holds numbers."""
    value = _param(params, group, name)
    if value is None:
        return ()
    if not all(isinstance(v, str) for v in value):
        raise DataFileError(f"{source}: {group}:{name} holds numbers, not text; the file is damaged.")
    return tuple(value)


def _int8(b: int) -> int:
    return b - 256 if b > 127 else b


def _decode(kind: int, data: bytes, dec: bool) -> list:
    """A parameter's numbers as ezc3d reads them (text: ``[]``)."""
    if kind == 4:
        if dec:  # DEC floats: ezc3d's word swap and exponent shift
            w = [data[i : i + 4] for i in range(0, len(data), 4)]
            data = b"".join(bytes([b[2], b[3], b[0], max(b[1] - 1, 0)]) for b in w)
        return list(struct.unpack(f"<{len(data) // 4}f", data))
    if kind == 2:
        return list(struct.unpack(f"<{len(data) // 2}h", data))
    return list(struct.unpack(f"<{len(data)}b", data)) if kind == 1 else []


def _layout(raw: bytes, source: str) -> int:
    """Walk a C3D file's header and parameter section as ezc3d will; return the frames declared.

    ezc3d trusts these bytes: a damaged dimension, description length, count or rate makes it
    read past its buffers (a segmentation fault), allocate without bound or loop for hours. Such
    files, and files shorter than the frames their parameters declare, are refused before ezc3d
    opens them."""

    def damaged(why: str) -> DataFileError:
        return DataFileError(f"{source}: {why}; the file is not a C3D file, or it is damaged or truncated.")

    def need(end: int, what: str) -> None:
        if end > len(raw):
            raise damaged(f"{what} runs past the end of the file ({len(raw)} bytes)")

    need(512, "the 512-byte header")
    if raw[0] == 0 or raw[1] != 0x50:
        raise damaged("the header does not start with a parameter block number and the C3D key 0x50")
    pos = 512 * (raw[0] - 1)
    need(pos + 4, f"the parameter section (block {raw[0]})")
    if raw[pos + 3] not in _PROCESSORS:
        raise damaged(f"the parameter section names processor type {raw[pos + 3]}; ezc3d reads 84 (Intel) and 85 (DEC)")
    dec = raw[pos + 3] == 85
    groups: dict[int, str] = {}
    entries: dict[tuple[int, str], list] = {}
    pos += 4
    while True:
        need(pos + 1, "the parameter section")
        size = abs(_int8(raw[pos]))
        if size == 0:
            break
        at = pos + 2 + size  # the offset to the next record
        need(at + 3, f"the parameter record at byte {pos}")
        gid, name = _int8(raw[pos + 1]), raw[pos + 2 : at].decode("latin-1")
        q = at + 2
        if gid == 0:
            raise damaged(f"parameter record {name!r} at byte {pos} has group number 0")
        if gid < 0:
            groups[-gid] = name
        else:
            need(q + 2, f"parameter {name!r}")
            kind, ndim = _int8(raw[q]), _int8(raw[q + 1])
            fewest = 1 if kind == -1 else 0  # text needs its length as a dimension
            if kind not in (-1, 1, 2, 4) or not fewest <= ndim <= _MAX_DIMENSIONS:
                raise damaged(f"parameter {name!r} at byte {pos} has type {kind} and {ndim} dimensions")
            need(q + 2 + ndim, f"parameter {name!r}")
            count = math.prod(raw[q + 2 : q + 2 + ndim]) * abs(kind)
            q += 2 + ndim + count
            need(q + 1, f"parameter {name!r} ({count} bytes)")
            entries[gid, name] = _decode(kind, raw[q - count : q], dec)
        if _int8(raw[q]) < 0:
            raise damaged(f"record {name!r} at byte {pos} has a negative description length")
        end = q + 1 + raw[q]
        need(end, f"the description of {name!r}")
        step = int.from_bytes(raw[at : at + 2], "little")
        if step and at + step != end:
            raise damaged(f"record {name!r} at byte {pos} does not end where its offset says the next begins")
        pos = end
        if not step:
            break

    def values(group: str, name: str, default: float) -> list:
        ids = [g for g, n in groups.items() if n == group]
        v = entries.get((ids[0], name)) if ids else None
        if v is not None and not v:
            raise damaged(f"{group}:{name} holds no number")
        return [default] if v is None else v

    def count(group: str, name: str, default: float = 0.0) -> float:
        x = float(values(group, name, default)[0])
        if not math.isfinite(x) or x < 0:
            raise damaged(f"{group}:{name} is {x:g}; it must be a finite number, not negative")
        return x

    points, analogs = int(count("POINT", "USED")), int(count("ANALOG", "USED"))
    rate, analog_rate = count("POINT", "RATE"), count("ANALOG", "RATE")
    values("POINT", "SCALE", -1.0)
    values("ANALOG", "GEN_SCALE", 1.0)
    subframes = 1 if int(rate) == 0 else int(analog_rate / rate)  # analog samples per frame, as ezc3d counts
    whole = rate > 0 and subframes >= 1 and abs(analog_rate / rate - subframes) <= 1e-6 * subframes
    if subframes > _MAX_SUBFRAMES or (analogs and not whole):
        raise damaged(f"ANALOG:RATE {analog_rate:g} Hz is not a whole multiple of POINT:RATE {rate:g} Hz")
    for name in ("SCALE", "OFFSET"):
        if analogs and len(values("ANALOG", name, 0.0)) < analogs:
            raise damaged(f"ANALOG:{name} has fewer values than the {analogs} channels of ANALOG:USED")
    if "ROTATION" in groups.values():
        used, ratio = count("ROTATION", "USED"), count("ROTATION", "RATIO", count("ROTATION", "RATE") / (rate or 1.0))
        count("ROTATION", "DATA_START", 1.0)
        if used * ratio * 64 > len(raw):
            raise damaged(f"ROTATION:USED {used:g} and its rate ask for more rotation data than the file holds")
    frames = values("POINT", "FRAMES", 0)[0]
    if not math.isfinite(frames):
        raise damaged(f"POINT:FRAMES is {frames}")
    frames = int(frames) & 0xFFFF if points or analogs else 0  # ezc3d reads a negative count as unsigned
    # The header repeats the counts and the rate; a damaged copy would misalign every frame.
    head_points, head_samples, head_first, head_last = struct.unpack("<4H", raw[2:10])
    head_subframes, head_rate = struct.unpack("<H", raw[18:20])[0], _decode(4, raw[20:24], dec)[0]
    counts = {
        "markers (POINT:USED)": (head_points, points),
        "analog samples per frame (ANALOG:USED × samples per channel)": (head_samples, analogs * subframes),
    }
    if analogs:
        counts["analog samples per channel and frame (ANALOG:RATE / POINT:RATE)"] = (head_subframes, subframes)
    if points or analogs:
        counts["frames (POINT:FRAMES)"] = (max(head_last - 1, 0) - max(head_first - 1, 0) + 1, frames)
    for what, (said, meant) in counts.items():
        if said != meant:
            raise damaged(f"the header counts {said} {what} where the parameters give {meant}")
    if rate > 0 and not abs(head_rate - rate) <= 1e-4 * rate:
        raise damaged(f"the header's frame rate {head_rate:g} Hz differs from POINT:RATE {rate:g} Hz")
    data = 512 * (int.from_bytes(raw[16:18], "little") - 1)  # the header's first data block
    if data < pos:
        raise damaged(f"the header's data block {data // 512 + 1} lies inside the header or parameters")
    scale = _decode(4, raw[12:16], dec)[0]  # negative: floats, else 16-bit integers
    frame = (4 * points + subframes * analogs) * (4 if scale < 0 else 2)
    size = data + frames * frame
    if size > len(raw):
        held = max(len(raw) - data, 0) // max(frame, 1)
        raise damaged(f"it holds {held} of the {frames} frames POINT:FRAMES declares")
    if len(raw) - size >= 512 and "ROTATION" not in groups.values():  # less is a block's padding
        raise damaged(
            f"it holds {len(raw) - size} bytes more than the {frames} frames of {points} markers and {analogs} "
            "channels its parameters declare (POINT:FRAMES, POINT:USED, ANALOG:USED or the rates are wrong)"
        )
    return frames


def read_c3d(path, *, up: str | None = None, threshold: float = 20.0, units: str | None = None) -> C3dTrial:
    """Read a C3D file's markers, analog channels and force plates (SI units, lab axes).

    **Arguments:**
    - `path`: the file.
    - `up`: the lab's signed up axis; by default POINT:Y_SCREEN, else the plates' normal.
    - `threshold`: contact threshold on the plates' vertical force (N).
    - `units`: the length unit (``"mm"``, ``"m"``, ``"cm"``), only if POINT:UNITS is missing.

    **Returns:** a `C3dTrial`. Damaged or truncated files, rates that are not positive, infinite or
    absurd coordinates (beyond a kilometre) and channels, and implausible plate parameters raise a
    `DataFileError` naming the file (and the marker, channel or plate and the frames).
    """
    source = os.fspath(path)
    if not os.path.isfile(source):
        raise DataFileError(f"{source}: no such file.")
    with open(source, "rb") as fh:
        frames = _layout(fh.read(), source)
    try:
        c = ezc3d.c3d(source)
    except Exception as e:  # ezc3d raises RuntimeError, OSError, ValueError, ... on bytes it cannot parse
        raise DataFileError(f"{source}: ezc3d cannot read it ({e}); the file is damaged or not a C3D file.") from None
    params, header = c["parameters"], c["header"]
    pts = np.asarray(c["data"]["points"][:3], dtype=np.float64)  # (3, M, T)
    if pts.shape[2] != frames or frames == 0:
        raise DataFileError(
            f"{source}: ezc3d read {pts.shape[2]} frames where POINT:FRAMES declares {frames}; a C3D file "
            "needs at least one frame, and these counts must agree."
        )
    declared = _text(params, "POINT", "UNITS", source)
    if declared and declared[0].strip() and units and declared[0].strip().lower() != units.lower():
        raise UnitsError(f"{source}: POINT:UNITS says {declared[0]} but units={units!r} was passed.")
    units = (declared[0],) if declared and declared[0].strip() else (units,)
    scale = length_scale(units[0], source, "POINT:UNITS")
    # The parameters' rates, not those ezc3d derives from the header's copy of POINT:RATE, which
    # `_layout` allows 10⁻⁴ of it (a damaged low byte).
    rate = check_rate(_declared(params, "POINT", header["points"]["frame_rate"]), source, "POINT:RATE")
    first = int(header["points"]["first_frame"])
    labels = _text(params, "POINT", "LABELS", source)
    n = pts.shape[1]
    if len(labels) < n:
        raise DataFileError(f"{source}: POINT:LABELS names {len(labels)} of the {n} markers of POINT:USED.")
    labels = labels[:n]
    descriptions = _text(params, "POINT", "DESCRIPTIONS", source)[:n]
    positions = pts.transpose(2, 1, 0) * scale
    check_values(
        positions, labels, source, what="marker", limit=MAX_LENGTH, unit="m", numbers=first + 1 + np.arange(frames)
    )
    t = (first + np.arange(frames)) / rate

    analog = np.asarray(c["data"]["analogs"][0], dtype=np.float64).T  # (N, C)
    arate = _declared(params, "ANALOG", header["analogs"]["frame_rate"])
    arate = check_rate(arate or rate, source, "ANALOG:RATE")
    ta = first / rate + np.arange(analog.shape[0]) / arate
    alabels = _text(params, "ANALOG", "LABELS", source)
    alabels += tuple(f"channel {j + 1}" for j in range(len(alabels), analog.shape[1]))
    aunits = _text(params, "ANALOG", "UNITS", source)
    aunits += ("",) * (len(alabels) - len(aunits))
    check_values(analog, alabels, source, what="analog channel", limit=math.inf, unit="", nan=False, row="sample")
    analogs = AnalogTrial(alabels, aunits, analog, ta, arate, source)

    screen = _text(params, "POINT", "Y_SCREEN", source)
    if up is None and screen and screen[0].strip():
        up = screen[0]
        if up.strip().lower().lstrip("+-") not in ("x", "y", "z"):
            raise DataFileError(
                f"{source}: POINT:Y_SCREEN is {up!r}, not a signed axis; pass up='+z' (or '+y'; "
                "gaitjax analyze: --up z)."
            )
    geometry = _plate_geometry(params, source, scale)
    if up is None:
        if not geometry:
            raise DataFileError(
                f"{source}: no POINT:Y_SCREEN and no force plates tell which axis is up; pass up='+z' (or '+y'; "
                "gaitjax analyze: --up z)."
            )
        normal = -geometry[0][1][:, 2]
        up = ("+" if normal[np.argmax(np.abs(normal))] > 0 else "-") + "xyz"[int(np.argmax(np.abs(normal)))]
    axis_vector(up)  # validates
    markers = MarkerTrial(
        names=labels,
        positions=positions,
        t=t,
        rate=rate,
        source=source,
        up=up.lower(),
        units=units[0],
        descriptions=descriptions + ("",) * (n - len(descriptions)) if descriptions else (),
        subject=_processing(params),
    )
    plates = tuple(
        _plate(i, params, analogs, geom, scale, up.lower(), threshold, units[0]) for i, geom in enumerate(geometry)
    )
    return C3dTrial(markers, analogs, plates, source)


def _processing(params: dict) -> dict[str, float]:
    """The numbers of the ``PROCESSING`` group (Plug-in Gait's subject measurements: Bodymass kg,
    Height mm, joint widths mm, …), the first value of each; zeros and non-finite values (not
    measured) and text left out."""
    out = {}
    for name, entry in params.get("PROCESSING", {}).items():
        value = entry.get("value") if isinstance(entry, dict) else None
        if value is None or isinstance(value, (str, list)) and any(isinstance(v, str) for v in value):
            continue
        flat = np.asarray(value, dtype=object).ravel()
        if flat.size and isinstance(flat[0], (int, float, np.number)) and math.isfinite(flat[0]) and flat[0] != 0:
            out[name] = float(flat[0])
    return out


def _plate_array(params, name: str, source: str, shape: tuple) -> np.ndarray:
    """FORCE_PLATFORM:`name` as finite float64 of `shape` (``None``: any size), with at least
    `shape[-1]` entries (plates) along its last axis."""
    value = _param(params, "FORCE_PLATFORM", name)
    try:
        a = np.asarray([] if value is None else value, dtype=np.float64)
    except (TypeError, ValueError):
        why = f"{source}: FORCE_PLATFORM:{name} holds text, not numbers; the file is damaged."
        raise ForcePlateError(why) from None
    lead = all(m is None or s == m for s, m in zip(a.shape[:-1], shape[:-1], strict=False))
    if a.ndim != len(shape) or not lead or a.shape[-1] < shape[-1]:
        said = "is missing" if value is None else f"has shape {a.shape}"
        want = tuple("any" if m is None else m for m in shape)
        raise ForcePlateError(
            f"{source}: FORCE_PLATFORM:{name} {said}, expected {want} for the {shape[-1]} plate(s) of "
            "FORCE_PLATFORM:USED."
        )
    if not np.all(np.isfinite(a)):
        raise ForcePlateError(f"{source}: FORCE_PLATFORM:{name} holds values that are not finite; the file is damaged.")
    return a


def _plate_geometry(params, source, scale):
    """Per plate: corners (4, 3) m and plate → lab rotation."""
    n = _plate_array(params, "USED", source, (1,))[0]
    if n != int(n) or n < 0:
        raise ForcePlateError(f"{source}: FORCE_PLATFORM:USED is {n:g}, not a number of plates.")
    if n == 0:
        return []
    corners = _plate_array(params, "CORNERS", source, (3, 4, int(n)))
    out = []
    for i in range(int(n)):
        c = corners[:, :, i].T * scale
        x = c[0] - c[1]
        z = np.cross(x, c[0] - c[3])
        y = np.cross(z, x)
        norms = [np.linalg.norm(v) for v in (x, y, z)]
        if min(norms) < 1e-6 or np.abs(c).max() > MAX_LENGTH:
            raise ForcePlateError(
                f"{source}: plate {i + 1}'s FORCE_PLATFORM:CORNERS ({np.round(c, 4).tolist()} m) do not span a "
                f"plate within {MAX_LENGTH:g} m of the origin; check CORNERS and POINT:UNITS."
            )
        out.append((c, np.column_stack([v / nv for v, nv in zip((x, y, z), norms, strict=True)])))
    return out


def _plate(i, params, analogs, geom, scale, up, threshold, units) -> ForcePlate:
    source = analogs.source
    number = i + 1
    kind = _plate_array(params, "TYPE", source, (number,))[i]
    if kind not in _N_CHANNELS:
        raise ForcePlateError(f"{source}: force plate {number} is of type {kind:g}; gaitjax reads types 1, 2, 3 and 4.")
    kind = int(kind)
    nch = _N_CHANNELS[kind]
    channel = _plate_array(params, "CHANNEL", source, (None, number))
    if channel.shape[0] < nch or np.any(channel[:nch, i] != np.round(channel[:nch, i])):
        raise ForcePlateError(
            f"{source}: FORCE_PLATFORM:CHANNEL (shape {channel.shape}) lacks the {nch} channel numbers of plate "
            f"{number}."
        )
    idx = channel[:nch, i].astype(int) - 1
    if idx.min() < 0 or idx.max() >= analogs.values.shape[1]:
        raise ForcePlateError(
            f"{source}: plate {number} reads analog channels {(idx + 1).tolist()} but the file has "
            f"{analogs.values.shape[1]}."
        )
    names = tuple(analogs.names[j] for j in idx)
    ch = analogs.values[:, idx]
    origin = _plate_array(params, "ORIGIN", source, (3, number))[:, i] * scale
    notes = []
    if kind == 1:
        force = ch[:, :3]
        cop = np.column_stack([ch[:, 3] * scale, ch[:, 4] * scale, np.zeros(len(ch))])
        m_c = np.cross(cop, force) + np.column_stack([np.zeros((len(ch), 2)), ch[:, 5] * scale])
    elif kind == 3:
        a, b, z0 = origin
        origin = np.array([a, b, -abs(z0)])
        fz = ch[:, 4:8]
        force = np.column_stack([ch[:, 0] + ch[:, 1], ch[:, 2] + ch[:, 3], fz.sum(1)])
        m_o = np.column_stack(
            [
                b * (fz[:, 0] + fz[:, 1] - fz[:, 2] - fz[:, 3]),
                a * (fz[:, 1] + fz[:, 2] - fz[:, 0] - fz[:, 3]),
                b * (ch[:, 1] - ch[:, 0]) + a * (ch[:, 2] - ch[:, 3]),
            ]
        )
        m_c = m_o + np.cross(force, origin * [0, 0, 1])
        poly = _param(params, "FORCE_PLATFORM", "FPCOPPOLY")
        if poly is not None and np.any(np.asarray(poly) != 0):
            notes.append("FORCE_PLATFORM:FPCOPPOLY is not applied to the centre of pressure")
    else:
        if kind == 4:
            ch = ch @ _plate_array(params, "CAL_MATRIX", source, (6, 6, number))[:, :, i].T
        if origin[2] > 0:
            origin = -origin
            notes.append("ORIGIN had a positive z (surface centre → plate origin) and was negated")
        force = ch[:, :3]
        m_c = ch[:, 3:] * scale + np.cross(force, origin)
        moment_units = {analogs.units[j] for j in idx[3:] if j < len(analogs.units)}
        if kind == 2 and moment_units - {"N" + units, "N." + units, "N" + "·" + units}:
            notes.append(
                f"moment channels declare {sorted(moment_units)}; read as N·{units} (C3D convention, "
                "the centre of pressure lands on the plate)"
            )
    for what, x, unit in (("F", force, "N"), ("M", m_c, "N·m")):
        check_values(
            x,
            [what + c for c in "xyz"],
            source,
            what=f"plate {number}'s",
            limit=MAX_FORCE,
            unit=unit,
            nan=False,
            row="sample",
        )
    corners, rot = geom
    u = axis_vector(up)
    if abs(rot[:, 2] @ u) < 0.999:
        raise ForcePlateError(
            f"{source}: plate {number}'s surface (from CORNERS) is not level with the up axis {up}; "
            "check CORNERS or pass up= (gaitjax analyze: --up y|z)."
        )
    centre = corners.mean(0)
    f_lab = force @ rot.T
    m_lab = np.cross(centre, f_lab) + m_c @ rot.T
    if np.sum(f_lab @ u) < 0:
        f_lab, m_lab = -f_lab, -m_lab
        notes.append("channels give the load on the plate; negated to the reaction on the body")
    gr = reactions_from_wrench(
        f"plate {number}",
        analogs.t,
        f_lab,
        m_lab,
        up=up,
        floor=float(centre @ u),
        threshold=threshold,
        source=source,
        rate=analogs.rate,
    )
    gr = GroundReactions(**{**gr.__dict__, "notes": tuple(notes)})
    _check_cop_on_plate(gr, corners, rot, names)
    return ForcePlate(number, kind, names, corners, origin, rot, gr)


def _check_cop_on_plate(gr: GroundReactions, corners, rot, channels) -> None:
    on = gr.contact
    if not on.any():
        return
    centre = corners.mean(0)
    half = np.abs((corners - centre) @ rot).max(0)[:2] + _COP_MARGIN
    local = (gr.cop[on] - centre) @ rot
    off = np.any(np.abs(local[:, :2]) > half, axis=1)
    if off.mean() > _COP_OUTSIDE:
        frames = np.flatnonzero(on)[off]
        raise UnitsError(
            f"{gr.source}: the centre of pressure of {gr.name} (channels {', '.join(channels)}) lies "
            f"off the plate in {off.sum()} of {on.sum()} contact samples ({frames[0]}–{frames[-1]}, "
            f"{gr.t[frames[0]]:.3f}–{gr.t[frames[-1]]:.3f} s); check the moment units (N·POINT:UNITS), "
            "FORCE_PLATFORM:ORIGIN and CORNERS."
        )
