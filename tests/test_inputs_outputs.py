"""Axes, units, output folders and messages, built from the bundled trials: the vertical axis
given (`--up`, a marker map's `up`) reaches every reader and a wrong one is refused; `--units`
reads a file without a declared unit; an output folder that cannot be written is refused
before any work, and one written holds one run's files, all of them; times in milliseconds
and force files a fraction of a sample short get a message or a note, not a traceback.

Runs that pass every check are cut off at the first JAX step (`_Stop`, as in
`tests/test_pipeline_errors.py`); the outputs are written from the ISB running example's
sagittal result (61 frames)."""

import os
import re
import warnings
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest

from gaitjax import report
from gaitjax.cli import main
from gaitjax.examples import isb_running, walking_example
from gaitjax.examples.isb import SEGMENTS
from gaitjax.io import (
    AxesError,
    EdgeWarning,
    GroundReactions,
    OutputError,
    PlateNotTouchedWarning,
    TimeBaseError,
    assign_plates,
    collected_warnings,
    read_csv_markers,
    read_grf_mot,
    read_sto,
    write_csv,
)
from gaitjax.landmarks import builtin_map
from gaitjax.pipeline import analyze_sagittal, analyze_trial, subject
from gaitjax.pipeline.inputs import read_lab_files

DATA = resources.files("gaitjax.examples") / "data"
TRC = str(DATA / "opensim_subject01" / "subject01_walk1.trc")
STATIC = str(DATA / "opensim_subject01" / "subject01_static.trc")
MOT = str(DATA / "opensim_subject01" / "subject01_walk1_grf.mot")
GAIT_RAW = str(DATA / "c3d" / "gait-raw.c3d")
SUBJECT = ("--static", STATIC, "--mass", "72.6", "--height", "1.8")


class _Stop(Exception):
    """Raised in place of the JAX stages: everything before them passed."""


@pytest.fixture
def no_jax(monkeypatch):
    def stop(*args, **kwargs):
        raise _Stop

    monkeypatch.setattr(subject, "whole_body", stop)
    monkeypatch.setattr(subject, "lower_body", stop)


@pytest.fixture(scope="module")
def walking():
    return walking_example()


def _analyze(*args):
    return main(["analyze", *map(str, args)])


# Axes.


def test_up_z_on_the_y_up_trial_is_refused_naming_the_axis(tmp_path, capsys):
    """The bundled trial is y up; read as z up it would give wrong moments: refused, saying the
    hips lie above the ankles along +y."""
    code = _analyze("--markers", TRC, "--forces", MOT, *SUBJECT, "--up", "z", "--out", tmp_path / "out")
    err = capsys.readouterr().err.splitlines()[-1]  # after the stages' progress lines
    assert code == 2 and err.startswith("gaitjax analyze: ")
    assert "read with the vertical axis +z" in err and "the lab's vertical is +y; pass --up y" in err
    assert not (tmp_path / "out").exists()


def _z_up(trial):
    """The trial turned into z-up lab axes (x forward, y left, z up), its `up` saying so."""
    return replace(trial.to_lab("z"), up="+z")


def test_the_marker_maps_up_is_the_vertical_of_files_that_record_none(walking, tmp_path, no_jax):
    """A z-up CSV of the walking trial is read as z up under a map that says ``up = "z"`` and
    passes every check; under the bundled map (``up = "y"``) it is refused by the axes check;
    and the .mot, y up, is refused beside z-up markers."""
    csv, static = tmp_path / "walk_z.csv", tmp_path / "static_z.csv"
    write_csv(csv, _z_up(walking.markers).to_table())
    write_csv(static, _z_up(walking.static).to_table())
    plates = [p.to_lab("z") for p in walking.plates]
    z_map = tmp_path / "gait2354_z.toml"
    bundled = (resources.files("gaitjax.landmarks") / "maps" / "opensim_gait2354.toml").read_text()
    z_map.write_text(bundled.replace('up = "y"', 'up = "z"'))
    with pytest.raises(TimeBaseError, match=r"right's vertical axis is \+y but that of .*walk_z\.csv is \+z"):
        read_lab_files(csv, MOT, static=static, marker_map=str(z_map))
    files = read_lab_files(csv, GAIT_RAW, static=static, marker_map=str(z_map))  # any z-up plates
    assert files.markers.up == files.static.up == "+z" and files.model == "whole-body"
    with pytest.raises(_Stop):
        analyze_trial(files.markers, plates, marker_map=files.marker_map, static=files.static, mass=72.6, height=1.8)
    plain = read_lab_files(csv, GAIT_RAW, static=static, up="z", marker_map="opensim-gait2354")
    assert plain.markers.up == "+z"  # --up wins over the map's y
    guessed = read_lab_files(csv, MOT, static=static)
    assert guessed.markers.up == "+y"  # the guessed bundled map says y
    with pytest.raises(AxesError, match=r"walk_z\.csv: read with the vertical axis \+y.*pass --up z"):
        analyze_trial(
            guessed.markers,
            guessed.plates,
            marker_map=guessed.marker_map,
            static=guessed.static,
            mass=72.6,
            height=1.8,
        )


