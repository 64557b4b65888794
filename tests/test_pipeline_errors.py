"""Bad input through `gaitjax.pipeline.analyze_trial` and `gaitjax analyze`: each is refused
before any JAX work with a message naming the file, the marker or channel and the frames.

Where the input is good enough to pass every check, the JAX stages are cut off by replacing
`gaitjax.pipeline.subject.whole_body` (the first JAX step) with a stub that raises `_Stop`, so these
tests stay fast and never run the full pipeline."""

import subprocess
import sys
import tomllib
import warnings
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest

from gaitjax.pipeline import ground, subject
from gaitjax.cli import main
from gaitjax.landmarks import guess_marker_map
from gaitjax.examples import walking_example
from gaitjax.io import (
    AssignmentError,
    GroundReactions,
    MarkerError,
    MarkerTrial,
    PlateNotTouchedWarning,
    RateWarning,
    Table,
    TimeBaseError,
    UnitsError,
    read_c3d,
    read_csv_reactions,
    resample_reactions,
    write_csv,
)
from gaitjax.kinematics import MissingDataError
from gaitjax.landmarks import MarkerMapError, builtin_map, load_marker_map
from gaitjax.pipeline import analyze_trial
from gaitjax.signal import GapError

DATA = resources.files("gaitjax.examples") / "data"
TRC = str(DATA / "opensim_subject01" / "subject01_walk1.trc")
STATIC = str(DATA / "opensim_subject01" / "subject01_static.trc")
MOT = str(DATA / "opensim_subject01" / "subject01_walk1_grf.mot")
GAIT_RAW = str(DATA / "c3d" / "gait-raw.c3d")
BMC = str(DATA / "c3d" / "BMC_Gait.c3d")
#: The walking trial's static trial and subject, as `gaitjax analyze` takes them.
WALKING_SUBJECT = ("--static", STATIC, "--mass", 72.6, "--height", 1.8)
PIG = resources.files("gaitjax.landmarks") / "maps" / "plug_in_gait_lower.toml"


class _Stop(Exception):
    """Raised in place of the JAX stages: everything before them passed."""


@pytest.fixture(scope="module")
def walking():
    return walking_example()


@pytest.fixture
def no_jax(monkeypatch):
    """Stop `analyze_trial` at its first JAX step; record what `assign_plates` returned."""
    seen = {}
    assign = ground.assign_plates

    def record(*args, **kwargs):
        seen["reactions"] = assign(*args, **kwargs)
        return seen["reactions"]

    def stop(*args, **kwargs):
        raise _Stop

    monkeypatch.setattr(ground, "assign_plates", record)
    monkeypatch.setattr(subject, "whole_body", stop)
    return seen


def _analyze(ex, *, markers=None, plates=None, static="default", marker_map=None):
    return analyze_trial(
        ex.markers if markers is None else markers,
        ex.plates if plates is None else plates,
        marker_map=marker_map or builtin_map("opensim-gait2354"),
        static=ex.static if static == "default" else static,
        mass=ex.mass,
        height=ex.height,
    )


def _cli(capsys, *args):
    code = main(["analyze", *map(str, args)])
    return code, capsys.readouterr().err


def _without(trial: MarkerTrial, name: str) -> MarkerTrial:
    keep = [i for i, n in enumerate(trial.names) if n != name]
    return replace(trial, names=tuple(trial.names[i] for i in keep), positions=trial.positions[:, keep])


def _with_gap(trial: MarkerTrial, name: str, frames: slice) -> MarkerTrial:
    pos = trial.positions.copy()
    pos[frames, trial.index(name)] = np.nan
    return replace(trial, positions=pos)


def _reactions_table(plates, shift=0.0) -> Table:
    """Every plate's `to_table` columns side by side under one time column."""
    tables = [p.to_table() for p in plates]
    names = ("time",) + sum((t.names[1:] for t in tables), ())
    units = ("s",) + sum((t.units[1:] for t in tables), ())
    values = np.column_stack([tables[0].values[:, 0] + shift] + [t.values[:, 1:] for t in tables])
    return Table(names, units, values)


