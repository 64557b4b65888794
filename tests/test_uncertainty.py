"""Monte Carlo uncertainty of the joint moments (docs/method.md §17), calibrated against truth.

Truth: van den Bogert's ISB running with its exact moments, at 100 Hz markers and 1000 Hz
plate, analysed at one cut-off (11.42 Hz, residual analysis' on the 1 mm trial of
`test_pipeline_isb.py`). Twenty trials, each perturbed by the stated noise model: 1 mm white
noise on every marker coordinate, the centre of pressure shifted by N(0, 3 mm), each segment's
mass by 5 % (total held) and its centre of mass by N(0, 1 cm) in the table the trial is
analysed with. Each trial's own Monte Carlo (40 samples through the run's programs) gives its
band.

Measured (20 trials × 61 frames): the 90 % band of these sources (the samples' order statistics
at p (N + 1), a 90 % band for a new draw) covers the pipeline's noise-free answer in 90 / 91 /
89 % of frames at the hip, knee and ankle (Gaussian band of the same SD: 90 / 90 / 89 %), and the
Monte Carlo SD (RMS 5.6 / 2.3 / 1.7 N·m) is within 4 % of the spread of the twenty trials'
moments. The true moment is covered less (78 / 76 / 65 %): at 11.4 Hz the filter's own bias
(RMS 6.8 / 2.9 / 5.1 N·m from the truth, the ankle's at heel strike and push-off, the hip's in
the first and last frames) is larger than the noise's SD at the knee and ankle. Where that bias
is under half the band's half-width (39–45 of the 61 frames) the truth is covered in 88 / 90 /
89 % of frames. The cut-off's own spread (its default 20 %) carries the band toward the truth:
84 / 83 / 73 % of frames; the impact's few frames stay outside any band of cut-offs near 11 Hz.
Filtered with the curvature continued at the trial's ends: 82 / 81 / 65 % without the cut-off's
spread, 87 / 85 / 74 % with it.
"""

import csv
import json
from dataclasses import replace

import numpy as np
import pytest

from gaitjax import programs
from gaitjax.cli import main
from gaitjax.examples.isb import SEGMENTS, isb_running
from gaitjax.pipeline import analyze_sagittal
from gaitjax.report import write_outputs
from gaitjax.uncertainty import (
    CUTOFF_SD,
    SOURCES,
    Z90,
    NoiseModel,
    cutoff_levels,
    draw,
    linearized,
    moment_uncertainty,
    monte_carlo,
    noise_model,
    propagate,
)


CUTOFF = 11.42  # Hz
NOISE = NoiseModel(marker_sd=1e-3, cutoff_sd=0.0)  # what `_perturbed` perturbs
WITH_CUTOFF = replace(NOISE, cutoff_sd=CUTOFF_SD)
JOINTS = ("hip_r", "knee_r", "ankle_r")
SEEDS = 20
SAMPLES = 40


def _perturbed(data, seed, noise=NOISE):
    """The trial as the noise model says a lab measures it: noisy markers, a shifted centre of
    pressure, and the segment table the analysis believes."""
    rng = np.random.default_rng(seed)
    t = data.t[::100]
    points = {}
    for name, xyz in data.points.items():
        p = xyz[::100].copy()
        p[:, :2] += noise.marker_sd * rng.standard_normal((len(t), 2))
        points[name] = p
    cop = data.cop_x[::10] + noise.cop_sd * rng.standard_normal()
    mass = np.array([s["mass"] for s in SEGMENTS.values()])
    believed = mass * (1 + noise.mass_cv * rng.standard_normal(len(mass)))
    believed *= mass.sum() / believed.sum()
    segments = {
        b: dict(
            s,
            mass=m,
            inertia=s["inertia"] * m / s["mass"],
            com=s["com"] + noise.com_sd * rng.standard_normal() / s["length"],
        )
        for (b, s), m in zip(SEGMENTS.items(), believed, strict=True)
    }
    return points, {"force": data.force[::10], "cop": cop}, segments


@pytest.fixture(scope="module")
def isb():
    data = isb_running()
    t, ft = data.t[::100], data.t[::10]
    clean = {n: x[::100] for n, x in data.points.items()}
    forces = {"force": data.force[::10], "cop": data.cop_x[::10]}
    reference = analyze_sagittal(clean, t, forces, ft, segments=SEGMENTS, cutoff=CUTOFF)
    ref = np.stack([reference.joint_moments()[j] for j in ("hip", "knee", "ankle")], axis=-1)
    return data, t, ft, ref


