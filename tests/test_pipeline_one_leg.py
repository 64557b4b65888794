"""One-leg 2D trials through the CLI: a TRC of one leg's markers (z = 0) and an
OpenSim `.mot` with its ExternalLoads `.xml`, both written here from the bundled ISB running data,
through `gaitjax analyze --model sagittal --side r`, give the moments `analyze_sagittal` gives on
the same data; a plate away from the one foot given is refused, naming the file, the plate, the
frames and the foot's points."""

import csv

import numpy as np
import pytest

from gaitjax.cli import main
from gaitjax.examples import isb_running
from gaitjax.examples.isb import SEGMENTS
from gaitjax.io import AssignmentError, DataFileError, read_grf_mot, read_markers, reactions_from_wrench, write_grf_mot
from gaitjax.landmarks import load_marker_map
from gaitjax.pipeline import VARIANTS, analyze_sagittal, analyze_trial
from gaitjax.signal import butterworth_lowpass

pytestmark = pytest.mark.slow

MARKERS = {"hip_r": "R.HIP", "knee_r": "R.KNEE", "ankle_r": "R.ANKLE", "toe_r": "R.TOE"}
CUTOFF = 12.0


def _write_trc(path, t, points):
    names = list(points)
    lines = [
        "PathFileType\t4\t(X/Y/Z)\t" + path.name,
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"100\t100\t{len(t)}\t{len(names)}\tmm\t100\t1\t{len(t)}",
        "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t",
        "\t\t" + "\t".join(f"{c}{k + 1}" for k in range(len(names)) for c in "XYZ"),
        "",
    ]
    for i, ti in enumerate(t):
        lines.append(f"{i + 1}\t{ti:.6f}\t" + "\t".join(f"{1e3 * v:.6f}" for n in names for v in points[n][i]))
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def one_leg(tmp_path_factory):
    """The ISB trial as a lab exports one leg: markers at 100 Hz in mm (z = 0), the plate at 1 kHz."""
    d = tmp_path_factory.mktemp("one_leg")
    trial = isb_running()
    t = trial.t[::100]
    _write_trc(d / "m.trc", t, {MARKERS[n]: p[::100] for n, p in trial.points.items()})
    ft = trial.t[::10]
    force = np.column_stack([trial.force[::10], np.zeros(len(ft))])
    cop = np.column_stack([trial.cop_x[::10], np.zeros((len(ft), 2))])
    gr = reactions_from_wrench("right", ft, force, np.cross(cop, force), up="+y", floor=0.0, threshold=20.0)
    write_grf_mot(d / "f.mot", {"right": gr})
    (d / "map.toml").write_text("[points]\n" + "".join(f'{n} = "{m}"\n' for n, m in MARKERS.items()))
    (d / "segments.toml").write_text(
        "".join(
            f"[segments.{seg}]\nmass = {s['mass']}\ncom = {s['com']}\ninertia = {s['inertia']}\n"
            for seg, s in SEGMENTS.items()
        )
    )
    out = d / "out"
    assert (
        main(
            [
                "analyze",
                "--markers",
                str(d / "m.trc"),
                "--forces",
                str(d / "f.mot"),
                "--model",
                "sagittal",
                "--side",
                "r",
                "--marker-map",
                str(d / "map.toml"),
                "--mass",
                "56.7",
                "--height",
                "1.73",
                "--up",
                "y",
                "--cutoff",
                str(CUTOFF),
                "--segments",
                str(d / "segments.toml"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return d, out


def _table(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return {h.split(" [")[0]: np.array([float(r[i]) for r in rows[1:]]) for i, h in enumerate(rows[0])}


def test_cli_gives_the_moments_of_analyze_sagittal(one_leg):
    """The same files read back, through `analyze_sagittal` with the ISB segments at the
    lengths the CLI measures (the trial averages of the filtered points, computed here): every
    driver's generalized force and the support moment, of every variant, agree to rounding in
    contact. Elsewhere they differ by no more than the moment of the filtered plate's ringing
    below the 20 N contact threshold, which the lab path zeroes and `analyze_sagittal` keeps."""
    d, out = one_leg
    markers = read_markers(d / "m.trc", "y")
    points = {n: markers.marker(m) for n, m in MARKERS.items()}
    (plate,) = read_grf_mot(d / "f.mot").values()
    filtered = {n: butterworth_lowpass(p, markers.rate, CUTOFF) for n, p in points.items()}
    lengths = {
        f"{seg}_r": float(np.mean(np.linalg.norm(filtered[b] - filtered[a], axis=1)))
        for seg, a, b in (("thigh", "hip_r", "knee_r"), ("shank", "knee_r", "ankle_r"), ("foot", "ankle_r", "toe_r"))
    }
    segments = {seg: dict(s, length=lengths[seg]) for seg, s in SEGMENTS.items()}
    ref = analyze_sagittal(
        points, markers.t, {"force": plate.force, "moment": plate.moment()}, plate.t, segments=segments, cutoff=CUTOFF
    )
    cli = _table(out / "moments.csv")
    np.testing.assert_allclose(cli["time"], ref.t, atol=1e-9)
    force = np.linalg.norm(np.asarray(ref.ground["r"][0]), axis=1)
    contact = np.asarray(ref.ground["r"][0])[:, 1] >= 20.0  # the lab path's contact: vertical force
    assert 20 < contact.sum() < len(ref.t) - 20
    bound = np.where(contact, 0.0, 1.5 * force)  # off contact: the sub-threshold force's moment (arm < 1.5 m)
    for variant in VARIANTS:
        table = cli if variant == "mass_orthogonal" else _table(out / f"moments_{variant}.csv")
        res = ref.dynamics[variant]
        for name in ref.model.topology.driver_names:
            a, b = table[name], np.asarray(res.column(name))
            assert np.all(np.abs(a - b) <= bound + 1e-6 * max(np.abs(b).max(), 1.0)), (variant, name)
        support = ref.joint_moments(variant, "r")["support"]
        assert np.all(np.abs(table["support_r"] - support) <= 3 * bound + 1e-6 * np.abs(support).max()), variant
    worst = max(
        np.abs(cli[n] - np.asarray(ref.dynamics["mass_orthogonal"].column(n)))[contact].max()
        for n in ref.model.topology.driver_names
    )
    assert worst < 1e-6


def test_plate_off_the_only_foot_is_refused(one_leg):
    """The plate moved 1 m forward of the foot: refused, naming the file, the plate, the frames and
    the foot's points, and that only the right foot was given."""
    d, _ = one_leg
    markers = read_markers(d / "m.trc", "y")
    (plate,) = read_grf_mot(d / "f.mot").values()
    ahead = plate.moment() + np.cross([1.0, 0.0, 0.0], plate.force)
    moved = reactions_from_wrench(
        "right", plate.t, plate.force, ahead, up="+y", floor=0.0, threshold=20.0, source=plate.source
    )
    with pytest.raises(
        AssignmentError,
        match=r"f\.mot: right, frames \d+–\d+ \(.* s\): the plate is on neither foot: "
        r"the nearest foot \(right\) is 0\.9\d+ m from the centre of pressure \(> 0\.25 m; right foot "
        r"\(toe_r, ankle_r\) .*\(only the right foot was given",
    ):
        analyze_trial(
            markers,
            [moved],
            marker_map=load_marker_map(d / "map.toml"),
            mass=56.7,
            height=1.73,
            model="sagittal",
            side="r",
            cutoff=CUTOFF,
        )


def test_csv_markers_without_z_are_planar(one_leg, tmp_path):
    """The same markers as a CSV of x and y only: read with z = 0, equal to the TRC's; a file
    with z for some markers and not others is still refused."""
    d, _ = one_leg
    trc = read_markers(d / "m.trc", "y")
    names = ["time"] + [f"{n}_{c}" for n in trc.names for c in "xy"]
    rows = np.column_stack([trc.t, trc.positions[:, :, :2].reshape(len(trc.t), -1) * 1e3])
    header = ",".join(f"{n} [s]" if n == "time" else f"{n} [mm]" for n in names)
    (tmp_path / "m.csv").write_text(header + "\n" + "\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    csv2d = read_markers(tmp_path / "m.csv")
    assert csv2d.names == trc.names
    np.testing.assert_allclose(csv2d.positions, trc.positions, atol=1e-9)
    assert np.all(csv2d.positions[:, :, 2] == 0.0)
    mixed = header.replace("R.HIP_y [mm]", "R.HIP_y [mm],R.HIP_z [mm]")
    body = "\n".join(",".join([f"{v:.6f}" for v in r[:3]] + ["0"] + [f"{v:.6f}" for v in r[3:]]) for r in rows)
    (tmp_path / "mixed.csv").write_text(mixed + "\n" + body + "\n")
    with pytest.raises(DataFileError, match=r"mixed\.csv: marker 'R\.KNEE' has no column R\.KNEE_z"):
        read_markers(tmp_path / "mixed.csv")