def test_up_reaches_the_mot_reader():
    """``up`` sets the axis of the contact threshold and of the floor: against the raw columns."""
    table = read_sto(MOT)
    for up, k in (("+y", 1), ("+z", 2)):
        right = read_grf_mot(MOT, up=up)["right"]
        raw = np.column_stack([table.column(f"ground_force_v{c}") for c in "xyz"])
        assert right.up == up
        np.testing.assert_array_equal(right.contact, raw[:, k] >= 20.0)
    assert read_grf_mot(MOT, up="+z")["right"].contact.sum() < read_grf_mot(MOT)["right"].contact.sum()


def test_units_flag_reads_a_file_without_units(tmp_path, no_jax, capsys):
    lines = open(TRC).read().splitlines()
    lines[2] = lines[2].replace("\tmm\t", "\t\t")
    trc = tmp_path / "nounits.trc"
    trc.write_text("\n".join(lines))
    code = _analyze("--markers", trc, "--forces", MOT, *SUBJECT, "--out", tmp_path / "out")
    assert code == 2 and "--units mm" in capsys.readouterr().err
    with pytest.raises(_Stop):  # read in mm, every check passed
        _analyze("--markers", trc, "--forces", MOT, *SUBJECT, "--units", "mm", "--out", tmp_path / "out")


def test_batch_and_analyze_pick_the_lower_body_for_a_lower_body_map():
    files = read_lab_files(GAIT_RAW, GAIT_RAW)
    assert files.marker_map.source == "bundled map 'plug-in-gait-lower'" and files.model == "lower-body"
    assert files.markers.up == files.plates[0].up == "+z"  # the C3D's own


# Output folders.


@pytest.mark.parametrize(
    "out, message",
    [
        ("", r"--out is empty; give the folder"),
        ("a_file", r"--out .*a_file is a file; give a folder"),
        ("a_file/below", r"--out a_file/below: .*a_file is a file, not a folder"),
        ("foreign", r"holds notes\.txt, which gaitjax did not write, and would be replaced whole"),
    ],
)
def test_an_output_folder_that_cannot_be_written_is_refused_before_any_work(
    tmp_path, capsys, monkeypatch, out, message
):
    (tmp_path / "a_file").write_text("")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("gaitjax.examples.walking_example", lambda: pytest.fail("work started"))
    assert _analyze("--out", out) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gaitjax analyze: ")
    assert re.search(message, err), err
    assert (tmp_path / "foreign" / "notes.txt").read_text() == "mine"
    assert main(["batch", str(TRC), "--out", str(out)]) == 2  # batch checks it too (after the manifest)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_output_folder_is_refused(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        assert _analyze("--out", locked / "out") == 2
        assert "cannot write in" in capsys.readouterr().err
    finally:
        locked.chmod(0o755)


@pytest.fixture(scope="module")
def sagittal():
    """The ISB running trial at 100 Hz through the sagittal pipeline (61 frames)."""
    data = isb_running()
    forces = {"force": data.force[::10], "cop": data.cop_x[::10]}
    points = {n: xyz[::100] for n, xyz in data.points.items()}
    return analyze_sagittal(points, data.t[::100], forces, data.t[::10], segments=SEGMENTS)


