"""Cohorts (`gaitjax batch`): the manifest's refusals name the line; a cohort of the bundled
walking trial, a noisier copy, a broken trial and a lower-body C3D trial (the sagittal leg)
gives, per trial, exactly the files of ``gaitjax analyze``, reports the broken one and goes on;
a rerun does only the missing work; a local Dask cluster of two worker processes gives the
same numbers, also when one of them dies."""

import csv
import json
import multiprocessing
import os
import shutil
import signal
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gaitjax import batch
from gaitjax.batch.cohort import read_cycles
from gaitjax.cli import main
from gaitjax.io import read_trc, write_csv

EXAMPLES = Path(batch.__file__).parent.parent / "examples" / "data"
DATA = EXAMPLES / "opensim_subject01"
FILES = ("subject01_walk1.trc", "subject01_walk1_grf.mot", "subject01_walk1_grf.xml", "subject01_static.trc")
C3D = EXAMPLES / "c3d" / "BMC_Gait.c3d"  # lower-body Plug-in-Gait markers and plates: the sagittal leg

MANIFEST = """\
[defaults]
cutoff = "residual"

[subjects.S01]
mass = 72.6
height = 1.8
static = "subject01_static.trc"
marker_map = "opensim-gait2354"

[subjects.S01.trials.walk1]
markers = "subject01_walk1.trc"
forces = "subject01_walk1_grf.mot"

[subjects.S01.trials.noisy]
markers = "noisy.csv"
forces = "subject01_walk1_grf.mot"

[subjects.S02]
mass = 80.0
height = 1.85

[subjects.S02.trials.broken]
markers = "broken.trc"
forces = "subject01_walk1_grf.mot"

[subjects.S03]
mass = 70.0
height = 1.75
marker_map = "plug-in-gait-lower"

[subjects.S03.trials.bmc]
markers = "BMC_Gait.c3d"
forces = "BMC_Gait.c3d"
model = "sagittal"
side = "r"
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The manifest's folder: the bundled files, a copy with 2 mm more noise (CSV), the manifest."""
    root = tmp_path_factory.mktemp("study")
    for name in FILES:
        shutil.copy(DATA / name, root / name)
    shutil.copy(C3D, root / C3D.name)
    walk = read_trc(DATA / "subject01_walk1.trc")
    noisy = walk.positions + 0.002 * np.random.default_rng(1).standard_normal(walk.positions.shape)
    write_csv(root / "noisy.csv", replace(walk, positions=noisy).to_table())
    (root / "broken.trc").write_text("PathFileType\t4\t(X/Y/Z)\tbroken.trc\nnot a TRC file\n")
    (root / "study.toml").write_text(MANIFEST)
    return root


def _write(tmp_path, text: str) -> Path:
    for name in FILES:
        shutil.copy(DATA / name, tmp_path / name)
    shutil.copy(C3D, tmp_path / C3D.name)
    (tmp_path / "m.toml").write_text(text)
    return tmp_path / "m.toml"