@pytest.fixture(scope="module")
def seeds(isb):
    """Each perturbed trial's run and its Monte Carlo band (hip, knee, ankle columns), and the
    band's quantiles with the cut-off's spread too."""
    data, t, ft, _ = isb
    out = []
    for seed in range(SEEDS):
        points, forces, segments = _perturbed(data, 100 + seed)
        result = analyze_sagittal(points, t, forces, ft, segments=segments, cutoff=CUTOFF)
        before = programs.stats()["compiled"]
        u = monte_carlo(result, NOISE, samples=SAMPLES, seed=seed, contributions=False)
        w = monte_carlo(result, WITH_CUTOFF, samples=SAMPLES, seed=seed, contributions=False)
        assert programs.stats()["compiled"] == before and u.stats["programs_compiled"] == 0
        k = [u.names.index(j) for j in JOINTS]
        out.append((u.nominal[:, k], u.sd[:, k], u.q05[:, k], u.q95[:, k], w.q05[:, k], w.q95[:, k]))
    return [np.array(a) for a in zip(*out, strict=True)]  # each (seeds, T, 3)


def test_samples_are_frames_of_the_runs_programs(isb):
    """Another number of samples, or another trial, runs through the same executables."""
    data, t, ft, _ = isb
    points, forces, segments = _perturbed(data, 7)
    result = analyze_sagittal(points, t, forces, ft, segments=segments, cutoff=CUTOFF)
    before = programs.stats()
    for n in (3, 17):
        u = monte_carlo(result, NOISE, samples=n, seed=n, contributions=False)
        assert u.samples.shape == (n, len(t), len(u.names))
    after = programs.stats()
    assert after["compiled"] == before["compiled"] and after["loaded"] == before["loaded"], (before, after)


def test_band_covers_the_noise_free_answer(isb, seeds):
    data, t, ft, ref = isb
    nominal, sd, q05, q95 = seeds[:4]
    covered = ((q05 <= ref) & (ref <= q95)).mean(axis=(0, 1))
    gaussian = (np.abs(nominal - ref) <= Z90 * sd).mean(axis=(0, 1))
    print("covered", covered, "gaussian", gaussian)
    assert np.all((0.87 <= covered) & (covered <= 0.93)), covered  # measured 0.89–0.91
    assert np.all((0.85 <= gaussian) & (gaussian <= 0.95)), gaussian
    # The Monte Carlo SD against the spread of the trials' answers (20 trials: ±16 % at 1σ per frame; ±4 % averaged).
    spread = np.sqrt(np.mean((nominal - nominal.mean(axis=0)) ** 2 * SEEDS / (SEEDS - 1), axis=(0, 1)))
    mc = np.sqrt(np.mean(sd**2, axis=(0, 1)))
    print("mc sd", mc, "spread", spread)
    np.testing.assert_allclose(mc, spread, rtol=0.12)


def test_band_and_the_truth(isb, seeds):
    """What the noise's band does not cover: the filter's bias. Where the bias is within the
    band's half-width the truth is covered as the noise-free answer is; over all frames it is
    not. The cut-off's spread, a source of its own, covers some of it."""
    data, t, ft, ref = isb
    nominal, sd, q05, q95, c05, c95 = seeds
    truth = data.moments[::100]
    covered = ((q05 <= truth) & (truth <= q95)).mean(axis=(0, 1))
    with_cutoff = ((c05 <= truth) & (truth <= c95)).mean(axis=(0, 1))
    print("truth covered with the cut-off's spread", with_cutoff)
    assert np.all(with_cutoff >= covered + 0.05), (with_cutoff, covered)  # measured + 0.06 to + 0.08
    bias = np.abs(ref - truth)
    small = bias < 0.5 * Z90 * sd.mean(axis=0)  # (T, 3): the bias under half the half-width
    near = np.array([((q05 <= truth) & (truth <= q95))[:, small[:, j], j].mean() for j in range(3)])
    print("truth covered", covered, "where the bias is small", near, "frames", small.sum(axis=0))
    assert np.all(covered < 0.80), covered  # the band is the noise's, not the filter's
    assert np.all(near >= 0.85), near  # measured 0.88–0.90
    rms_bias = np.sqrt(np.mean(bias**2, axis=0))
    assert np.all(rms_bias[1:] > np.sqrt(np.mean(sd**2, axis=(0, 1)))[1:]), rms_bias  # knee, ankle: bias > noise


