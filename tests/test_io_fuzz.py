"""Generated bad input for every file reader: truncated bundled files, random
bytes, mangled headers, NaN, infinite and absurd values, swapped or missing columns, empty files.

Each case must end in the reader's own error — `DataFileError` (or a subclass) for `gaitjax.io`,
`MarkerMapError` for marker maps, `AnthropometryError` for segment overrides — whose message names
the file: never another library's exception, a crash, a hang, or a result read from garbage.
A damaged file that is still a valid file is accepted only where a test says so, and the result
must then be exactly that valid file: a C3D cut inside the padding after its last frame; a text
table cut inside its very last number (what is left is a shorter number); a CSV table or a TOML
file cut between whole rows or entries (neither format declares a length). The untouched files
are read too, so that the refusals are not vacuous.
"""

import math
import re
import struct
import tomllib
from importlib import resources

import ezc3d
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gaitjax.io import (
    DataFileError,
    Table,
    read_c3d,
    read_csv,
    read_csv_markers,
    read_csv_reactions,
    read_grf_mot,
    read_sto,
    read_trc,
    write_csv,
)
from gaitjax.landmarks import BUILTIN_MAPS, MarkerMapError, load_marker_map
from gaitjax.models import AnthropometryError
from gaitjax.models.anthropometry import load_overrides
from gaitjax.models.whole_body import SEGMENTS

DATA = resources.files("gaitjax.examples") / "data"
OPENSIM = DATA / "opensim_subject01"
MAPS = resources.files("gaitjax.landmarks") / "maps"
C3D = {name: (DATA / "c3d" / name).read_bytes() for name in ("gait-raw.c3d", "BMC_Gait.c3d")}
TRC = (OPENSIM / "subject01_walk1.trc").read_bytes()
MOT = (OPENSIM / "subject01_walk1_grf.mot").read_bytes()
XML = (OPENSIM / "subject01_walk1_grf.xml").read_bytes()
TOML = {name: (MAPS / file).read_bytes() for name, file in BUILTIN_MAPS.items()}

NOT_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
BAD_RATE = st.sampled_from([0.0, -60.0, -1e-3, math.nan, math.inf, -math.inf, 1e30, 2e6])
JUNK = st.text(st.characters(codec="utf-8", exclude_characters="\r\n"), max_size=12)


def _parses(text: str, kind) -> bool:
    try:
        kind(text)
    except ValueError:
        return False
    return True


NOT_A_NUMBER = JUNK.filter(lambda x: x.strip() != "" and not _parses(x, float))
NOT_AN_INT = JUNK.filter(lambda x: not _parses(x, int))


def fuzz(n):
    return settings(max_examples=n, deadline=None)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """One directory for every generated file (each example overwrites its file)."""
    return tmp_path_factory.mktemp("fuzz")


def refused(read, path, data: bytes, error=DataFileError):
    """Write `data` to `path` and read it: `error`, naming the file, must be raised."""
    path.write_bytes(data)
    with pytest.raises(error) as info:
        read(path)
    assert path.name in str(info.value)
    return info.value


def read_or_refused(read, path, data: bytes, error=DataFileError):
    """Write `data` to `path` and read it: the result, or ``None`` if `error` named the file."""
    path.write_bytes(data)
    try:
        return read(path)
    except error as e:
        assert path.name in str(e)
        return None


def last_value(text: bytes, sep: bytes) -> tuple[int, int]:
    """Byte span `(start, end)` of the last value of `text`'s last non-blank line."""
    end = len(text.rstrip())
    return text.rfind(sep, 0, end) + 1, end


def cut_value(text: bytes, n: int, sep: bytes) -> float | None:
    """What a cut `text[:n]` inside the last value leaves of it as a number; ``None`` if the
    cut is elsewhere or leaves no number."""
    start, end = last_value(text, sep)
    return float(text[start:n]) if start < n < end and _parses(text[start:n].decode(), float) else None


def _lines(text: bytes, sep: str) -> list[list[str]]:
    return [ln.split(sep) for ln in text.decode().split("\n")]


def _join(lines: list[list[str]], sep: str) -> bytes:
    return "\n".join(sep.join(f) for f in lines).encode()


def _swapped(fields: list[str], i: int, j: int) -> list[str]:
    out = list(fields)
    out[i], out[j] = out[j], out[i]
    return out


def _without(fields: list[str], i: int) -> list[str]:
    return fields[:i] + fields[i + 1 :]


# ----------------------------------------------------------------------------------------------
# C3D (ezc3d underneath)


def _c3d_data_end(name: str) -> int:
    """Bytes of a bundled C3D's header, parameters and declared frames, counted with ezc3d."""
    c = ezc3d.c3d(str(DATA / "c3d" / name))
    p, h = c["parameters"], c["header"]
    samples = round(h["analogs"]["frame_rate"] / h["points"]["frame_rate"])
    size = 4 if p["POINT"]["SCALE"]["value"][0] < 0 else 2
    frame = (4 * h["points"]["size"] + samples * h["analogs"]["size"]) * size
    return (p["POINT"]["DATA_START"]["value"][0] - 1) * 512 + c["data"]["points"].shape[2] * frame


C3D_END = {name: _c3d_data_end(name) for name in C3D}

# A small synthetic C3D written byte by byte (Intel, float storage), so that every field can be
# damaged: 10 frames of 3 markers at 100 Hz and a type-2 plate on six channels at 400 Hz carrying
# a reaction F at P (mm) that ramps up from zero.
T, M, S, C = 10, 3, 4, 6
POINTS = np.random.default_rng(16).normal(500.0, 200.0, (T, M, 3))
F = np.array([30.0, -15.0, 700.0])
CENTRE, P = np.array([1000.0, 500.0, 0.0]), np.array([1080.0, 450.0, 0.0])
R = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # plate x = lab y, z down
ORIGIN = np.array([5.0, -3.0, -40.0])
RAMP = np.clip(np.linspace(-0.5, 1.5, T * S), 0, 1)
ANALOGS = RAMP[:, None] * np.r_[R.T @ -F, np.cross(R.T @ (P - CENTRE) + ORIGIN, R.T @ -F)]  # N, N·mm
CORNERS = np.array([CENTRE + R @ [sx * 200, sy * 300, 0] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])