def test_the_good_trial_passes_every_check(walking, no_jax):
    """The reference for the tests below: the bundled trial reaches the JAX stages, both plates
    go to their own foot."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(_Stop):
            _analyze(walking)
    reactions = no_jax["reactions"]
    assert {(c.plate, c.side) for c in reactions.contacts} == {("right", "right"), ("left", "left")}
    assert reactions.untouched == ()


# A marker named in the map but absent.


def test_marker_in_the_map_absent_from_the_trial(walking):
    with pytest.raises(
        MarkerError,
        match=r"subject01_walk1\.trc: no marker R\.Heel \(for heel_r\), which bundled map "
        r"'opensim-gait2354' needs \(151 frames, markers: R\.ASIS",
    ):
        _analyze(walking, markers=_without(walking.markers, "R.Heel"))
    with pytest.raises(MarkerError, match=r"marker 'R\.Thigh\.Rear' is not in .*subject01_static\.trc.*'knee_r'"):
        _analyze(walking, static=_without(walking.static, "R.Thigh.Rear"))
    with pytest.raises(MarkerError, match=r"marker 'R\.Knee\.Med' is not in .*subject01_static.*'knee_r'"):
        _analyze(walking, static=_without(walking.static, "R.Knee.Med"))
    with pytest.raises(MarkerMapError, match=r"carries knee_r, .*pass the static trial \(--static\)"):
        _analyze(walking, static=None)
    with pytest.raises(MarkerMapError, match=r"subject01_static\.trc has up axis \+z but .*walk1\.trc has \+y"):
        _analyze(walking, static=replace(walking.static, up="+z"))


def test_cli_marker_absent(walking, tmp_path, capsys):
    csv = tmp_path / "walk_noheel.csv"
    write_csv(csv, _without(walking.markers, "R.Heel").to_table())
    code, err = _cli(
        capsys,
        "--markers",
        csv,
        "--forces",
        MOT,
        "--static",
        STATIC,
        "--marker-map",
        "opensim-gait2354",
        "--mass",
        72.6,
        "--height",
        1.8,
        "--out",
        tmp_path / "out",
    )
    assert code == 2
    assert "gaitjax analyze: " in err and "walk_noheel.csv: no marker R.Heel (for heel_r)" in err
    assert not (tmp_path / "out" / "moments.csv").exists()


def test_aliases_are_honoured_by_analyze_trial(walking, no_jax):
    """The map names V.Sacral, the lab calls it SACR, the map's alias says so: the trial passes
    the marker checks and fails only on the force file's time base (shifted 10 s)."""
    rename = lambda tr: replace(tr, names=tuple("SACR" if n == "V.Sacral" else n for n in tr.names))  # noqa: E731
    m = replace(builtin_map("opensim-gait2354"), aliases={"V.Sacral": ("SACR",)})
    with pytest.raises(TimeBaseError):
        _analyze(
            walking,
            markers=rename(walking.markers),
            static=rename(walking.static),
            marker_map=m,
            plates=[replace(p, t=p.t + 10.0) for p in walking.plates],
        )


# NaN gaps over the limit.


def test_gap_over_the_limit_names_marker_and_frames(walking):
    """A 1 s gap (60 frames) in the middle of one marker; the limit is 0.2 s (12 frames)."""
    bad = _with_gap(walking.markers, "R.Thigh.Front", slice(60, 120))
    with pytest.raises(
        GapError, match=r"max_gap = 12 frames: R\.Thigh\.Front at file frames 60–119 \(1\.000–1\.983 s, 60 frames\)"
    ):
        _analyze(walking, markers=bad)
    short = _with_gap(walking.markers, "R.Thigh.Front", slice(60, 70))  # 10 frames: filled
    with pytest.raises(TimeBaseError):  # gets past the gap filling (plates shifted to stop early)
        _analyze(walking, markers=short, plates=[replace(p, t=p.t + 10.0) for p in walking.plates])


def test_gap_message_names_the_file(walking):
    with pytest.raises(GapError, match=r"subject01_walk1\.trc"):
        _analyze(walking, markers=_with_gap(walking.markers, "R.Thigh.Front", slice(60, 120)))


def test_gap_frames_are_the_file_frames_after_trimming(walking):
    bad = _with_gap(walking.markers, "R.Thigh.Front", slice(60, 120))
    pos = bad.positions.copy()
    pos[:10] = np.nan  # every marker missing in the first 10 frames: trimmed off
    with pytest.raises(GapError, match=r"R\.Thigh\.Front at file frames 60–119 \(1\.000–1\.983 s, 60 frames\)"):
        _analyze(walking, markers=replace(bad, positions=pos))