@pytest.mark.slow
def test_curvature_ends_cover_more_of_the_truth(isb, seeds):
    """The same twenty trials filtered with ``ends="curvature"`` (docs/method.md §8): the hip's
    and knee's first and last frames lose the odd extension's bias, and the band covers the
    truth in 82 / 81 / 65 % of frames (78 / 76 / 65 % with the odd extension), 87 / 85 / 74 %
    with the cut-off's spread (84 / 83 / 73 %): the ankle's bias is at impact, inside the trial."""
    data, t, ft, _ = isb
    truth = data.moments[::100]
    _, _, q05, q95, c05, c95 = seeds
    odd = [((lo <= truth) & (truth <= hi)).mean(axis=(0, 1)) for lo, hi in ((q05, q95), (c05, c95))]
    inside, with_cutoff = [], []
    for seed in range(SEEDS):
        points, forces, segments = _perturbed(data, 100 + seed)
        result = analyze_sagittal(points, t, forces, ft, segments=segments, cutoff=CUTOFF, ends="curvature")
        for noise, out in ((NOISE, inside), (WITH_CUTOFF, with_cutoff)):
            u = monte_carlo(result, noise, samples=SAMPLES, seed=seed, contributions=False)
            k = [u.names.index(j) for j in JOINTS]
            out.append((u.q05[:, k] <= truth) & (truth <= u.q95[:, k]))
    curvature = [np.mean(inside, axis=(0, 1)), np.mean(with_cutoff, axis=(0, 1))]
    print("truth covered, odd / curvature ends", odd, curvature)
    for before, after in zip(odd, curvature, strict=True):
        assert np.all(after[:2] >= before[:2] + 0.02), (before, after)  # hip, knee: measured + 0.02 to + 0.05
        assert after[2] >= before[2] - 0.01, (before, after)


def test_centre_of_pressure_alone_is_exact(isb):
    """A centre of pressure shifted by δ along the floor moves every joint's sagittal moment by
    δ·F_y: the Monte Carlo SD of the COP alone is the samples' SD of δ times |F_y|, frame by frame."""
    data, t, ft, _ = isb
    points, forces, segments = _perturbed(data, 3)
    result = analyze_sagittal(points, t, forces, ft, segments=segments, cutoff=CUTOFF)
    n = 200
    u = monte_carlo(result, NOISE.only("cop"), samples=n, seed=5, contributions=False)
    fy = np.abs(result.ground["r"][0][:, 1])
    on = fy > 100.0
    for j in JOINTS:
        ratio = u.column(j)[0][on] / fy[on]
        assert np.ptp(ratio) < 1e-6 * ratio.mean()
        assert abs(ratio.mean() / NOISE.cop_sd - 1) < 3 / np.sqrt(2 * n)
    assert set(SOURCES) == {"markers", "hip_centre", "segments", "cop", "cutoff"}


def test_cutoff_samples_are_the_trial_filtered_at_their_cutoffs(isb):
    """The cut-off source alone: each sample's points and ground reaction are those the pipeline
    makes at the sample's cut-off, to rounding, and its moments those of the pipeline's run at
    that cut-off but for the model's lengths, which stay the run's (≤ 0.1 N·m; the moments peak
    at 150 N·m). The levels are equiprobable with the stated SD of log fc."""
    data, t, ft, _ = isb
    points, forces, segments = _perturbed(data, 3)
    result = analyze_sagittal(points, t, forces, ft, segments=segments, cutoff=CUTOFF)
    draws = draw(result, WITH_CUTOFF.only("cutoff"), 6, np.random.default_rng(1))
    names, moments = propagate(result, draws)
    assert len(set(draws.cutoff)) > 3
    for k, fc in enumerate(draws.cutoff):
        run = analyze_sagittal(points, t, forces, ft, segments=segments, cutoff=float(fc))
        for p, x in run.points.items():
            np.testing.assert_allclose(draws.points[p][k], x, rtol=0, atol=1e-12)
        for a, b in zip(run.ground["r"], (g[k] for g in draws.ground["r"]), strict=True):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
        exact = np.stack([run.joint_moments()[j] for j in ("hip", "knee", "ankle")], axis=-1)
        assert np.max(np.abs(moments[k][:, [names.index(j) for j in JOINTS]] - exact)) < 0.1
    levels = cutoff_levels(CUTOFF, CUTOFF_SD, 100.0)
    np.testing.assert_allclose(np.std(np.log(levels)), CUTOFF_SD, rtol=1e-12)
    np.testing.assert_allclose(np.median(levels), CUTOFF, rtol=0.05)