def _params(rate: float) -> dict:
    return {
        "POINT": {
            "USED": np.int16(M),
            "FRAMES": np.int16(T),
            "SCALE": np.float32(-1.0),
            "RATE": np.float32(rate),
            "DATA_START": np.int16(0),
            "UNITS": "mm",
            "LABELS": ["RHEE", "RTOE", "RANK"],
            "Y_SCREEN": "+Z",
        },
        "ANALOG": {
            "USED": np.int16(C),
            "RATE": np.float32(rate * S),
            "GEN_SCALE": np.float32(1.0),
            "SCALE": np.ones(C, np.float32),
            "OFFSET": np.zeros(C, np.int16),
            "LABELS": ["Fx", "Fy", "Fz", "Mx", "My", "Mz"],
            "UNITS": ["N"] * 3 + ["Nmm"] * 3,
        },
        "FORCE_PLATFORM": {
            "USED": np.int16(1),
            "TYPE": np.array([2], np.int16),
            "CORNERS": CORNERS.T[:, :, None].astype(np.float32),
            "ORIGIN": ORIGIN[:, None].astype(np.float32),
            "CHANNEL": np.arange(1, 7, dtype=np.int16)[:, None],
        },
    }


def _record(name: str, group: int, body: bytes) -> bytes:
    """A group (`group` < 0) or parameter record; `body` follows the offset to the next one."""
    n = name.encode("latin-1")
    return struct.pack("<bb", len(n), group) + n + struct.pack("<H", len(body) + 2) + body


def _value(value) -> bytes:
    """A parameter's type, dimensions and data: text (a string, a list of them) or numbers."""
    if isinstance(value, (str, list)):
        rows = [value] if isinstance(value, str) else value
        width = max([len(r) for r in rows] + [1])
        dims = [width] if isinstance(value, str) else [width, len(rows)]
        return struct.pack("<bb", -1, len(dims)) + bytes(dims) + b"".join(r.ljust(width).encode() for r in rows)
    a = np.asarray(value)
    kind = 4 if a.dtype.kind == "f" else 2
    data = a.astype("<f4" if kind == 4 else "<i2").tobytes(order="F")
    return struct.pack("<bb", kind, a.ndim) + bytes(a.shape) + data