def test_cli_gap_over_the_limit(walking, tmp_path, capsys):
    csv = tmp_path / "walk_gap.csv"
    write_csv(csv, _with_gap(walking.markers, "L.Shank.Rear", slice(45, 105)).to_table())
    code, err = _cli(
        capsys,
        "--markers",
        csv,
        "--forces",
        MOT,
        *WALKING_SUBJECT,
        "--out",
        tmp_path / "out",
    )
    assert code == 2
    assert "L.Shank.Rear at file frames 45–104 (0.750–1.733 s, 60 frames)" in err


def test_marker_never_seen_is_named():
    trial = read_c3d(GAIT_RAW)
    no_heels = {"points": {n: r for n, r in tomllib.loads(PIG.read_text())["points"].items() if "heel" not in n}}
    no_heels["points"] |= {"heel_r": "RHEE", "heel_l": "LHEE"}  # no fallbacks: the heels must be seen
    with pytest.raises(MissingDataError, match=r"gait-raw\.c3d: marker\(s\) RHEE, LHEE are in no frame"):
        analyze_trial(
            trial.markers,
            [p.reactions for p in trial.plates],
            marker_map=load_marker_map(no_heels),
            mass=70.0,
            height=1.7,
            model="lower-body",
        )
    with pytest.raises(
        MarkerMapError,
        match=r"plug-in-gait-lower' does not define the whole-body model's point\(s\) "
        r"thoracolumbar, .*; add them to \[points\], or choose another model \(--model",
    ):
        analyze_trial(
            trial.markers,
            [p.reactions for p in trial.plates],
            marker_map=builtin_map("plug-in-gait-lower"),
            mass=70.0,
            height=1.7,
        )


# A force file at another time base or rate.


def test_force_file_on_another_time_base(walking):
    later = [replace(p, t=p.t + 10.0) for p in walking.plates]
    with pytest.raises(
        TimeBaseError,
        match=r"subject01_walk1_grf\.mot: right spans 10\.0000–12\.5000 s at 600 Hz, but frames 0–150 of "
        r".*subject01_walk1\.trc \(0\.0000–2\.5000 s\) lie outside it",
    ):
        _analyze(walking, plates=later)
    short = [
        replace(p, t=p.t[:900], force=p.force[:900], cop=p.cop[:900], free_moment=p.free_moment[:900])
        for p in walking.plates
    ]
    with pytest.raises(TimeBaseError, match=r"right spans 0\.0000–1\.4983 s .* frames 90–150 of .*walk1\.trc"):
        _analyze(walking, plates=short)
    # A plate clock in milliseconds spans the marker times: warned about, then refused when its
    # (stretched) centre of pressure is nowhere near a foot.
    in_ms = [replace(p, t=p.t * 1000.0, rate=p.rate / 1000.0) for p in walking.plates]
    with pytest.warns(RateWarning, match=r"grf\.mot: (right|left) at 0\.6 Hz is not an integer multiple of .* 60 Hz"):
        with pytest.raises(AssignmentError, match=r"grf\.mot: \w+, frames .*from the centre of pressure.*units"):
            _analyze(walking, plates=in_ms)


def test_force_file_at_a_rate_not_a_multiple(walking, no_jax):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RateWarning)
        at700 = [resample_reactions(p, np.arange(1751) / 700.0, cutoff=50.0) for p in walking.plates]
    with pytest.warns(
        RateWarning, match=r"grf\.mot: (right|left) at 700 Hz is not an integer multiple of .*walk1\.trc at 60"
    ):
        with pytest.raises(_Stop):
            _analyze(walking, plates=at700)


def test_cli_force_csv_on_another_time_base(walking, tmp_path, capsys):
    csv = tmp_path / "grf_later.csv"
    write_csv(csv, _reactions_table(walking.plates, shift=10.0))
    code, err = _cli(
        capsys,
        "--markers",
        TRC,
        "--forces",
        csv,
        *WALKING_SUBJECT,
        "--out",
        tmp_path / "out",
    )
    assert code == 2
    assert "grf_later.csv: right spans 10.0000–12.5000 s" in err and "frames 0–150 of" in err


# Missing units.


def test_cli_trc_without_units(tmp_path, capsys):
    lines = open(TRC).read().splitlines()
    lines[2] = lines[2].replace("\tmm\t", "\t\t")
    trc = tmp_path / "nounits.trc"
    trc.write_text("\n".join(lines))
    code, err = _cli(
        capsys,
        "--markers",
        trc,
        "--forces",
        MOT,
        *WALKING_SUBJECT,
        "--out",
        tmp_path / "out",
    )
    assert code == 2
    assert "nounits.trc: the header (Units) declares no units" in err and "units='mm'" in err