@pytest.mark.parametrize(
    "change, message",
    [
        (("mass = 72.6", "mass = 72.6\nweight = 70"), r"line 6 \(\[subjects.S01\] weight\): unknown key 'weight'"),
        (("mass = 80.0\n", ""), r"line 18 \(\[subjects.S02\]\): subject 'S02' has no mass"),
        (("height = 1.85", "height = -1.85"), r"line 20 \(\[subjects.S02\] height\): height must be positive"),
        (('markers = "noisy.csv"', 'markers = "missing.trc"'), r"line 15 .*markers file 'missing.trc' does not exist"),
        (("[subjects.S02.trials.broken]", "[subjects.S02.trials.'a b']"), r"'a b' cannot be a folder name"),
        (
            ('cutoff = "residual"', 'cutoff = "low"'),
            r"line 2 \(\[defaults\] cutoff\): cutoff must be 'auto', 'residual', 'dynamic' or a positive",
        ),
        (("[subjects.S02]", "[subjects.S01]"), r"not valid TOML: .*line 18"),  # a subject twice
        (('cutoff = "residual"', 'cutoff = "residual"\nmodel = "upper-body"'), r"model must be one of"),
        (
            ('marker_map = "plug-in-gait-lower"', 'marker_map = "plug-in-gait"'),
            r"line 29 \(\[subjects.S03\] marker_map\): marker map plug-in-gait not found; give a TOML file or one",
        ),
        (('cutoff = "residual"', 'cutoff = "residual"\nup = "x"'), r"up must be one of \('y', 'z'\)"),
        (('cutoff = "residual"', 'cutoff = "residual"\nends = "even"'), r"ends must be one of \('odd', 'curvature'\)"),
        (('cutoff = "residual"', 'cutoff = "residual"\nuncertainty = "bootstrap"'), r"uncertainty must be one of"),
        (('cutoff = "residual"', 'cutoff = "residual"\nsamples = 1'), r"samples must be at least 2"),
        (('cutoff = "residual"', 'cutoff = "residual"\ncop_sd_mm = 5.0'), r"cop_sd_mm sets a source .* uncertainty ="),
        (
            ('cutoff = "residual"', 'cutoff = "residual"\nuncertainty = "linear"\nmarker_sd_mm = -1.0'),
            r"marker_sd_mm\): marker_sd_mm must be a finite number ≥ 0",
        ),
        (('cutoff = "residual"', 'cutoff = "residual"\nmass_cv = "high"'), r"mass_cv must be a number"),
        (("mass = 80.0", 'mass = 80.0\nfit = "all"'), r"line 20 \(\[subjects.S02\] fit\): fit must be one of"),
        (("mass = 70.0", 'mass = 70.0\nfit = "motion"'), r"line 35 .*subject 'S03'.s fit needs the whole-body model"),
        (("mass = 80.0", "mass = 80.0\nfit_steps = 5"), r"line 20 \(\[subjects.S02\] fit_steps\): fit_steps needs"),
        (("mass = 80.0", 'mass = 80.0\nfit = "motion"\nfit_steps = 0'), r"fit_steps must be at least 1, got 0"),
        (("mass = 80.0", 'mass = 80.0\nfit = "motion"\nfit_steps = 2.5'), r"fit_steps must be a whole number, got 2.5"),
        (
            ("mass = 80.0", 'mass = 80.0\nfit = "segments"\nfit_acceleration = 1e3'),
            r"fit_acceleration weighs the dynamics",
        ),
        (
            ("mass = 80.0", 'mass = 80.0\nfit = "motion"\nfit_acceleration = -1.0'),
            r"fit_acceleration must be 0 or more",
        ),
        (('cutoff = "residual"', 'cutoff = "residual"\nsamples = "many"'), r"samples must be a whole number"),
    ],
)
def test_bad_manifests_are_refused_naming_the_line(tmp_path, change, message):
    path = _write(tmp_path, MANIFEST.replace(*change))
    for name in ("noisy.csv", "broken.trc"):
        (tmp_path / name).write_text("")  # they exist (only the manifest is checked here)
    with pytest.raises(batch.ManifestError, match=message):
        batch.load_manifest(path)
    assert main(["batch", str(path), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()  # refused before any work started


def test_a_binary_manifest_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "study.toml"
    path.write_bytes(C3D.read_bytes()[:2048])
    with pytest.raises(batch.ManifestError, match=r"study\.toml: not UTF-8 text \(byte \d+: .*a TOML text file"):
        batch.load_manifest(path)
    assert main(["batch", str(path), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_the_inputs_digest_changes_with_every_input(study, tmp_path):
    """A trial is complete only for the same inputs: the digest changes with the marker file's
    contents (same name), the .mot's .xml, the mass, an option; not with another trial's file."""
    for name in FILES:
        shutil.copy(DATA / name, tmp_path / name)
    (tmp_path / "m.toml").write_text(MANIFEST.split("[subjects.S01.trials.noisy]")[0])
    spec = batch.load_manifest(tmp_path / "m.toml").trials[0]
    digest = batch.input_digest(spec)
    assert batch.input_digest(spec) == digest
    changed = [
        batch.input_digest(replace(spec, mass=80.0)),
        batch.input_digest(replace(spec, cutoff=6.0)),
        batch.input_digest(replace(spec, ends="curvature")),
        batch.input_digest(replace(spec, model="lower-body")),
        batch.input_digest(replace(spec, uncertainty="linear")),
        batch.input_digest(replace(spec, uncertainty="linear", noise=(("cop_sd_mm", 5.0),))),
    ]
    trc = tmp_path / "subject01_walk1.trc"
    trc.write_text(trc.read_text().replace("\t617.247620\t", "\t617.247621\t", 1))
    changed.append(batch.input_digest(spec))
    shutil.copy(DATA / "subject01_walk1.trc", trc)
    xml = tmp_path / "subject01_walk1_grf.xml"
    xml.write_text(xml.read_text() + "\n")
    changed.append(batch.input_digest(spec))
    xml.write_text((DATA / "subject01_walk1_grf.xml").read_text())
    assert batch.input_digest(spec) == digest  # the same contents again
    assert len(set(changed)) == len(changed) and digest not in changed
    (tmp_path / "subject01_static.trc").touch()  # a new time stamp, the same contents
    assert batch.input_digest(spec) == digest


def test_a_good_manifest_lists_every_trial_with_absolute_paths(study):
    manifest = batch.load_manifest(study / "study.toml")
    assert [t.name for t in manifest.trials] == ["S01/walk1", "S01/noisy", "S02/broken", "S03/bmc"]
    assert manifest.subjects == ("S01", "S02", "S03")
    assert (manifest.trials[3].model, manifest.trials[3].side) == ("sagittal", "r")
    first = manifest.trials[0]
    assert first.markers == study / "subject01_walk1.trc" and first.static == study / "subject01_static.trc"
    assert (first.mass, first.height, first.marker_map, first.cutoff) == (72.6, 1.8, "opensim-gait2354", "residual")
    assert first.model is None  # chosen from the marker map, as gaitjax analyze does
    assert manifest.trials[2].marker_map is None and manifest.trials[2].static is None


@pytest.mark.slow
def test_a_manifests_ends_filter_its_trial(sequential, study, tmp_path):
    """``ends = "curvature"`` in a trial's table reaches its analysis: summary.json records it,
    and the moments differ from the default run's at the trial's ends, hardly inside it."""
    (study / "ends.toml").write_text(MANIFEST.split("[subjects.S01.trials.noisy]")[0] + 'ends = "curvature"\n')
    spec = batch.load_manifest(study / "ends.toml").trials[0]
    assert spec.ends == "curvature"
    assert batch.analyze_spec(spec, str(tmp_path))["status"] == "ok"
    folder = tmp_path / "S01" / "walk1"
    assert json.loads((folder / "summary.json").read_text())["cutoff_choice"]["ends"] == "curvature"
    change = np.abs(_moments(folder) - _moments(sequential.out / "S01" / "walk1"))[:, 1:]  # time column left out
    assert change[:3].max() > 10 * change[20:-20].max(), (change[:3].max(), change[20:-20].max())


def _moments(folder: Path) -> np.ndarray:
    with open(folder / "moments.csv", newline="") as fh:
        return np.array(list(csv.reader(fh))[1:], dtype=float)


@pytest.fixture(scope="module")
def sequential(study, tmp_path_factory):
    out = tmp_path_factory.mktemp("cohort")
    return batch.run(study / "study.toml", out, progress=False)


@pytest.mark.slow
def test_each_trial_gets_the_files_of_analyze_and_the_broken_one_is_reported(sequential, study, tmp_path):
    rows = {f"{r['subject']}/{r['trial']}": r for r in sequential.rows}
    assert [rows[n]["status"] for n in ("S01/walk1", "S01/noisy", "S02/broken", "S03/bmc")] == [
        "ok",
        "ok",
        "failed",
        "ok",
    ]
    assert rows["S02/broken"]["error"].startswith("DataFileError") and "broken.trc" in rows["S02/broken"]["error"]
    assert (
        main(
            [
                "analyze",
                "--markers",
                str(study / "subject01_walk1.trc"),
                "--forces",
                str(study / "subject01_walk1_grf.mot"),
                "--static",
                str(study / "subject01_static.trc"),
                "--marker-map",
                "opensim-gait2354",
                "--mass",
                "72.6",
                "--height",
                "1.8",
                "--cutoff",
                "residual",  # the manifest's default
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    trial = sequential.out / "S01" / "walk1"
    written = sorted(p.name for p in trial.iterdir() if p.name != "status.json")
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix != ".png") == written  # lean: no plots
    np.testing.assert_array_equal(_moments(trial), _moments(tmp_path))
    assert not (sequential.out / "S02" / "broken").exists()  # nothing half-written
    assert np.abs(_moments(sequential.out / "S01" / "noisy") - _moments(trial)).max() > 0  # another trial
    cohort = sequential.out / "cohort"
    with open(cohort / "summary.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [(r["subject"], r["trial"], r["status"]) for r in table] == [
        ("S01", "walk1", "ok"),
        ("S01", "noisy", "ok"),
        ("S02", "broken", "failed"),
        ("S03", "bmc", "ok"),
    ]
    assert float(table[0]["max_phi_after"]) < 1e-9 and table[0]["strides_r"] == "1"
    with open(cohort / "cycles.csv", newline="") as fh:
        cycles = list(csv.reader(fh))
    per_trial = sum(
        len((sequential.out / s / t / "cycles.csv").read_text().splitlines()) - 1
        for s, t in (("S01", "walk1"), ("S01", "noisy"), ("S03", "bmc"))
    )
    assert len(cycles) - 1 == per_trial and {r[1] for r in cycles[1:]} == {"walk1", "noisy", "bmc"}
    # The cohort's strides are those of its trials' own cycles.csv, read back as numbers.
    joined = read_cycles([sequential.out / "S01" / "walk1", sequential.out / "S03" / "bmc"])
    for key, curves in joined.curves.items():
        own = [
            [float(r[6]) for r in cycles[1:] if (r[1], r[2], r[5], r[3]) == (trial, key[0], key[1], str(stride))]
            for trial in ("walk1", "bmc")
            for stride in range(1, 10)
        ]
        np.testing.assert_array_equal(curves, [c for c in own if c])
    for png in ("cycles.png", "S01_cycles.png", "S03_cycles.png"):
        assert (cohort / png).stat().st_size > 0


@pytest.mark.slow
def test_a_rerun_does_only_the_missing_work(sequential, study):
    shutil.rmtree(sequential.out / "S01" / "noisy")
    before = json.loads((sequential.out / "S01" / "walk1" / "status.json").read_text())
    again = batch.run(study / "study.toml", sequential.out, progress=False)
    assert again.skipped == ("S01/walk1", "S03/bmc")  # complete; the noisy one is redone, the broken one retried
    assert json.loads((sequential.out / "S01" / "walk1" / "status.json").read_text()) == before
    assert (sequential.out / "S01" / "noisy" / "moments.csv").is_file()
    assert [r["status"] for r in again.rows] == ["ok", "ok", "failed", "ok"]
    # The subject's mass and a marker file's contents changed: those trials run again.
    (study / "changed.toml").write_text(MANIFEST.replace("mass = 70.0", "mass = 71.0"))
    noisy = study / "noisy.csv"
    original, noisy_moments = noisy.read_text(), _moments(sequential.out / "S01" / "noisy")
    try:
        noisy.write_text(original + "\n")  # a blank line at the end: other contents, the same data
        third = batch.run(study / "changed.toml", sequential.out, progress=False)
    finally:
        noisy.write_text(original)
    assert third.skipped == ("S01/walk1",)
    summary = json.loads((sequential.out / "S03" / "bmc" / "summary.json").read_text())
    assert summary["subject"]["mass_kg"] == 71.0
    assert [r["status"] for r in third.rows] == ["ok", "ok", "failed", "ok"]
    np.testing.assert_array_equal(_moments(sequential.out / "S01" / "noisy"), noisy_moments)
    back = batch.run(study / "study.toml", sequential.out, progress=False)  # as the later tests expect it
    assert back.skipped == ("S01/walk1",)  # the noisy trial's file is as before, but not as its last run
    assert json.loads((sequential.out / "S03" / "bmc" / "summary.json").read_text())["subject"]["mass_kg"] == 70.0
    # Plots asked for: the trials drawn without them run again, and stay complete for a lean run.
    drawn = batch.run(study / "study.toml", sequential.out, progress=False, plots=True)
    assert drawn.skipped == () and [r["status"] for r in drawn.rows] == ["ok", "ok", "failed", "ok"]
    for name in ("moments.png", "cycles.png", "residuals.png", "cutoff.png", "constraints.png"):
        assert (sequential.out / "S01" / "walk1" / name).stat().st_size > 0
    lean = batch.run(study / "study.toml", sequential.out, progress=False)
    assert lean.skipped == ("S01/walk1", "S01/noisy", "S03/bmc")


@pytest.mark.slow
def test_a_lower_body_c3d_alone_runs_with_the_model_analyze_picks(tmp_path):
    """The README's lower-body example, ``gait-raw.c3d`` with no model or map named: the
    lower body, as ``gaitjax analyze`` picks it, and its moments are analyze's."""
    shutil.copy(EXAMPLES / "c3d" / "gait-raw.c3d", tmp_path / "gait-raw.c3d")
    (tmp_path / "m.toml").write_text(
        '[subjects.P1]\nmass = 63.0\nheight = 1.6\n\n[subjects.P1.trials.walk]\nmarkers = "gait-raw.c3d"\n'
        'forces = "gait-raw.c3d"\n'
    )
    cohort = batch.run(tmp_path / "m.toml", tmp_path / "out", progress=False)
    assert [r["status"] for r in cohort.rows] == ["ok"], cohort.rows
    trial = tmp_path / "out" / "P1" / "walk"
    assert json.loads((trial / "summary.json").read_text())["subject"]["model"] == "lower-body"
    gait = str(tmp_path / "gait-raw.c3d")
    args = ["analyze", "--markers", gait, "--forces", gait, "--mass", "63", "--height", "1.6"]
    assert main([*args, "--out", str(tmp_path / "analyze")]) == 0
    np.testing.assert_array_equal(_moments(trial), _moments(tmp_path / "analyze"))


@pytest.mark.slow
def test_a_local_dask_cluster_of_two_workers_gives_the_same_numbers_when_one_dies(
    sequential, study, tmp_path, monkeypatch
):
    """The worker analysing the walking trial is killed (SIGKILL) a second into it: the trial
    is retried on the other worker, and every number is still that of the sequential run. The
    workers start with gaitjax imported (forked from a server that imported it), one OpenBLAS
    thread and this process's environment as it is now, which is left as it was."""
    pytest.importorskip("distributed")
    blas = os.environ.get("OPENBLAS_NUM_THREADS")
    monkeypatch.setenv("GAITJAX_TEST_MARK", str(time.time_ns()))  # set after any earlier cluster's server started
    client = batch.local_client(2)
    try:
        assert os.environ.get("OPENBLAS_NUM_THREADS") == blas
        state = client.run(
            lambda: (
                "gaitjax.batch.run" in sys.modules,
                os.environ.get("OPENBLAS_NUM_THREADS"),
                os.environ.get("GAITJAX_TEST_MARK"),
            )
        )
        forked = "forkserver" in multiprocessing.get_all_start_methods()
        assert set(state.values()) == {(forked, "1", os.environ["GAITJAX_TEST_MARK"])}, state
        pids = client.run(os.getpid)
        with ThreadPoolExecutor(1) as pool:
            running = pool.submit(batch.run, study / "study.toml", tmp_path, client=client, progress=False)
            victim = _worker_running(client, "gaitjax-S01/walk1-", seconds=1.0)
            os.kill(pids[victim], signal.SIGKILL)
            cohort = running.result(timeout=300)
        assert pids[victim] not in client.run(os.getpid).values()  # the worker did die
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    assert [r["status"] for r in cohort.rows] == ["ok", "ok", "failed", "ok"]
    for trial in ("S01/walk1", "S01/noisy", "S03/bmc"):
        np.testing.assert_array_equal(_moments(tmp_path / trial), _moments(sequential.out / trial))
    assert not list(tmp_path.glob("*/.*.tmp-*"))  # the dead worker's half-written folder is gone


@pytest.mark.slow
def test_a_trial_whose_worker_dies_twice_fails_and_the_others_finish(sequential, study, tmp_path):
    """The worker running the walking trial is killed while it writes the trial's outputs, and
    so is the one that retries it: the trial is reported failed (lost twice, Dask's
    KilledWorker), with no half-written folder left, and the other trial's numbers are those
    of the sequential run."""
    pytest.importorskip("distributed")
    (study / "two.toml").write_text(MANIFEST.split("[subjects.S02]")[0])  # S01: walk1 and noisy
    client = batch.local_client(2)
    try:
        with ThreadPoolExecutor(1) as pool:
            running = pool.submit(batch.run, study / "two.toml", tmp_path, client=client, progress=False)
            killed: list[int] = []
            for _ in range(2):  # the writing attempt's folder is named by its worker's pid
                _wait_for(lambda: _writer(tmp_path / "S01", "walk1", killed) or running.done(), "walk1's outputs")  # noqa: B023
                assert not running.done(), running.result().rows
                killed.append(_writer(tmp_path / "S01", "walk1", killed))
                os.kill(killed[-1], signal.SIGKILL)
            cohort = running.result(timeout=300)
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    walk, noisy = cohort.rows
    assert (walk["status"], noisy["status"]) == ("failed", "ok")
    assert walk["error"].startswith("KilledWorker")
    np.testing.assert_array_equal(_moments(tmp_path / "S01" / "noisy"), _moments(sequential.out / "S01" / "noisy"))
    assert not (tmp_path / "S01" / "walk1").exists() and not list(tmp_path.glob("*/.*.tmp-*"))


def _writer(folder: Path, trial: str, killed) -> int | None:
    """The pid of a worker writing `trial`'s outputs into `folder` now, other than `killed`."""
    pids = [int(p.name.rpartition("-")[2]) for p in folder.glob(f".{trial}.tmp-*")]
    return next((p for p in pids if p not in killed), None)


def _wait_for(condition, what: str) -> None:
    deadline = time.monotonic() + 120
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"waited two minutes for {what}")
        time.sleep(0.01)


def _worker_running(client, prefix: str, seconds: float) -> str:
    """The address of the worker that has been running the task whose key starts with `prefix`
    for `seconds`."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        for worker, keys in client.processing().items():
            if any(str(k).startswith(prefix) for k in keys):
                time.sleep(seconds)
                return worker
        time.sleep(0.05)
    raise AssertionError(f"no worker ran {prefix}* within two minutes")


FITTED = """\
[defaults]
cutoff = "residual"

[subjects.S01]
mass = 72.6
height = 1.8
static = "subject01_static.trc"
marker_map = "opensim-gait2354"
fit = "motion"
fit_steps = 10

[subjects.S01.trials.walk1]
markers = "subject01_walk1.trc"
forces = "subject01_walk1_grf.mot"

[subjects.S01.trials.noisy]
markers = "noisy.csv"
forces = "subject01_walk1_grf.mot"

[subjects.S03]
mass = 70.0
height = 1.75
marker_map = "plug-in-gait-lower"
fit = "segments"

[subjects.S03.trials.bmc]
markers = "BMC_Gait.c3d"
forces = "BMC_Gait.c3d"
"""


@pytest.mark.slow
def test_a_fitted_subject_shares_its_segments_over_its_trials(sequential, study, tmp_path):
    """A manifest's ``fit = "motion"``: the subject's two trials are fitted together (one set of
    segment masses, written once for the subject; each trial its own corrections), each trial's
    folder holds what ``gaitjax analyze --fit`` writes with its unfitted tables exactly as an
    unfitted cohort's, and on the measured frames, in the 10 steps its ``fit_steps`` allows, the
    peak residual forces fall sevenfold, below the worst axis of OpenSim's residual reduction on
    the clean trial alone (19.7 N). A trial its plausibility checks flag is written unfitted,
    left out of the fit, and says so. A fitted subject's trial is complete only for the inputs
    of all the subject's trials and the fit's steps."""
    (study / "fitted.toml").write_text(FITTED)
    cohort = batch.run(study / "fitted.toml", tmp_path, progress=False)
    rows = {f"{r['subject']}/{r['trial']}": r for r in cohort.rows}
    assert [rows[n]["status"] for n in ("S01/walk1", "S01/noisy")] == ["ok", "ok"]
    fits = {t: json.loads((tmp_path / "S01" / t / "fit.json").read_text()) for t in ("walk1", "noisy")}
    assert fits["walk1"]["segment_mass_kg"] == fits["noisy"]["segment_mass_kg"]  # shared
    assert fits["walk1"]["steps"] == 10
    assert sum(m["fitted"] for m in fits["walk1"]["segment_mass_kg"].values()) == pytest.approx(72.6, rel=1e-9)
    subject_toml = (tmp_path / "S01" / "fit_segments.toml").read_text()
    for trial in ("walk1", "noisy"):
        folder = tmp_path / "S01" / trial
        assert (folder / "fit_segments.toml").read_text() == subject_toml
        assert (folder / "moments_fitted.csv").is_file() and (folder / "kinematics_fitted.csv").is_file()
        np.testing.assert_array_equal(_moments(folder), _moments(sequential.out / "S01" / trial))  # unfitted kept
        residuals = fits[trial]["base_residuals"]
        after, before = (np.array(residuals[k]["force_peak_n"]) for k in ("after", "before"))
        assert np.all(after <= 19.7) and np.all(after <= 0.15 * before), (trial, after, before)
        assert float(rows[f"S01/{trial}"]["fit_residual_force_peak_n"]) == after.max()
        for column, key in (
            ("fit_angle_change_max_deg", "driver_rms_change"),
            ("fit_moment_change_max_nm", "moment_rms_change"),
        ):
            name, value = fits[trial][key]["largest_joint"]
            assert (
                float(rows[f"S01/{trial}"][column])
                == value
                == max(v for n, v in fits[trial][key]["per_driver"].items() if not n.startswith("pelvis_"))
            ), (column, name)
    walk, noisy = (np.loadtxt(tmp_path / "S01" / t / "moments_fitted.csv", delimiter=",", skiprows=1) for t in fits)
    assert np.abs(walk - noisy).max() > 0  # each trial its own corrections
    flagged = rows["S03/bmc"]  # the lower-body model its marker map picks: its plausibility checks flag it
    assert flagged["status"] == "flagged" and flagged["error"].startswith("left out of the fit of subject S03")
    assert (tmp_path / "S03" / "bmc" / "moments.csv").is_file()
    assert not (tmp_path / "S03" / "fit_segments.toml").exists()
    cohort_plots = [(tmp_path / "cohort" / f).read_bytes() for f in ("cycles.png", "S01_cycles.png")]
    assert cohort_plots[0] == cohort_plots[1]  # S01 alone is ok: the cohort is its one subject
    again = batch.run(study / "fitted.toml", tmp_path, progress=False)
    assert again.skipped == ("S01/walk1", "S01/noisy", "S03/bmc")
    specs = batch.load_manifest(study / "fitted.toml").trials[:2]
    digest = batch.input_digest(specs[0], fitted_with=specs)
    other = replace(specs[1], markers=study / "subject01_walk1.trc")
    assert batch.input_digest(specs[0], fitted_with=(specs[0], other)) != digest  # the other trial changed
    shorter = [replace(s, fit_steps=6) for s in specs]
    assert batch.input_digest(shorter[0], fitted_with=shorter) != digest  # another fit
    assert batch.input_digest(specs[0]) != digest


@pytest.mark.slow
def test_a_fit_that_fails_writes_its_trials_unfitted_and_is_tried_again(study, tmp_path, monkeypatch):
    """A subject whose fit raises: its trials are written unfitted, each row ``failed`` with the
    fit's error, and a rerun runs the subject again. The fit is asked for the manifest's
    ``fit_steps``."""
    asked = []

    def refuse(results, **options):
        asked.append(options["steps"])
        raise RuntimeError("the projection did not converge at the start")

    monkeypatch.setattr(sys.modules["gaitjax.batch.run"], "fit_trials", refuse)
    manifest = study / "failing.toml"
    manifest.write_text(FITTED.split("[subjects.S03]")[0].replace("fit_steps = 10", "fit_steps = 4"))
    first = batch.run(manifest, tmp_path, progress=False)
    assert [r["status"] for r in first.rows] == ["failed", "failed"]
    assert (
        first.rows[0]["error"] == "the fit of subject S01: RuntimeError: the projection did not converge at the start"
    )
    for trial in ("walk1", "noisy"):
        assert (tmp_path / "S01" / trial / "moments.csv").is_file()
        assert not (tmp_path / "S01" / trial / "fit.json").exists()
    assert not (tmp_path / "S01" / "fit_segments.toml").exists()
    assert batch.run(manifest, tmp_path, progress=False).skipped == ()
    assert asked == [4, 4]