def synthetic_c3d(
    points=POINTS,
    analogs=ANALOGS,
    *,
    rate=100.0,
    params=None,
    raw_records=b"",
    key=0x50,
    processor=84,
    data_block=None,
    header_rate=None,
) -> bytes:
    """The synthetic trial's bytes; `params` ({group: {name: value}}) replaces parameters and
    `raw_records` are appended to the parameter section as they are."""
    merged = _params(rate)
    for group, entries in (params or {}).items():
        merged[group].update(entries)
    section = b""
    for gid, (group, entries) in enumerate(merged.items(), 1):
        section += _record(group, -gid, b"\0")
        section += b"".join(_record(name, gid, _value(value) + b"\0") for name, value in entries.items())
    section += raw_records + b"\0"
    blocks = -(-(len(section) + 4) // 512)
    head = struct.pack(
        "<BBHHHHHfHHf",
        2,
        key,
        points.shape[1],
        analogs.shape[1] * S,
        1,
        points.shape[0],
        0,
        -1.0,
        2 + blocks if data_block is None else data_block,
        S,
        rate if header_rate is None else header_rate,
    )
    frames = b"".join(
        b"".join(struct.pack("<fffhh", *p, 0, 0) for p in points[k])
        + analogs[k * S : (k + 1) * S].astype("<f4").tobytes()
        for k in range(points.shape[0])
    )
    parameters = (bytes([1, 0x50, blocks, processor]) + section).ljust(512 * blocks, b"\0")
    return head.ljust(512, b"\0") + parameters + frames


SYNTHETIC = synthetic_c3d()
START = struct.unpack("<H", SYNTHETIC[16:18])[0]  # its first data block


@pytest.fixture(scope="module")
def c3d_read():
    return {name: read_c3d(str(DATA / "c3d" / name)) for name in C3D}


def test_untouched_c3d_files_read(scratch, c3d_read):
    assert C3D_END == {"gait-raw.c3d": len(C3D["gait-raw.c3d"]), "BMC_Gait.c3d": len(C3D["BMC_Gait.c3d"]) - 120}
    for name, trial in c3d_read.items():
        assert trial.markers.positions.shape[0] in (142, 487) and len(trial.plates) == 2
        assert all(p.reactions.contact.sum() > 300 for p in trial.plates), name
    path = scratch / "synthetic.c3d"
    path.write_bytes(SYNTHETIC)
    trial = read_c3d(path)
    np.testing.assert_allclose(trial.markers.positions, POINTS / 1e3, rtol=1e-6)
    g = trial.plates[0].reactions
    np.testing.assert_array_equal(g.contact, RAMP * F[2] >= 20.0)
    np.testing.assert_allclose(g.force[g.contact], RAMP[g.contact, None] * F, rtol=1e-5)
    np.testing.assert_allclose(g.cop[g.contact], np.tile(P / 1e3, (g.contact.sum(), 1)), atol=1e-6)


@fuzz(700)
@given(st.sampled_from(sorted(C3D)).flatmap(lambda n: st.tuples(st.just(n), st.integers(0, len(C3D[n]) - 1))))
def test_c3d_truncated(scratch, c3d_read, cut):
    """Refused — the parameters declare the frames — unless the cut falls in the padding after
    the last frame: then the whole trial."""
    name, n = cut
    trial = read_or_refused(read_c3d, scratch / f"cut_{name}", C3D[name][:n])
    assert (trial is None) == (n < C3D_END[name])
    if trial is not None:
        np.testing.assert_array_equal(trial.markers.positions, c3d_read[name].markers.positions)
        np.testing.assert_array_equal(trial.analogs.values, c3d_read[name].analogs.values)


@fuzz(500)
@given(
    st.one_of(
        st.binary(max_size=3000),
        # the header's key and a parameter block's first bytes, then noise
        st.binary(min_size=520, max_size=3000).map(
            lambda b: b"\x02\x50" + b[2:512] + bytes([1, 0x50, 1 + b[514] % 4, 84 + b[515] % 2]) + b[516:]
        ),
    )
)
@example(b"")
@example(b"\x02\x50" + bytes(2000))
def test_c3d_random_bytes(scratch, data):
    refused(read_c3d, scratch / "noise.c3d", data)


def _with(array, index: int, value: float) -> np.ndarray:
    out = np.array(array, dtype=np.float64)
    out.flat[index % out.size] = value
    return out


def _plate(**entries) -> bytes:
    return synthetic_c3d(params={"FORCE_PLATFORM": entries})


def _junk_record(kind: int, ndim: int) -> bytes:
    return _record("JUNK", 1, struct.pack("<bb", kind, ndim) + bytes(8))


BAD = st.one_of(NOT_FINITE, st.sampled_from([1e30, -1e30]))
INT16 = st.integers(-32768, 32767)
C3D_MANGLED = st.one_of(
    # rates: POINT:RATE (with the header's, and ANALOG:RATE 4 × it), ANALOG:RATE alone, the header's
    BAD_RATE.map(lambda r: synthetic_c3d(rate=r)),
    (BAD_RATE | st.sampled_from([50.0, 150.0, 333.3, 401.0, 800.0, 1e7])).map(
        lambda r: synthetic_c3d(params={"ANALOG": {"RATE": np.float32(r)}})
    ),
    st.floats(allow_nan=False, width=32)
    .filter(lambda r: abs(r - 100) > 0.01)
    .map(lambda r: synthetic_c3d(header_rate=r)),
    # counts that disagree with the header and the data; labels and scales missing
    INT16.filter(lambda f: f != T).map(lambda f: synthetic_c3d(params={"POINT": {"FRAMES": np.int16(f)}})),
    INT16.filter(lambda u: u != M).map(lambda u: synthetic_c3d(params={"POINT": {"USED": np.int16(u)}})),
    INT16.filter(lambda u: u != C).map(lambda u: synthetic_c3d(params={"ANALOG": {"USED": np.int16(u)}})),
    st.integers(0, M - 1).map(lambda k: synthetic_c3d(params={"POINT": {"LABELS": ["RHEE", "RTOE", "RANK"][:k]}})),
    st.tuples(st.sampled_from([np.float32, np.int16]), st.integers(0, C - 1)).map(
        lambda tk: synthetic_c3d(
            params={"ANALOG": {"SCALE" if tk[0] is np.float32 else "OFFSET": np.ones(tk[1], tk[0])}}
        )
    ),
    # units and the up axis
    st.text("abcdefghijklmnopqrstuvwxyz MC", max_size=6)
    .filter(lambda u: u.strip().lower() not in ("m", "mm", "cm"))
    .map(lambda u: synthetic_c3d(params={"POINT": {"UNITS": u}})),
    st.sampled_from([np.int16(3), np.float32(1.0)]).map(lambda u: synthetic_c3d(params={"POINT": {"UNITS": u}})),
    st.text("abcpqrs+-", min_size=1, max_size=4).map(lambda a: synthetic_c3d(params={"POINT": {"Y_SCREEN": a}})),
    # the header's key, processor type and first data block
    st.integers(0, 255).filter(lambda k: k != 0x50).map(lambda k: synthetic_c3d(key=k)),
    st.integers(0, 255).filter(lambda p: p not in (84, 85)).map(lambda p: synthetic_c3d(processor=p)),
    st.integers(0, 65535).filter(lambda b: b != START).map(lambda b: synthetic_c3d(data_block=b)),
    # damaged parameter records: type and dimensions, description length, group 0, the offset
    st.tuples(st.integers(-128, 127), st.integers(-128, 127))
    .filter(lambda kn: kn[0] not in (-1, 1, 2, 4) or not (kn[0] == -1) <= kn[1] <= 7)
    .map(lambda kn: synthetic_c3d(raw_records=_junk_record(*kn))),
    st.integers(-128, -1).map(
        lambda d: synthetic_c3d(raw_records=_record("JUNK", 1, b"\x02\x00\x05\x00" + bytes([d % 256])))
    ),
    st.just(synthetic_c3d(raw_records=_record("JUNK", 0, b"\x02\x00\x05\x00\x00"))),
    st.integers(1, 65535)
    .filter(lambda o: o != 7)
    .map(lambda o: synthetic_c3d(raw_records=b"\x04\x01JUNK" + struct.pack("<H", o) + b"\x02\x00\x05\x00\x00")),
    # the plate: type, geometry, channels, count
    INT16.filter(lambda k: k not in (1, 2, 3, 4)).map(lambda k: _plate(TYPE=np.array([k], np.int16))),
    st.tuples(st.integers(0, 11), BAD).map(
        lambda iv: _plate(CORNERS=_with(CORNERS.T, *iv)[:, :, None].astype(np.float32))
    ),
    st.just(_plate(CORNERS=np.tile(CORNERS[:1].T, (1, 4))[:, :, None].astype(np.float32))),
    st.tuples(st.integers(0, 2), BAD).map(lambda iv: _plate(ORIGIN=_with(ORIGIN, *iv)[:, None].astype(np.float32))),
    st.tuples(st.integers(0, 5), INT16.filter(lambda c: not 1 <= c <= C)).map(
        lambda ic: _plate(CHANNEL=_with(np.arange(1, 7), *ic)[:, None].astype(np.int16))
    ),
    st.just(_plate(CHANNEL=np.arange(1, 7, dtype=np.float32)[:, None] + 0.5)),
    st.sampled_from([np.int16(2), np.int16(5), np.int16(-1), np.float32(1.5)]).map(lambda n: _plate(USED=n)),
    # values: a marker infinite or beyond a kilometre (mm); a plate channel NaN, infinite or absurd
    st.tuples(st.integers(0, T * M * 3 - 1), st.sampled_from([math.inf, -math.inf, 1e30, -1e30, 2e6])).map(
        lambda iv: synthetic_c3d(points=_with(POINTS, *iv))
    ),
    st.tuples(st.integers(0, T * S * C - 1), BAD).map(lambda iv: synthetic_c3d(analogs=_with(ANALOGS, *iv))),
)


@fuzz(800)
@given(C3D_MANGLED)
def test_c3d_mangled(scratch, data):
    refused(read_c3d, scratch / "mangled.c3d", data)


@fuzz(400)
@given(st.lists(st.tuples(st.integers(0, len(SYNTHETIC) - 1), st.integers(0, 255)), min_size=1, max_size=4))
@example([(20, 1)])  # the header's copy of the rate 100.0000076 Hz: the rate is POINT:RATE's
def test_c3d_flipped_bytes(scratch, flips):
    """A flipped byte may leave a valid file (a letter of a label, a marker's coordinate or
    residual): then it reads; otherwise it is refused. Nothing else escapes, nothing crashes."""
    raw = bytearray(SYNTHETIC)
    for i, b in flips:
        raw[i] = b
    trial = read_or_refused(read_c3d, scratch / "flipped.c3d", bytes(raw))
    if trial is not None:
        assert trial.markers.positions.shape == (T, M, 3) and trial.markers.rate == 100.0
        assert not np.any(np.abs(trial.markers.positions) > 1e3)


# ----------------------------------------------------------------------------------------------
# TRC


def _trc_excerpt(frames: int, markers: int) -> bytes:
    """The bundled walking TRC cut to its first `frames` frames of its first `markers` markers."""
    lines = TRC.decode().split("\n")
    values = lines[2].split("\t")
    values[2], values[3], values[7] = str(frames), str(markers), str(frames)
    width = 2 + 3 * markers
    head = [
        lines[0],
        lines[1],
        "\t".join(values),
        "\t".join(lines[3].split("\t")[:width]),
        "\t".join(lines[4].split("\t")[:width]),
        "",
    ]
    rows = ["\t".join(ln.split("\t")[:width]) + "\t" for ln in lines[6 : 6 + frames]]
    return ("\n".join(head + rows) + "\n").encode()


TRC_SMALL = _trc_excerpt(12, 4)  # data on lines 7–18
TRC_WIDTH = 2 + 3 * 4


def test_untouched_trc_files_read(scratch):
    full = read_trc(OPENSIM / "subject01_walk1.trc")
    assert full.positions.shape == (151, 41, 3) and full.rate == 60.0
    assert read_trc(OPENSIM / "subject01_static.trc").positions.shape == (300, 49, 3)
    path = scratch / "small.trc"
    path.write_bytes(TRC_SMALL)
    small = read_trc(path)
    np.testing.assert_array_equal(small.positions, full.positions[:12, :4])
    np.testing.assert_array_equal(small.t, full.t[:12])


def _trc(change) -> bytes:
    """The small TRC with its lines (lists of fields) changed in place by `change(lines)`."""
    lines = _lines(TRC_SMALL, "\t")
    change(lines)
    return _join(lines, "\t")


def _trc_set(line: int, field: int, value: str) -> bytes:
    return _trc(lambda lines: lines[line].__setitem__(field, value))


def _trc_rows(change) -> bytes:
    """Every data row of the small TRC replaced by `change(fields)`."""
    return _trc(lambda lines: lines.__setitem__(slice(6, 18), [change(f) for f in lines[6:18]]))


ROW = st.integers(6, 17)  # a data line (0-based)
COORDINATE = st.integers(2, TRC_WIDTH - 1)
TRC_MANGLED = st.one_of(
    # header: line 1, DataRate, NumFrames, NumMarkers, Units, the names of line 4
    JUNK.filter(lambda x: not x.startswith("PathFileType")).map(lambda x: _trc_set(0, 0, x)),
    (BAD_RATE.map(str) | NOT_A_NUMBER).map(lambda r: _trc_set(2, 0, r)),
    (st.integers().filter(lambda n: n != 12).map(str) | NOT_AN_INT).map(lambda n: _trc_set(2, 2, n)),
    (st.integers().filter(lambda n: n != 4).map(str) | NOT_AN_INT).map(lambda n: _trc_set(2, 3, n)),
    JUNK.filter(lambda u: u.strip().lower() not in ("m", "mm", "cm")).map(lambda u: _trc_set(2, 4, u)),
    st.sampled_from([2, 5, 8, 11]).map(lambda i: _trc_set(3, i, "")),
    # values: a coordinate infinite, absurd (mm) or not a number; one coordinate of three missing
    st.tuples(ROW, COORDINATE, st.sampled_from(["inf", "-inf", "1e30", "-2e6"]) | NOT_A_NUMBER).map(
        lambda rfv: _trc_set(*rfv)
    ),
    st.tuples(ROW, COORDINATE, st.sampled_from(["", "nan", " "])).map(lambda rfv: _trc_set(*rfv)),
    # the time: missing, not a number, off the clock
    st.tuples(ROW, st.sampled_from(["", "nan", "inf"]) | NOT_A_NUMBER).map(lambda rv: _trc_set(rv[0], 1, rv[1])),
    st.tuples(ROW, st.floats(0.2, 0.9)).map(lambda rd: _trc_set(rd[0], 1, f"{(rd[0] - 6 + rd[1]) / 60:.6f}")),
    # columns: a field deleted from or added to a row; a column deleted or swapped with Time
    st.tuples(ROW, st.integers(0, TRC_WIDTH - 1)).map(
        lambda rf: _trc(lambda lines: lines.__setitem__(rf[0], _without(lines[rf[0]], rf[1])))
    ),
    st.tuples(ROW, st.integers(0, TRC_WIDTH), NOT_A_NUMBER | st.just("1.0")).map(
        lambda rfv: _trc(lambda lines: lines[rfv[0]].insert(rfv[1], rfv[2]))
    ),
    st.integers(1, TRC_WIDTH - 1).map(lambda c: _trc_rows(lambda f: _without(f, c))),
    COORDINATE.map(lambda c: _trc_rows(lambda f: _swapped(f, 1, c))),
)


@fuzz(600)
@given(st.integers(0, len(TRC) - 1))
def test_trc_truncated(scratch, n):
    """Refused — NumFrames rows are declared — unless the cut falls inside the last number of
    the last row: that number, shorter, is the only change."""
    trial = read_or_refused(read_trc, scratch / "cut.trc", TRC[:n])
    shorter = cut_value(TRC, n, b"\t")
    assert (trial is None) == (shorter is None and n < last_value(TRC, b"\t")[1])
    if trial is not None:
        expected = read_trc(OPENSIM / "subject01_walk1.trc").positions.copy()
        if shorter is not None:
            expected[-1, -1, -1] = shorter / 1e3
        np.testing.assert_array_equal(trial.positions, expected)


@fuzz(400)
@given(
    st.binary(max_size=2000)
    | st.text(max_size=300).map(str.encode)
    | st.binary(max_size=400).map(TRC_SMALL[:300].__add__)
)
@example(b"")
def test_trc_random_bytes(scratch, data):
    refused(read_trc, scratch / "noise.trc", data)


@fuzz(1100)
@given(TRC_MANGLED)
def test_trc_mangled(scratch, data):
    refused(read_trc, scratch / "mangled.trc", data)


# ----------------------------------------------------------------------------------------------
# OpenSim storage (.mot, .sto) and the ExternalLoads .xml


def _mot_excerpt(rows: int) -> bytes:
    """The bundled ground-reaction .mot cut to its first `rows` rows (nRows adjusted)."""
    lines = MOT.decode().split("\n")
    lines[2] = lines[2].replace("nRows=1501", f"nRows={rows}")
    return ("\n".join(lines[: 7 + rows]) + "\n").encode()


MOT_SMALL = _mot_excerpt(12)  # names on line 7, data on lines 8–19
MOT_NAMES = MOT.decode().split("\n")[6].split("\t")
CONSTANT = [5, 11, 13, 15]  # columns constant over the small .mot: both feet's COP height, a torque


def _read_mot(path):
    """`read_grf_mot` with the bundled ExternalLoads file."""
    return read_grf_mot(path, OPENSIM / "subject01_walk1_grf.xml")


def test_untouched_opensim_files_read(scratch):
    feet = read_grf_mot(OPENSIM / "subject01_walk1_grf.mot")
    assert set(feet) == {"right", "left"} and feet["right"].t.size == 1501
    path = scratch / "small.mot"
    path.write_bytes(MOT_SMALL)
    small = _read_mot(path)
    for side in feet:
        np.testing.assert_array_equal(small[side].force, feet[side].force[:12])
        assert small[side].contact.all()  # double support
    table = read_sto(path)
    assert table.names == tuple(MOT_NAMES) and table.values.shape == (12, 19)
    assert np.ptp(table.values[:, CONSTANT], axis=0).max() == 0


def _mot(change) -> bytes:
    lines = _lines(MOT_SMALL, "\t")
    change(lines)
    return _join(lines, "\t")


def _mot_set(line: int, field: int, value: str) -> bytes:
    return _mot(lambda lines: lines[line].__setitem__(field, value))


def _mot_rows(change) -> bytes:
    return _mot(lambda lines: lines.__setitem__(slice(7, 19), [change(f) for f in lines[7:19]]))


MOT_ROW = st.integers(7, 18)
MOT_MANGLED = st.one_of(
    # header: nRows, nColumns, inDegrees, endheader; the column names
    (st.integers().filter(lambda n: n != 12).map(str) | NOT_AN_INT).map(lambda n: _mot_set(2, 0, f"nRows={n}")),
    (st.integers().filter(lambda n: n != 19).map(str) | NOT_AN_INT).map(lambda n: _mot_set(3, 0, f"nColumns={n}")),
    JUNK.filter(lambda x: x.strip().lower() not in ("yes", "no")).map(lambda x: _mot_set(4, 0, f"inDegrees={x}")),
    JUNK.filter(lambda x: x.strip().lower() != "endheader").map(lambda x: _mot_set(5, 0, x)),
    JUNK.filter(lambda x: x.strip() != "time").map(lambda x: _mot_set(6, 0, x)),
    st.tuples(st.integers(1, 18), st.integers(0, 18))
    .filter(lambda ij: ij[0] != ij[1])
    .map(lambda ij: _mot_set(6, ij[0], MOT_NAMES[ij[1]])),
    st.integers(1, 18).map(lambda i: _mot(lambda lines: lines.__setitem__(6, _without(lines[6], i)))),
    st.sampled_from([1, 5, 9, 18]).map(lambda c: _mot(lambda lines: lines.__setitem__(6, _swapped(lines[6], 0, c)))),
    # values: NaN, infinite, absurd or not numbers; the time missing or running back
    st.tuples(
        MOT_ROW,
        st.integers(1, 18),
        st.sampled_from(["nan", "inf", "-inf", "1e30", "-1e30", "1e7"])
        | NOT_A_NUMBER.map(lambda x: "".join(x.split()) or "x"),
    ).map(lambda rfv: _mot_set(*rfv)),
    st.tuples(MOT_ROW, st.sampled_from(["nan", "inf", "", "abc"])).map(lambda rv: _mot_set(rv[0], 0, rv[1])),
    st.tuples(st.integers(8, 18), st.floats(0, 1)).map(  # back to, or before, the previous row's time
        lambda rd: _mot_set(rd[0], 0, f"{float(_lines(MOT_SMALL, chr(9))[rd[0] - 1][0]) - rd[1] / 600:.9g}")
    ),
    # columns: a value missing from a row, a column missing, time swapped with a constant column
    st.tuples(MOT_ROW, st.integers(0, 18)).map(
        lambda rf: _mot(lambda lines: lines.__setitem__(rf[0], _without(lines[rf[0]], rf[1])))
    ),
    st.integers(1, 18).map(lambda c: _mot_rows(lambda f: _without(f, c))),
    st.sampled_from(CONSTANT).map(lambda c: _mot_rows(lambda f: _swapped(f, 0, c))),
)


@fuzz(700)
@given(st.integers(0, len(MOT) - 1))
def test_mot_truncated(scratch, n):
    """Refused — nRows rows are declared — unless the cut falls inside the last number."""
    feet = read_or_refused(_read_mot, scratch / "cut.mot", MOT[:n])
    shorter = cut_value(MOT, n, b"\t")
    assert (feet is None) == (shorter is None and n < last_value(MOT, b"\t")[1])
    if feet is not None:
        expected = read_sto(OPENSIM / "subject01_walk1_grf.mot").values.copy()
        if shorter is not None:
            expected[-1, -1] = shorter
        np.testing.assert_array_equal(read_sto(scratch / "cut.mot").values, expected)


@fuzz(500)
@given(
    st.binary(max_size=2000)
    | st.text(max_size=300).map(str.encode)
    | st.binary(max_size=300).map(MOT_SMALL[:400].__add__)
)
@example(b"")
@example(b"endheader\n")
def test_sto_random_bytes(scratch, data):
    refused(read_sto, scratch / "noise.sto", data)


@fuzz(1000)
@given(MOT_MANGLED)
def test_mot_mangled(scratch, data):
    refused(_read_mot, scratch / "mangled.mot", data)


def _xml_read(scratch, data: bytes):
    """`read_grf_mot` of the small .mot with `data` as its ExternalLoads file (`loads.xml`)."""
    (scratch / "loads.mot").write_bytes(MOT_SMALL)
    (scratch / "loads.xml").write_bytes(data)
    return read_grf_mot(scratch / "loads.mot")


def _xml_refused(scratch, data: bytes) -> None:
    with pytest.raises(DataFileError) as info:
        _xml_read(scratch, data)
    assert "loads.xml" in str(info.value)


def _identifier(tag: bytes, replacement: bytes) -> bytes:
    """The XML with the first `<tag>`'s text replaced (``None``: the element removed)."""
    element = b"<" + tag + b">[^<]*</" + tag + b">"
    new = b"" if replacement is None else b"<" + tag + b">" + replacement + b"</" + tag + b">"
    return re.sub(element, new, XML, count=1)


IDENTIFIERS = [b"force_identifier", b"point_identifier", b"torque_identifier"]
XML_MANGLED = st.one_of(
    st.sampled_from([b"", b' name=""', b' name="left"']).map(lambda a: XML.replace(b' name="right"', a)),
    st.tuples(st.sampled_from(IDENTIFIERS), st.sampled_from([None, b"", b"  "])).map(lambda tr: _identifier(*tr)),
    st.tuples(st.sampled_from(IDENTIFIERS), st.text("abcxyz_", min_size=1, max_size=8)).map(
        lambda tj: _identifier(tj[0], b" ground_" + tj[1].encode() + b" ")
    ),
    st.just(XML.replace(b"> false <", b"> true <")),
    st.just(XML.replace(b"ExternalForce", b"ExternalLoad")),
    st.text(max_size=200).map(
        lambda x: b"<?xml version='1.0'?>\n<OpenSimDocument>" + x.encode() + b"</OpenSimDocument>"
    ),
)


def test_untouched_xml_reads(scratch):
    feet = _xml_read(scratch, XML)
    assert set(feet) == {"right", "left"} and feet["left"].notes == ("applied to calcn_l",)


@fuzz(1000)
@given(st.integers(0, len(XML) - 1))
def test_xml_truncated(scratch, n):
    """Refused, unless only the final line break is cut."""
    try:
        feet = _xml_read(scratch, XML[:n])
    except DataFileError as e:
        assert "loads.xml" in str(e) and n < len(XML.rstrip())
    else:
        assert n >= len(XML.rstrip()) and set(feet) == {"right", "left"}


@fuzz(500)
@given(
    st.binary(max_size=2000) | st.text(max_size=300).map(str.encode) | st.binary(max_size=300).map(XML[:600].__add__)
)
@example(b"")
def test_xml_random_bytes(scratch, data):
    _xml_refused(scratch, data)


@fuzz(600)
@given(XML_MANGLED)
def test_xml_mangled(scratch, data):
    _xml_refused(scratch, data)


# ----------------------------------------------------------------------------------------------
# CSV tables (none is bundled: these are the bundled TRC and .mot as `write_csv` writes them)


@pytest.fixture(scope="module")
def csv_files(scratch):
    """Text of `markers.csv` (40 frames of 8 markers, mm) and `reactions.csv` (both feet, 30
    samples), also written to `scratch`."""
    (scratch / "source.trc").write_bytes(_trc_excerpt(40, 8))
    table = read_trc(scratch / "source.trc").to_table()
    units = ("s",) + ("mm",) * (len(table.names) - 1)
    markers = Table(table.names, units, np.column_stack([table.values[:, 0], table.values[:, 1:] * 1e3]))
    (scratch / "source.mot").write_bytes(_mot_excerpt(30))
    feet = [g.to_table() for g in _read_mot(scratch / "source.mot").values()]
    reactions = Table(
        ("time",) + sum((t.names[1:] for t in feet), ()),
        ("s",) + sum((t.units[1:] for t in feet), ()),
        np.column_stack([feet[0].values[:, 0]] + [t.values[:, 1:] for t in feet]),
    )
    out = {}
    for kind, t in (("markers", markers), ("reactions", reactions)):
        write_csv(scratch / f"{kind}.csv", t)
        out[kind] = (scratch / f"{kind}.csv").read_bytes()
    return out


CSV_READERS = {"markers": read_csv_markers, "reactions": read_csv_reactions}


def test_untouched_csv_files_read(scratch, csv_files):
    markers = read_csv_markers(scratch / "markers.csv")
    assert markers.positions.shape == (40, 8, 3) and markers.rate == pytest.approx(60.0)
    np.testing.assert_allclose(markers.positions, read_trc(scratch / "source.trc").positions, rtol=1e-11)
    right, left = read_csv_reactions(scratch / "reactions.csv")
    assert (right.name, left.name) == ("right", "left") and left.contact.all()
    assert read_csv(scratch / "reactions.csv").values.shape == (30, 19)


def _csv_cut(text: bytes, n: int) -> tuple[int, float | None] | None:
    """What a CSV cut at `n` must read as — its whole data rows, the last perhaps with a shorter
    (or, left empty, a missing) last number — or ``None`` when it must be refused."""
    *whole, rest = text[:n].split(b"\n")
    if rest and whole and rest.count(b",") == whole[0].count(b","):  # inside the last field of a row
        last = rest.rsplit(b",", 1)[1].decode()
        return (
            (len(whole), float(last) if last.strip() else math.nan)
            if _parses(last, float) or not last.strip()
            else None
        )
    if rest or len(whole) < 2:  # a row cut short, or no data row
        return None
    return len(whole) - 1, None


@fuzz(400)
@given(st.sampled_from(sorted(CSV_READERS)), st.floats(0, 1, exclude_max=True))
def test_csv_truncated(scratch, csv_files, kind, where):
    """A table cut between rows is a shorter valid table (CSV declares no length); a cut inside
    the last field of a row leaves it a shorter number or empty (a missing value); any other cut
    is refused."""
    text = csv_files[kind]
    n = int(where * len(text))
    table = read_or_refused(read_csv, scratch / f"cut_{kind}.csv", text[:n])
    expected = _csv_cut(text, n)
    assert (table is None) == (expected is None)
    if table is not None:
        rows, last = expected
        values = read_csv(scratch / f"{kind}.csv").values[:rows].copy()
        if last is not None:
            values[-1, -1] = last
        np.testing.assert_array_equal(table.values, values)
        read_or_refused(CSV_READERS[kind], scratch / f"cut_{kind}.csv", text[:n])  # its own error, if any


@fuzz(400)
@given(st.binary(max_size=2000) | st.text(max_size=300).map(str.encode), st.sampled_from(sorted(CSV_READERS)))
@example(b"", "markers")
@example(b"time [s]\n", "reactions")
@example(b"\x00\x00,\n1,2\n", "markers")
@example(b'"\x00\n\x00', "markers")  # a quoted header name across lines
def test_csv_random_bytes(scratch, data, kind):
    refused(CSV_READERS[kind], scratch / "noise.csv", data)


def _is_clock(column: np.ndarray) -> bool:
    """Whether a column could pass for a time column: increasing in uniform steps."""
    step = (column[-1] - column[0]) / (column.size - 1)
    return bool(step > 0 and np.all(np.abs(column - column[0] - step * np.arange(column.size)) <= 0.1 * step))


def _csv_mangled(kind: str, text: bytes) -> st.SearchStrategy[bytes]:
    lines = _lines(text, ",")
    width, rows = len(lines[0]), len(lines) - 2  # the last line is empty
    names = [re.sub(r" \[.*\]", "", h) for h in lines[0]]
    values = np.array([[float(x) if x else math.nan for x in f] for f in lines[1 : rows + 1]])

    def changed(change) -> bytes:
        out = [list(f) for f in lines]
        change(out)
        return _join(out, ",")

    def set_(i: int, j: int, value: str) -> bytes:
        return changed(lambda out: out[i].__setitem__(j, value))

    def each_row(change) -> bytes:
        return changed(lambda out: out.__setitem__(slice(1, rows + 1), [change(f) for f in out[1 : rows + 1]]))

    row, col = st.integers(1, rows), st.integers(1, width - 1)
    unit = st.text("abcdefghijklmnopqrstuvwxyz.", max_size=5).filter(lambda u: u not in ("m", "mm", "cm", "N", "N.m"))
    number = st.sampled_from(["inf", "-inf", "1e30", "-1e30", "1e7"]) | NOT_A_NUMBER.map(
        lambda x: re.sub('[,"]', "", x).strip() or "x"
    ).filter(lambda x: not _parses(x, float))  # without its commas and quotes, '0"' is a number
    if kind == "markers":  # one coordinate of three missing
        missing = st.tuples(row, col).map(lambda ij: set_(*ij, ""))
    else:  # a force missing, or a centre of pressure where the foot stands on the plate
        missing = st.tuples(row, st.sampled_from([j for j, n in enumerate(names) if "_force_" in n or "_cop_" in n]))
        missing = missing.map(lambda ij: set_(*ij, ""))
    return st.one_of(
        # header: a unit; the time's unit; a name repeated, empty or a number; the header missing
        st.tuples(col, unit).map(lambda ju: set_(0, ju[0], f"{names[ju[0]]} [{ju[1]}]")),
        st.sampled_from(["h", "min", "", "m"]).map(lambda u: set_(0, 0, f"time [{u}]")),
        st.tuples(st.integers(0, width - 1), st.integers(0, width - 1))
        .filter(lambda ij: ij[0] != ij[1])
        .map(lambda ij: set_(0, ij[0], lines[0][ij[1]])),
        st.tuples(st.integers(0, width - 1), st.sampled_from(["", "  ", "1.5", "-3"])).map(lambda jv: set_(0, *jv)),
        st.just(_join(lines[1:], ",")),
        # values: infinite, absurd or not numbers; the time missing or off the clock; one missing
        st.tuples(row, col, number).map(lambda ijv: set_(*ijv)),
        st.tuples(row, st.sampled_from(["", "nan", "inf", "-1", "1e9", "x"])).map(lambda iv: set_(iv[0], 0, iv[1])),
        st.tuples(row, st.floats(0.3, 0.7)).map(
            lambda id_: set_(id_[0], 0, f"{values[id_[0] - 1, 0] + id_[1] / 60:.9g}")
        ),
        missing,
        # columns: a field missing from or added to a row, a column missing, time swapped with one
        st.tuples(row, st.integers(0, width - 1)).map(
            lambda ij: changed(lambda out: out.__setitem__(ij[0], _without(out[ij[0]], ij[1])))
        ),
        st.tuples(row, st.integers(0, width)).map(lambda ij: changed(lambda out: out[ij[0]].insert(ij[1], "1"))),
        st.integers(1, width - 1).map(lambda j: each_row(lambda f: _without(f, j))),
        st.sampled_from([j for j in range(1, width) if not _is_clock(values[:, j])]).map(
            lambda j: each_row(lambda f: _swapped(f, 0, j))
        ),
    )


@pytest.fixture(scope="module")
def csv_mangles(csv_files):
    return {kind: _csv_mangled(kind, text) for kind, text in csv_files.items()}


@fuzz(1300)
@given(st.data())
def test_csv_mangled(scratch, csv_mangles, data):
    kind = data.draw(st.sampled_from(sorted(CSV_READERS)))
    refused(CSV_READERS[kind], scratch / f"mangled_{kind}.csv", data.draw(csv_mangles[kind]))


# ----------------------------------------------------------------------------------------------
# TOML: marker maps and segment overrides


def _map_entries(m, text: bytes) -> list:
    """A marker map's entries in its file's order of tables."""
    tables = {"points": m.rules, "vectors": m.vectors, "aliases": m.aliases}
    return [(t, k, v) for t in re.findall(r"^\[(\w+)\]", text.decode(), re.M) for k, v in tables[t].items()]


@pytest.fixture(scope="module")
def maps():
    return {name: load_marker_map(name) for name in BUILTIN_MAPS}


def test_untouched_marker_maps_read(maps):
    gait, pig = maps["opensim-gait2354"], maps["plug-in-gait-lower"]
    assert (len(gait.rules), len(gait.vectors), gait.up, gait.forward) == (25, 4, "y", "+x")
    assert (len(pig.rules), len(pig.vectors)) == (18, 4) and pig.aliases and pig.up == "z"
    assert [len(_map_entries(m, TOML[name])) for name, m in maps.items()] == [29, 22 + len(pig.aliases)]


@fuzz(800)
@given(st.sampled_from(sorted(TOML)).flatmap(lambda n: st.tuples(st.just(n), st.integers(0, len(TOML[n]) - 1))))
def test_marker_map_truncated(scratch, maps, cut):
    """Refused, or — cut between entries — exactly the map's first entries (TOML declares no
    length; a model point the shorter map lacks is refused where the map is applied)."""
    name, n = cut
    m = read_or_refused(load_marker_map, scratch / f"cut_{BUILTIN_MAPS[name]}", TOML[name][:n], MarkerMapError)
    if m is not None:
        full, got = _map_entries(maps[name], TOML[name]), _map_entries(m, TOML[name])
        assert got == full[: len(got)] and (m.name, m.up, m.forward) == (
            maps[name].name,
            maps[name].up,
            maps[name].forward,
        )


@fuzz(500)
@given(
    st.binary(max_size=1000)
    | st.text(max_size=300).map(str.encode)
    | st.binary(max_size=200).map(TOML["opensim-gait2354"][:1500].__add__)
)
@example(b"")
@example(b"[points]\n")
@example(b"points = " + b"[" * 3000)
def test_marker_map_random_bytes(scratch, data):
    refused(load_marker_map, scratch / "noise.toml", data, MarkerMapError)


BAD_POINTS = [
    "1",
    "1.5",
    "nan",
    "inf",
    "true",
    "[]",
    "[1, 2]",
    '""',
    '" "',
    '["a", 3]',
    "{}",
    '{ hip = "nope", asis = ["a", "b"], sacrum = "c" }',
    '{ hip = "bell", asis = ["a"], sacrum = "s" }',
    '{ hip = "bell", asis = ["a", "b"] }',
    '{ hip = "bell", asis = ["a", "b"], sacrum = "s", psis = ["p", "q"] }',
    '{ hip = "bell", asis = ["a", "b"], psis = ["p"] }',
    '{ between = ["a"], at = 0.5 }',
    '{ between = ["a", "b"], at = nan }',
    '{ between = ["a", "b"], at = inf }',
    '{ between = ["a", "b"] }',
    '{ between = ["a", "b"], at = "half" }',
    '{ between = ["a", "b"], at = true }',
    '{ static = "a" }',
    '{ markers = "a", cluster = ["b", "c"] }',
    '{ markers = "a", cluster = ["b", "b", "c"] }',
    '{ markers = "a", colour = "red" }',
    '{ markers = "a", between = ["b", "c"], at = 0.5 }',
    '{ between = ["a", "b"], at = 0.5, side = "r" }',
]
BAD_VECTORS = [
    '"a"',
    '{ from = "a" }',
    '{ from = "a", to = "b", cluster = ["c"] }',
    '{ from = [], to = "b" }',
    '{ from = "a", to = "b", by = "c" }',
    "3",
]
BAD_ALIASES = ["1", "[]", '[""]', "[1]", '{ a = "b" }']
BAD_TOP = ["up = 5", 'up = "q"', 'forward = "sideways"', "name = 3", 'aliases = "x"', "vectors = 3", 'colour = "red"']
CYCLE = b'\nloop_a = { between = ["loop_b", "x"], at = 0.5 }\nloop_b = { between = ["loop_a", "y"], at = 0.5 }\n'


def _replace_entry(name: str, table: str, index: int, value: str) -> bytes:
    """Bundled map `name` with the value of the `index`-th entry of `[table]` replaced."""
    lines = TOML[name].decode().split("\n")
    begin = lines.index(f"[{table}]")
    end = next((i for i in range(begin + 1, len(lines)) if lines[i].startswith("[")), len(lines))
    entries = [i for i in range(begin + 1, end) if " = " in lines[i] and not lines[i].startswith("#")]
    i = entries[index % len(entries)]
    lines[i] = lines[i].split(" = ", 1)[0] + " = " + value
    return "\n".join(lines).encode()


def _with_cycle(name: str) -> bytes:
    """Two points of bundled map `name` defined from each other."""
    if name == "plug-in-gait-lower":  # [points] is its last table
        return TOML[name] + CYCLE
    return TOML[name].replace(b"[vectors]", CYCLE + b"[vectors]")


MAP_MANGLED = st.one_of(
    st.tuples(st.sampled_from(sorted(TOML)), st.integers(0, 100), st.sampled_from(BAD_POINTS)).map(
        lambda niv: _replace_entry(niv[0], "points", *niv[1:])
    ),
    st.tuples(st.integers(0, 3), st.sampled_from(BAD_VECTORS)).map(
        lambda iv: _replace_entry("opensim-gait2354", "vectors", *iv)
    ),
    st.tuples(st.integers(0, 20), st.sampled_from(BAD_ALIASES)).map(
        lambda iv: _replace_entry("plug-in-gait-lower", "aliases", *iv)
    ),
    st.tuples(st.sampled_from(sorted(TOML)), st.sampled_from(BAD_TOP)).map(
        lambda nt: nt[1].encode() + b"\n" + re.sub(rb"^(name|up|forward) = .*$", b"", TOML[nt[0]], flags=re.M)
    ),
    st.sampled_from(sorted(TOML)).map(lambda n: TOML[n].replace(b"[points]", b"[point]")),
    st.sampled_from(sorted(TOML)).map(lambda n: TOML[n].replace(b"[points]\n", b"")),
    st.sampled_from(sorted(TOML)).map(_with_cycle),
)


@fuzz(800)
@given(MAP_MANGLED)
def test_marker_map_mangled(scratch, data):
    refused(load_marker_map, scratch / "mangled_map.toml", data, MarkerMapError)


# No overrides file is bundled: this one follows the example of `gaitjax.models.anthropometry`.
OVERRIDES = b"""# measured on the subject
[segments.thigh_r]
length = 0.43
mass = 9.5
com = 0.42
inertia = [0.16, 0.03, 0.16]

[segments.shank_r]
mass = 3.1
inertia = 0.042
"""


def _read_overrides(path):
    return load_overrides(path, SEGMENTS)


def _overrides_cut(n: int) -> dict | None:
    """What the overrides cut at `n` must read as — segment → {key: value} of the entries left,
    the last perhaps a shorter number — or ``None`` when it must be refused (a line cut into
    something that is not TOML, a table left empty, a length, mass or inertia cut to 0)."""
    *whole, rest = OVERRIDES[:n].decode().split("\n")
    if not _parses(rest, tomllib.loads):
        return None
    out, segment = {}, None
    for line in whole + [rest]:
        if line.startswith("[segments."):
            segment = out.setdefault(line[len("[segments.") : -1], {})
        elif " = " in line:
            segment.update(tomllib.loads(line))
    zero = any(v == 0 for e in out.values() for k, v in e.items() if k != "com")
    return out if out and all(out.values()) and not zero else None


@fuzz(700)
@given(st.integers(0, len(OVERRIDES) - 1))
def test_overrides_truncated(scratch, n):
    """Refused, or — cut between entries or inside the last number — the entries left."""
    out = read_or_refused(_read_overrides, scratch / "cut_subject.toml", OVERRIDES[:n], AnthropometryError)
    expected = _overrides_cut(n)
    assert (out is None) == (expected is None)
    if out is not None:
        got = {s: {k: v for k, v in vars(o).items() if v is not None} for s, o in out.items()}
        assert got == {
            s: {k: tuple(v) if isinstance(v, list) else v for k, v in e.items()} for s, e in expected.items()
        }


@fuzz(500)
@given(st.binary(max_size=600) | st.text(max_size=200).map(str.encode))
@example(b"")
@example(b"[segments]\n")
@example(b"a = " + b"{ b = " * 2000)
def test_overrides_random_bytes(scratch, data):
    refused(_read_overrides, scratch / "noise_subject.toml", data, AnthropometryError)


def _override(line: str, value: str) -> bytes:
    """The overrides with the first `line` (its start, e.g. "mass = ") given `value`."""
    return re.sub(f"^{re.escape(line)}.*$".encode(), (line + value).encode(), OVERRIDES, count=1, flags=re.M)


NOT_POSITIVE = st.sampled_from(["nan", "inf", "-inf", "0", "0.0", "-1.5", '"9.5"', "true", "[]", "{}"])
NOT_POSITIVE |= st.floats(max_value=0.0).map(repr)
TOO_LARGE = {"length": ["2.6", "43", "170", "1e30"], "mass": ["301", "9500", "1e30"]}  # m, kg: more than a subject
OVERRIDES_MANGLED = st.one_of(
    st.sampled_from(["length", "mass"]).flatmap(
        lambda k: (NOT_POSITIVE | st.sampled_from(TOO_LARGE[k])).map(lambda v: _override(f"{k} = ", v))
    ),
    st.sampled_from(["nan", "-0.1", "1.01", "inf", "2", '"0.4"']).map(lambda v: _override("com = ", v)),
    st.sampled_from(
        [
            "[0.16, 0.03]",
            "[0.16, nan, 0.16]",
            "[0.16, 0.03, -1]",
            "[1e30, 1, 1]",
            "0",
            "nan",
            '"x"',
            "[0.16, 0.03, 0.16, 0.1]",
            "[[0.1], 0.2, 0.3]",
            "1e30",
        ]
    ).map(lambda v: _override("inertia = ", v)),
    st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=10)
    .filter(lambda k: k not in ("length", "mass", "com", "inertia"))
    .map(lambda k: OVERRIDES + f"{k} = 1.0\n".encode()),
    st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=10)
    .filter(lambda k: k not in SEGMENTS)
    .map(lambda k: OVERRIDES.replace(b"[segments.shank_r]", f"[segments.{k}]".encode())),
    st.sampled_from([b"[segment.thigh_r]", b"[thigh_r]", b"segments = 3\n[x]"]).map(
        lambda h: OVERRIDES.replace(b"[segments.thigh_r]", h)
    ),
    st.just(OVERRIDES.replace(b"[segments.shank_r]\nmass = 3.1", b"[segments]\nshank_r = 3.1\nx = 1")),
)


@fuzz(900)
@given(OVERRIDES_MANGLED)
def test_overrides_mangled(scratch, data):
    refused(_read_overrides, scratch / "mangled_subject.toml", data, AnthropometryError)