@pytest.fixture(scope="module")
def one_trial(isb):
    data, t, ft, _ = isb
    points, forces, segments = _perturbed(data, 11)
    return analyze_sagittal(points, t, forces, ft, segments=segments, cutoff=CUTOFF)


def _rms_sd(u):
    k = [u.names.index(j) for j in JOINTS]
    return np.sqrt(np.mean(u.sd[:, k] ** 2, axis=0)), u.sd[:, k]


@pytest.mark.slow  # the linearized program's first compile: about a minute on this machine
def test_linear_centre_of_pressure_is_exact(one_trial):
    """The linearized SD of a COP shift: exactly ``σ_p |F_y|`` at every joint and frame, and the
    program's own moments are the run's."""
    u = linearized(one_trial, NOISE.only("cop"))
    assert u.stats["nominal_agreement"] < 1e-9
    fy = np.abs(one_trial.ground["r"][0][:, 1])
    on = fy > 100.0
    _, sd = _rms_sd(u)
    np.testing.assert_allclose(sd[on], NOISE.cop_sd * fy[on, None] * np.ones((1, 3)), rtol=1e-9)


@pytest.mark.slow
def test_linear_against_monte_carlo(one_trial):
    """Near-linear sources: the linearized SD (RMS over frames) within 20 % of a 200-sample
    Monte Carlo's (measured within 5 %: markers 1.04–1.05 — the 16 random directions' estimate
    — segments 0.97–1.00, the COP 1.00; the cut-off at its 20 %, 0.90–0.99: the moments bend
    with log fc), per source and in all. Not linear: segment masses 30 %
    and centres of mass 5 cm off, where the moments' quadratic dependence on the centre of mass
    shows (linear ÷ Monte Carlo 0.89 / 0.86 / 0.78). Marker noise stays linear even at 20 mm
    (the same ratio as at 1 mm): in natural coordinates the mass matrix of a two-point body is
    constant, and the response is nearly as linear as the filter."""
    compiled = programs.stats()["compiled"]
    for noise in (NOISE, NOISE.only("markers"), NOISE.only("segments"), NOISE.only("cop"), WITH_CUTOFF.only("cutoff")):
        lin, _ = _rms_sd(linearized(one_trial, noise))
        mc, _ = _rms_sd(monte_carlo(one_trial, noise, samples=200, seed=3, contributions=False))
        print(noise, lin / mc)
        np.testing.assert_allclose(lin, mc, rtol=0.2)
    wide = NoiseModel(mass_cv=0.3, com_sd=0.05).only("segments")
    ratio = (
        _rms_sd(linearized(one_trial, wide))[0]
        / _rms_sd(monte_carlo(one_trial, wide, samples=200, seed=3, contributions=False))[0]
    )
    print("segments 30 %, 5 cm", ratio)
    assert np.all(ratio < 0.95) and ratio[2] < 0.85, ratio
    small, large = (
        _rms_sd(linearized(one_trial, NoiseModel(marker_sd=s).only("markers")))[0]
        / _rms_sd(
            monte_carlo(one_trial, NoiseModel(marker_sd=s).only("markers"), samples=200, seed=3, contributions=False)
        )[0]
        for s in (1e-3, 2e-2)
    )
    np.testing.assert_allclose(large, small, rtol=0.02)
    assert programs.stats()["compiled"] <= compiled + 1  # one program for every noise model