def test_the_gaitjax_command_exits_with_mains_code_and_its_whole_output(tmp_path):
    """``gaitjax`` (`gaitjax.cli.run`) leaves without Python's teardown: its exit code and every
    line it printed still arrive."""
    trc = tmp_path / "broken.trc"
    trc.write_text("PathFileType\t4\t(X/Y/Z)\tbroken.trc\nnot a TRC file\n")
    argv = ["analyze", "--markers", str(trc), "--forces", MOT, "--out", str(tmp_path / "out")]
    done = subprocess.run([sys.executable, "-m", "gaitjax.cli", *argv], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.startswith("gaitjax analyze: ") and "broken.trc" in done.stderr
    done = subprocess.run([sys.executable, "-m", "gaitjax.cli", "model", "sagittal"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.count("\n") >= 3


def test_cli_csv_markers_without_units(walking, tmp_path, capsys):
    table = walking.markers.to_table()
    csv = tmp_path / "nounits.csv"
    write_csv(csv, replace(table, units=("s",) + (None,) * (len(table.names) - 1)))
    code, err = _cli(
        capsys,
        "--markers",
        csv,
        "--forces",
        MOT,
        *WALKING_SUBJECT,
        "--out",
        tmp_path / "out",
    )
    assert code == 2
    assert "nounits.csv: marker columns (e.g. R.ASIS_x) declares no units" in err


def test_force_csv_without_units(walking, tmp_path, capsys):
    table = _reactions_table(walking.plates)
    csv = tmp_path / "grf_nounits.csv"
    write_csv(csv, replace(table, units=("s",) + (None,) * (len(table.names) - 1)))
    with pytest.raises(UnitsError, match=r"grf_nounits\.csv: right force columns are in \['None'\]; expected \[N\]"):
        read_csv_reactions(csv)
    code, err = _cli(
        capsys,
        "--markers",
        TRC,
        "--forces",
        csv,
        *WALKING_SUBJECT,
        "--out",
        tmp_path / "out",
    )
    assert code == 2 and "grf_nounits.csv: right force columns" in err


# An unknown marker set.


def test_cli_unknown_marker_set(walking, tmp_path, capsys):
    renamed = replace(walking.markers, names=tuple(f"M{i:02d}" for i in range(len(walking.markers.names))))
    csv = tmp_path / "lab42.csv"
    write_csv(csv, renamed.to_table())
    code, err = _cli(
        capsys, "--markers", csv, "--forces", MOT, "--mass", 72.6, "--height", 1.8, "--out", tmp_path / "out"
    )
    assert code == 2
    assert "lab42.csv: unknown marker set (none of the bundled maps opensim-gait2354, plug-in-gait-lower" in err
    assert "--marker-map MAP.toml" in err


def test_guess_map_recognises_the_bundled_sets(walking):
    assert guess_marker_map(walking.markers).source == "bundled map 'opensim-gait2354'"
    assert guess_marker_map(read_c3d(GAIT_RAW).markers).source == "bundled map 'plug-in-gait-lower'"


def test_guess_map_honours_aliases():
    assert guess_marker_map(read_c3d(BMC).markers).source == "bundled map 'plug-in-gait-lower'"


def test_cli_usage_errors(tmp_path, capsys):
    code, err = _cli(capsys, "--markers", TRC, "--out", tmp_path)
    assert code == 2 and "--markers needs --forces too" in err
    code, err = _cli(capsys, "--fit-acceleration", 1000, "--out", tmp_path / "a")
    assert code == 2 and "--fit-acceleration weighs the dynamics pass: add --fit" in err
    code, err = _cli(capsys, "--fit", "--fit-acceleration", -1, "--out", tmp_path / "b")
    assert code == 2 and "--fit-acceleration must be 0 or more, got -1" in err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()  # refused before any work
    code, err = _cli(capsys, "--markers", TRC, "--forces", MOT, "--out", tmp_path)
    assert code == 2 and "subject01_walk1.trc records no subject mass or height" in err
    assert "give --mass and --height" in err
    code, err = _cli(
        capsys, "--markers", tmp_path / "walk.xyz", "--forces", MOT, "--mass", 70, "--height", 1.7, "--out", tmp_path
    )
    assert code == 2 and "walk.xyz: unknown marker file type .xyz" in err
    code, err = _cli(
        capsys, "--markers", TRC, "--forces", tmp_path / "grf.txt", "--mass", 70, "--height", 1.7, "--out", tmp_path
    )
    assert code == 2 and "grf.txt: unknown force file type .txt" in err
    code, err = _cli(
        capsys,
        "--markers",
        TRC,
        "--forces",
        MOT,
        "--marker-map",
        tmp_path / "none.toml",
        "--mass",
        70,
        "--height",
        1.7,
        "--out",
        tmp_path,
    )
    assert code == 2 and "none.toml not found" in err
    code, err = _cli(
        capsys,
        "--markers",
        GAIT_RAW,
        "--forces",
        GAIT_RAW,
        "--mass",
        70,
        "--height",
        1.7,
        "--model",
        "whole-body",
        "--out",
        tmp_path,
    )
    assert code == 2 and "does not define the whole-body model's point(s) thoracolumbar" in err
    with pytest.raises(SystemExit) as stop:
        main(["analyze", "--example", "walking", "--cutoff", "-3", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert (
        stop.value.code == 2 and "--cutoff: must be 'auto', 'residual', 'dynamic' or a positive frequency in Hz" in err
    )


# A plate never touched.


def test_plate_never_touched_is_reported(walking, no_jax):
    """A third plate of zeros beside the two feet's: a `PlateNotTouchedWarning` naming it, and
    the `FootReactions.untouched` that `summary.checks["plates_untouched"]` lists."""
    g = walking.plates[0]
    zeros = np.zeros_like(g.force)
    idle = GroundReactions(
        "plate 3", g.t, zeros, zeros + np.nan, zeros, g.up, g.floor, g.threshold, g.rate, "extra_plate.mot"
    )
    with pytest.warns(PlateNotTouchedWarning, match=r"extra_plate\.mot: plate 3 never reaches 20 N over frames 0–150"):
        with pytest.raises(_Stop):
            _analyze(walking, plates=[*walking.plates, idle])
    reactions = no_jax["reactions"]
    assert reactions.untouched == ("plate 3",)
    assert {(c.plate, c.side) for c in reactions.contacts} == {("right", "right"), ("left", "left")}


# CSV ground reactions: `GroundReactions.to_table` → `write_csv` → `read_csv_reactions`.


def _round_trip(walking, tmp_path):
    csv = tmp_path / "grf.csv"
    write_csv(csv, _reactions_table(walking.plates))
    back = read_csv_reactions(csv, up=walking.plates[0].up)
    assert [b.name for b in back] == ["right", "left"]
    return back


def test_csv_reactions_round_trip_keeps_the_wrench(walking, tmp_path):
    for g, b in zip(walking.plates, _round_trip(walking, tmp_path), strict=True):
        assert (b.rate, b.floor, b.threshold, b.up) == (g.rate, g.floor, g.threshold, g.up)
        np.testing.assert_allclose(b.t, g.t, rtol=0, atol=1e-11)  # written with 12 significant digits
        np.testing.assert_array_equal(b.contact, g.contact)
        np.testing.assert_allclose(b.force, g.force, rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(b.moment(), g.moment(), rtol=1e-10, atol=1e-9)
        # Where the file's free moment is vertical (most of stance) COP and free moment come back.
        vertical = g.contact & (np.abs(g.free_moment[:, [0, 2]]).max(axis=1) == 0.0)
        assert vertical.sum() > 0.8 * g.contact.sum()
        np.testing.assert_allclose(b.cop[vertical], g.cop[vertical], atol=1e-9)
        np.testing.assert_allclose(b.free_moment[vertical], g.free_moment[vertical], atol=1e-8)


@pytest.mark.xfail(
    strict=True,
    reason="read_grf_mot keeps the .mot's horizontal torque components (up to 2 N·m right, 6.9 N·m left) "
    "in free_moment; read_csv_reactions rebuilds COP and free moment from the wrench on the floor plane, "
    "so those frames come back with the COP moved (up to 63 mm) and a vertical-only free moment",
)
def test_csv_reactions_round_trip_is_exact(walking, tmp_path):
    for g, b in zip(walking.plates, _round_trip(walking, tmp_path), strict=True):
        np.testing.assert_allclose(b.cop, g.cop, atol=1e-9)
        np.testing.assert_allclose(b.free_moment, g.free_moment, atol=1e-8)