def test_outputs_replace_the_folder_whole(sagittal, tmp_path):
    """Another model's files do not stay beside the new ones (a whole-body run's
    ``moments_jcs.csv``; the sagittal leg writes none), and nothing temporary is left."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "moments_jcs.csv").write_text("time [s]\n0\n")  # as a whole-body run leaves it
    paths = report.write_outputs(sagittal, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(os.path.basename(p) for p in paths)
    assert "moments_jcs.csv" not in {os.path.basename(p) for p in paths}
    assert all(os.path.dirname(p) == str(out) for p in paths)
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    # a later run may replace the folder: every file written is one `check_output` knows as ours
    assert {p.name for p in out.iterdir()} <= report.OUTPUT_NAMES
    report.check_output(out)


def test_a_failure_while_writing_leaves_the_old_folder(sagittal, tmp_path, monkeypatch):
    out = tmp_path / "out"
    report.write_outputs(sagittal, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(report, "_plot_residuals", broken)
    with pytest.raises(OSError, match="No space left"):
        report.write_outputs(sagittal, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_cycles_csv_is_what_the_rows_say(tmp_path):
    """`cycles.csv`, written a stride at a time, against `GaitCycles.rows` through `csv` (a
    name with a comma quoted)."""
    import csv

    from gaitjax.cycles import PERCENT, GaitCycles, Stride

    rng = np.random.default_rng(0)
    strides = [Stride("r", 1, 0.0, 1.0, 0.6), Stride("l", 1, 0.5, 1.5, None), Stride("r", 2, 1.0, 2.0, 0.62)]
    curves = {
        ("r", "knee_extensor_moment"): rng.normal(size=(2, 101)),
        ("l", "knee_extensor_moment"): rng.normal(size=(1, 101)),
    }
    cycles = GaitCycles([], strides, curves, {"knee_extensor_moment": "N·m"})
    report.write_cycles(str(tmp_path / "cycles.csv"), cycles, "S, 1", "run")
    with open(tmp_path / "cycles.csv", newline="") as fh:
        got = list(csv.reader(fh))
    want = [[str(x) for x in r[:-1]] + [f"{r[-1]:.12g}"] for r in cycles.rows("S, 1", "run")]
    assert got[0] == ["subject", "trial", "side", "stride", "percent", "variable", "value"]
    assert got[1:] == want and len(want) == 3 * len(PERCENT)


# Messages.


def test_csv_times_in_milliseconds_labelled_seconds(walking, tmp_path):
    table = walking.markers.to_table()
    in_ms = replace(table, values=np.column_stack([table.values[:, 0] * 1000.0, table.values[:, 1:]]))
    csv = tmp_path / "ms.csv"
    write_csv(csv, in_ms)
    said = (
        r"ms\.csv: the time column \(0–2500 s\) gives a rate of 0\.06 Hz.*milliseconds \(60 Hz\): label .*'time \[ms\]'"
    )
    with pytest.raises(TimeBaseError, match=said):
        read_csv_markers(csv)
    write_csv(csv, replace(in_ms, units=("ms",) + in_ms.units[1:]))
    back = read_csv_markers(csv)
    assert back.rate == pytest.approx(60.0) and back.t[-1] == pytest.approx(2.5)


def _shifted(plates, dt):
    return [replace(p, t=p.t + dt) for p in plates]


def test_a_force_file_less_than_half_a_sample_short_is_held_with_a_note(walking, no_jax):
    """The .mot at 600 Hz (half a sample: 0.83 ms) made to end 0.1 ms before the last marker
    frame, as rounded times do: its last sample is held there and a note says so; 1 ms short
    is refused as before."""
    with pytest.warns(
        EdgeWarning, match=r"grf\.mot: (right|left) spans .*0\.1 ms short of frames 150 of .*less than half"
    ):
        with pytest.raises(_Stop):
            analyze_trial(
                walking.markers,
                _shifted(walking.plates, -1e-4),
                marker_map=builtin_map("opensim-gait2354"),
                static=walking.static,
                mass=72.6,
                height=1.8,
            )
    with pytest.raises(TimeBaseError, match=r"right spans .* frames 150 of"):
        analyze_trial(
            walking.markers,
            _shifted(walking.plates, -1e-3),
            marker_map=builtin_map("opensim-gait2354"),
            static=walking.static,
            mass=72.6,
            height=1.8,
        )


def test_data_warnings_are_collected_as_sentences(walking, recwarn):
    """An untouched plate's warning becomes one sentence of the result's warnings, not Python's
    warning printout with its source line."""
    g = walking.plates[0]
    zeros = np.zeros_like(g.force)
    idle = GroundReactions("plate 3", g.t, zeros, zeros + np.nan, zeros, g.up, g.floor, g.threshold, g.rate, "x.mot")
    feet = {"right": np.zeros((len(g.t), 3)), "left": np.zeros((len(g.t), 3))}
    with collected_warnings() as said:
        assign_plates([idle], feet)
    assert said == ["x.mot: plate 3 never reaches 20 N over frames 0–1500 (0.000–2.500 s): never touched, left out."]
    assert not [w for w in recwarn if issubclass(w.category, PlateNotTouchedWarning)]
    with warnings.catch_warnings(record=True) as other, collected_warnings() as said:
        warnings.warn("not gaitjax's", UserWarning, stacklevel=1)
    assert said == [] and [str(w.message) for w in other] == ["not gaitjax's"]


def test_refusals_do_not_raise_output_error_for_good_folders(tmp_path):
    """A new folder, an empty one and one of a previous run's files are accepted."""
    (tmp_path / "empty").mkdir()
    (tmp_path / "previous").mkdir()
    (tmp_path / "previous" / "moments.csv").write_text("")
    for name in ("new/deeper", "empty", "previous"):
        assert report.check_output(tmp_path / name) == tmp_path / name
    with pytest.raises(OutputError):
        report.check_output(tmp_path / "previous" / "moments.csv")