def test_outputs_carry_the_uncertainty(one_trial, tmp_path):
    """`moments_uncertainty.csv` holds each column's SD and quantiles as computed, summary.json
    each source's share, and a folder with them is one `write_outputs` writes again."""
    result = moment_uncertainty(one_trial, "montecarlo", samples=20, noise=NOISE)
    u = result.uncertainty
    paths = write_outputs(result, tmp_path / "out")
    assert str(tmp_path / "out" / "moments_uncertainty.csv") in paths
    with open(tmp_path / "out" / "moments_uncertainty.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    head = [h.split(" [")[0] for h in rows[0]]
    assert head == ["time"] + [f"{n}_{w}" for n in u.names for w in ("sd", "q05", "q95")]
    values = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(values[:, 1::3], u.sd, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(values[:, 3::3], u.q95, rtol=1e-9, atol=1e-12)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["uncertainty"]
    assert summary["method"] == "montecarlo" and set(summary["contributions_sd_rms"]) == set(SOURCES)
    assert summary["dominant_source"]["ankle_r"] == u.dominant()["ankle_r"]
    write_outputs(result, tmp_path / "out")  # its own folder: written again
    with pytest.raises(ValueError, match="uncertainty method"):
        moment_uncertainty(one_trial, "bootstrap")


@pytest.mark.slow
def test_cli_uncertainty(tmp_path):
    out = tmp_path / "isb"
    assert (
        main(
            [
                "analyze",
                "--example",
                "isb-running",
                "--uncertainty",
                "montecarlo",
                "--samples",
                "10",
                "--cop-sd",
                "6",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert (out / "moments_uncertainty.csv").is_file()
    summary = json.loads((out / "summary.json").read_text())["uncertainty"]
    assert summary["stats"]["samples"] == 10 and summary["noise_model"]["cop_sd_m"] == 0.006


def test_noise_options_are_in_the_users_units(tmp_path, capsys):
    """`noise_model` (the CLI's flags and the manifest's keys): lengths in mm, a hip-centre SD for
    every estimator, defaults where not given; a negative, infinite or unknown setting, or a
    flag without ``--uncertainty``, is refused before any work."""
    hip = {"harrington": 0.01, "bell": 0.01, "score": 0.01}
    given = dict(marker_sd_mm=1.5, hip_centre_sd_mm=10, mass_cv=0.1, com_sd_mm=20, cop_sd_mm=5, cutoff_sd=0.1)
    assert noise_model(**given) == NoiseModel(
        marker_sd=0.0015, hip_centre_sd=hip, mass_cv=0.1, com_sd=0.02, cop_sd=0.005, cutoff_sd=0.1
    )
    assert noise_model() == noise_model(cop_sd_mm=None) == NoiseModel()
    for bad in (dict(cop_sd_mm=-1.0), dict(com_sd_mm=float("inf")), dict(mass_cv=True)):
        with pytest.raises(ValueError, match="must be a finite number ≥ 0"):
            noise_model(**bad)
    with pytest.raises(ValueError, match="no noise option 'cop_sd'"):
        noise_model(cop_sd=0.003)
    assert main(["analyze", "--cop-sd", "5", "--out", str(tmp_path / "a")]) == 2
    assert "--cop-sd sets a source of the moments' uncertainty: add --uncertainty" in capsys.readouterr().err
    assert main(["analyze", "--uncertainty", "linear", "--marker-sd", "-1", "--out", str(tmp_path / "a")]) == 2
    assert "--marker-sd: marker_sd_mm must be a finite number ≥ 0" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()


@pytest.mark.slow
def test_walking_without_noise_is_the_run():
    """The 33-body walking trial with every source off: each Monte Carlo sample is the run."""
    from gaitjax.examples import walking_example

    example = walking_example()
    result = example.analyze()
    off = NoiseModel(marker_sd=0.0, hip_centre_sd={}, mass_cv=0.0, com_sd=0.0, cop_sd=0.0, cutoff_sd=0.0)
    u = monte_carlo(result, off, samples=2, contributions=False)
    scale = np.abs(u.nominal).max(axis=0) + 1.0
    assert np.max(np.abs(u.samples - u.nominal) / scale) < 1e-8
    assert u.stats["programs_compiled"] == 0
    # The cut-off alone: a sample's points, the map's vectors and the ground are the run's at its cut-off.
    draws = draw(result, replace(off, cutoff_sd=CUTOFF_SD), 3, np.random.default_rng(0))
    fc = float(draws.cutoff[np.argmax(np.abs(draws.cutoff - result.cutoff))])
    run = example.analyze(cutoff=fc)
    k = int(np.flatnonzero(draws.cutoff == fc)[0])
    for p, x in (run.points | run.landmarks.vectors).items():
        if p in draws.points:
            np.testing.assert_allclose(draws.points[p][k], x, rtol=0, atol=1e-12)
    for s in run.ground:
        for a, b in zip(run.ground[s], (g[k] for g in draws.ground[s]), strict=True):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
