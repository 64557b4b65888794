"""Command line: ``gaitjax <command>``. Each command lives in one function below."""

from __future__ import annotations

import argparse
import os
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _sampled(trial, step: int, noise_mm: float, seed: int):
    """Every `step`-th frame of the ISB trial's times and points, with Gaussian noise of
    `noise_mm` on the in-plane coordinates, as a camera would record them."""
    rng = np.random.default_rng(seed)
    t = trial.t[::step]
    points = {}
    for name, xyz in trial.points.items():
        noisy = xyz[::step].copy()
        noisy[:, :2] += noise_mm * 1e-3 * rng.standard_normal((len(t), 2))
        points[name] = noisy
    return t, points


def _demo(args: argparse.Namespace) -> int:
    """Kinematic consistency on the bundled ISB running trial, sampled like a lab would."""
    import jax

    import gaitjax
    from gaitjax.examples import isb_running
    from gaitjax.models import sagittal_leg

    trial = isb_running()
    step = int(round(10_000 / args.rate))
    t, points = _sampled(trial, step, args.noise, args.seed)
    topology = sagittal_leg("r")
    print(
        f"ISB simulated running (van den Bogert, CC BY 4.0): {len(t)} frames at {args.rate:g} Hz, "
        f"{args.noise:g} mm noise on every coordinate"
    )
    print(f"model: {topology}")
    model = gaitjax.calibrate(topology, points, t)
    start = time.perf_counter()
    sol = gaitjax.consistent_kinematics(model, points, t)
    jax.block_until_ready(sol.q)
    elapsed = time.perf_counter() - start
    print(f"max |Φ| over frames, measured coordinates:   {float(np.max(sol.phi_initial)):.3e}")
    print(f"max |Φ| over frames, consistent coordinates: {float(np.max(sol.phi_max)):.3e}")
    print(
        f"Newton–Raphson iterations per frame: {int(np.min(sol.iterations))}–{int(np.max(sol.iterations))}, "
        f"all converged: {bool(np.all(sol.converged))}"
    )
    print(f"positions, velocities and accelerations of all frames in {elapsed:.2f} s (including compilation)")
    return 0


def _model(args: argparse.Namespace) -> int:
    """Counts of a ready-made model, checked against the paper's (Silva & Ambrósio 2002, §3)
    for the whole body, and the model validated at its standing reference pose."""
    import jax.numpy as jnp

    import gaitjax
    from gaitjax.kinematics import check_model
    from gaitjax.models import lower_body, sagittal_leg, whole_body
    from gaitjax.models.whole_body import PAPER_COUNTS, standing_points

    if args.name in ("whole-body", "lower-body"):
        try:
            wb = (whole_body if args.name == "whole-body" else lower_body)(args.height, args.mass, args.segments)
        except ValueError as e:
            print(f"gaitjax model: {e}", file=sys.stderr)
            return 2
        topo, X0 = wb.topology, wb.X0
        paper = PAPER_COUNTS if args.name == "whole-body" else {}
    else:
        topo = sagittal_leg(args.side, heel=True, trunk=args.trunk)
        P = standing_points(args.height)
        X0 = np.concatenate([np.stack([P[n] for n in topo.point_names]), [[0.0, 0.0, 1.0]]])
        paper = {}
    kinds = [j.kind for j in topo.joints]
    counts = dict(
        bodies=len(topo.bodies),
        joints=len(kinds),
        revolute=kinds.count("revolute"),
        universal=kinds.count("universal"),
        rotation_drivers=sum(d.kind == "angle" for d in topo.drivers),
        dof=topo.n_dof,
        points=topo.n_points,
        vectors=topo.n_vectors,
        coordinates=topo.n_coordinates,
        constraints=topo.n_constraints,
    )
    ok = True
    print(f"{args.name} model: {topo}")
    for key, value in counts.items():
        mark = ""
        if key in paper:
            mark = "  (paper: {}) {}".format(paper[key], "ok" if paper[key] == value else "MISMATCH")
            ok &= paper[key] == value
        print(f"  {key:17s}{value:5d}{mark}")
    if args.name == "whole-body":
        print("  points: 25, not the paper's 23, which cannot meet Table I (see docs/method.md §9)")
    if args.name in ("whole-body", "lower-body"):
        print(f"  mass {float(np.sum(wb.inertia.mass)):.3f} kg over {len(wb.segments)} segments (de Leva 1996)")
    check_model(gaitjax.model_from_coordinates(topo, jnp.asarray(X0)), X0)
    print("  standing pose: full-rank Φ_q, every driver independent: ok")
    return 0 if ok else 1


def _progress(start: float, first=None):
    """Print each stage's start time; call `first` as the first stage starts."""
    pending = [first] if first else []

    def report(stage: str) -> None:
        if pending:
            pending.pop()()
        print(f"  [{time.perf_counter() - start:6.1f} s] {stage.replace('_', ' ')}", file=sys.stderr, flush=True)

    return report


def _analyze_isb(args: argparse.Namespace) -> int:
    """The sagittal pipeline (`gaitjax.pipeline.analyze_sagittal`) on the ISB running trial,
    sampled like a lab would (markers at `--rate` with `--noise` mm, the plate at `--force-rate`)."""
    from gaitjax.examples import isb_running
    from gaitjax.examples.isb import SEGMENTS
    from gaitjax.pipeline import VARIANTS, analyze_sagittal
    from gaitjax.report import write_outputs

    trial = isb_running()
    step, fstep = int(round(10_000 / args.rate)), int(round(10_000 / args.force_rate))
    t, points = _sampled(trial, step, args.noise, args.seed)
    forces = {"force": trial.force[::fstep], "cop": trial.cop_x[::fstep]}
    result = analyze_sagittal(
        points,
        t,
        forces,
        trial.t[::fstep],
        segments=SEGMENTS,
        cutoff=args.cutoff,
        ends=args.ends,
        progress=_progress(time.perf_counter()),
    )
    truth = dict(zip(("hip", "knee", "ankle"), trial.moments[::step].T, strict=True))
    result = _with_uncertainty(result, args, time.perf_counter())
    paths = write_outputs(result, args.out, truth=truth)
    summary = result.summary()
    print(
        f"ISB simulated running: {len(t)} frames at {args.rate:g} Hz, plate at {args.force_rate:g} Hz, "
        f"cut-off {result.cutoff:.2f} Hz ({result.cutoff_method}; markers and plate{_ends(result)})"
    )
    print(
        "max |Φ| before / after projection: {before_projection:.3e} / {after_projection:.3e}".format(
            **summary["max_constraint_violation"]
        )
    )
    stance = trial.force[::step, 1] > 0
    for variant in VARIANTS:
        m = result.joint_moments(variant)
        rms = {j: float(np.sqrt(np.mean((m[j][stance] - truth[j][stance]) ** 2))) for j in truth}
        print(f"  RMS error over stance, {variant:20s}: " + ", ".join(f"{j} {v:.2f} N·m" for j, v in rms.items()))
    _print_warnings(result)
    print(f"wrote {len(paths)} files to {args.out}")
    return 0


def _with_uncertainty(result, args: argparse.Namespace, start: float):
    """`result` with its moments' uncertainty by ``--uncertainty`` (`gaitjax.uncertainty`), and a
    line on what dominates it."""
    if args.uncertainty == "off":
        return result
    from gaitjax.uncertainty import moment_uncertainty

    _progress(start)(f"uncertainty_{args.uncertainty}")
    result = moment_uncertainty(result, args.uncertainty, samples=args.samples, noise=_noise(args))
    u = result.uncertainty
    side = result.sides[0]
    shown = []
    for joint in ("hip", "knee", "ankle"):
        key = result.joints[side][joint][0]
        name = key if key in u.names else f"{joint}_{side}"
        rms = u.summary()["sd_rms"][name]
        shown.append(f"{name} {rms:.2f} N·m ({u.dominant()[name]})")
    print(f"uncertainty ({u.method}), RMS SD and its largest source: " + ", ".join(shown))
    return result


def _noise_flag(name: str) -> str:
    """The flag of a noise option: ``--marker-sd`` (mm) for ``marker_sd_mm``."""
    return "--" + name.removesuffix("_mm").replace("_", "-")


def _check_noise(args: argparse.Namespace) -> None:
    """Refuse noise flags without ``--uncertainty``, and values `noise_model` refuses."""
    from gaitjax.uncertainty.noise import NOISE_OPTIONS, noise_model

    for name in NOISE_OPTIONS:
        value = getattr(args, name, None)
        if value is None:
            continue
        if args.uncertainty == "off":
            source = "sets a source of the moments' uncertainty"
            raise ValueError(f"{_noise_flag(name)} {source}: add --uncertainty linear or montecarlo")
        try:
            noise_model(**{name: value})
        except ValueError as e:
            raise ValueError(f"{_noise_flag(name)}: {e}") from None


def _noise(args: argparse.Namespace):
    """The `NoiseModel` of the noise flags (``--marker-sd`` …), defaults where not given."""
    from gaitjax.uncertainty.noise import NOISE_OPTIONS, noise_model

    return noise_model(**{name: getattr(args, name, None) for name in NOISE_OPTIONS})


def _print_warnings(result) -> None:
    """The run's warnings (`Result.warnings`, also in summary.json), on stdout."""
    for w in result.warnings:
        print(f"warning: {w}")


def _ends(result) -> str:
    """How the printed cut-off line names the filter's ends: nothing for the default."""
    return "" if result.ends == "odd" else f"; {result.ends} ends"


def _cutoff(value: str) -> str | float:
    """`--cutoff`: ``auto``, ``residual``, ``dynamic`` or a positive frequency (Hz)."""
    if value in ("auto", "residual", "dynamic"):
        return value
    try:
        fc = float(value)
    except ValueError:
        fc = float("nan")
    if not fc > 0:
        raise argparse.ArgumentTypeError(
            f"must be 'auto', 'residual', 'dynamic' or a positive frequency in Hz, got {value!r}"
        )
    return fc


def _analyze(args: argparse.Namespace) -> int:
    """A lab trial through the whole-body pipeline (`gaitjax.pipeline.analyze_trial`) — the
    bundled walking trial, or `--markers`/`--forces` files — with every table, the summary and
    the plots written into `--out`; or the ISB running example (`--example isb-running`)."""
    from dataclasses import replace

    from gaitjax.io import collected_warnings, read_markers
    from gaitjax.landmarks import load_marker_map
    from gaitjax.pipeline import analyze_trial
    from gaitjax.pipeline.inputs import read_lab_files
    from gaitjax.programs import wait_for_builds
    from gaitjax.report import check_output, preload_plotting, write_outputs

    try:  # before any work: a folder that cannot be written, or options that cannot run, lose nothing
        check_output(args.out)
        _check_noise(args)
        if args.fit_acceleration and (args.fit or "off") in ("off", "segments"):
            raise ValueError("--fit-acceleration weighs the dynamics pass: add --fit (or use gaitjax fit)")
        if not args.fit_acceleration >= 0:
            raise ValueError(f"--fit-acceleration must be 0 or more, got {args.fit_acceleration:g}")
    except ValueError as e:
        print(f"gaitjax {args.command}: {e}", file=sys.stderr)
        return 2
    example = args.example or (None if args.markers else "walking")
    if example == "isb-running":
        return _analyze_isb(args)
    start = time.perf_counter()
    # matplotlib's import once the programs are loaded (~1 s; or while they still compile)
    plotting = partial(preload_plotting, after=partial(wait_for_builds, timeout=1.5))
    try:
        with collected_warnings() as noted:
            if example == "walking":
                from gaitjax.examples import walking_example

                ex = walking_example()
                markers, plates, static = ex.markers, ex.plates, ex.static
                marker_map = load_marker_map(args.marker_map or ex.marker_map)
                mass, height = args.mass or ex.mass, args.height or ex.height
                hip_trial = read_markers(args.hip_trial, args.up, args.units) if args.hip_trial else None
                print(
                    f"OpenSim subject01 walk1 (Gait2354 example): {len(markers.t)} frames at {markers.rate:g} Hz, "
                    f"{len(markers.names)} markers, static trial, {mass:g} kg, {height:g} m"
                )
                model = args.model
                if model is None:
                    from gaitjax.pipeline import default_model

                    model, why = default_model(marker_map)
                    print(f"model: {model} ({why}; --model chooses another)")
            else:
                if not args.forces:
                    raise ValueError("--markers needs --forces too")
                files = read_lab_files(
                    args.markers,
                    args.forces,
                    static=args.static,
                    hip_trial=args.hip_trial,
                    marker_map=args.marker_map,
                    model=args.model,
                    up=args.up,
                    units=args.units,
                )
                markers, plates, static, hip_trial, marker_map, model = files[:6]
                for note in files.notes:
                    print(note)
                mass, height = _subject_size(args, markers)
            result = analyze_trial(
                markers,
                plates,
                marker_map=marker_map,
                static=static,
                mass=mass,
                height=height,
                model=model,
                side=args.side,
                segments=args.segments,
                cutoff=args.cutoff,
                ends=args.ends,
                hip_centre=args.hip_centre,
                hip_trial=hip_trial,
                progress=_progress(start, first=plotting),  # the programs are being built by then
            )
        result = replace(result, warnings=tuple(noted) + result.warnings)
        for note in result.subject["marker_map_notes"]:
            print(f"marker map: {note}")
        fit = None
        if args.fit:
            from gaitjax.fitting import FIT_KINDS, fit_subject

            before = result.summary()["base_residuals"]["mass_orthogonal"]
            result, fit = fit_subject(
                result,
                free=FIT_KINDS[args.fit],
                steps=args.fit_steps,
                acceleration=args.fit_acceleration,
                progress=_progress(start),
            )
            if args.fit != "segments":
                before = fit.residuals["before"]
        result = _with_uncertainty(result, args, start)
        paths = write_outputs(result, args.out, fit=fit, progress=_progress(start))
    except (ValueError, KeyError, RuntimeError, OSError) as e:  # every gaitjax input error is one of these
        print(f"gaitjax {args.command}: {_one_line(e)}", file=sys.stderr)
        return 2
    s = result.summary()
    c = s["checks"]
    phi = s["max_constraint_violation"]
    print(
        f"cut-off {result.cutoff:.2f} Hz ({result.cutoff_method}; markers and plates{_ends(result)}); max |Φ| before "
        f"/ after projection: {phi['before_projection']:.3e} / {phi['after_projection']:.3e}"
    )
    pf = c["peak_plantarflexor_moment_nm_per_kg"]
    print(
        "peak plantarflexor moment: "
        + ", ".join(f"{'right' if s == 'r' else 'left'} {v:.2f}" for s, v in pf.items())
        + " N·m/kg"
    )
    v = c["vertical_residual_force"]
    what = "hip's vertical load" if result.subject["model"] == "sagittal" else "vertical base residual force"
    print(
        f"{what}: peak {v['peak_n']:.0f} N ({100 * v['peak_body_weight']:.0f} % of body weight), RMS {v['rms_n']:.0f} N"
    )
    on = c.get("vertical_residual_force_on_plates")
    if on is not None and on["peak_n"] < v["peak_n"]:
        print(
            f"  where every stance foot is on a plate (frames {on['frames']}): peak {on['peak_n']:.0f} N "
            f"({100 * on['peak_body_weight']:.0f} %), RMS {on['rms_n']:.0f} N"
        )
    if fit is not None:
        after = fit.residuals["after"]
        print(fit.report.summary())
        where = f" on the measured frames {fit.residuals['frames']}" if fit.frames is not None else ""
        for what, key, unit in (("force", "force_peak_n", "N"), ("moment", "moment_peak_nm", "N·m")):
            b, a = (", ".join(f"{x:.0f}" for x in d[key]) for d in (before, after))
            print(f"peak base residual {what} (x, y, z) before / after fitting{where}: {b} / {a} {unit}")
        if fit.changes:
            m = fit.changes["marker_rmse_mm"]
            (angle, da), (accelerated, dd), (loaded, dm) = (
                fit.changes[k]["largest_joint"]
                for k in ("driver_rms_change", "driver_acceleration_rms_change", "moment_rms_change")
            )
            print(
                f"marker RMSE {m['before']:.1f} → {m['after']:.1f} mm; largest RMS joint-angle change {da:.2f}° "
                f"({angle}), of angular acceleration {dd:.0f}°/s² ({accelerated}), of joint moment {dm:.1f} N·m "
                f"({loaded}): compare moments_fitted.csv with moments_consistent.csv"
            )
            if not args.fit_acceleration:
                print(
                    "  the residuals fell by accelerations the markers cannot rule out; --fit-acceleration 1000 "
                    "weighs them, for joint moments closer to the unfitted ones at higher residuals (docs/guide.md)"
                )
    _print_warnings(result)
    if result.status == "flagged":
        flags = [n for n, p in c["plausibility"].items() if p["status"] == "flagged"]
        print(
            f"status: flagged ({', '.join(flags)}): the numbers are written but may be wrong; the warnings above "
            "and summary.json's checks.plausibility say why"
        )
    print(f"wrote {len(paths)} files to {args.out} in {time.perf_counter() - start:.1f} s")
    return 0


def _one_line(e: Exception) -> str:
    """An error as one line: its message (an `OSError` with its file), or its type's name."""
    if isinstance(e, OSError) and e.filename and e.strerror:
        return f"{e.filename}: {e.strerror}"
    return " ".join(str(e).split()) or type(e).__name__


def _subject_size(args: argparse.Namespace, markers) -> tuple[float, float]:
    """`--mass` (kg) and `--height` (m), else the subject measurements the marker file records
    (a C3D's PROCESSING:Bodymass, kg, and PROCESSING:Height, mm), said so."""
    mass, height = args.mass, args.height
    recorded = markers.subject
    if mass is None and "Bodymass" in recorded:
        mass = recorded["Bodymass"]
        print(f"mass {mass:g} kg from {markers.source} (PROCESSING:Bodymass; --mass overrides it)")
    if height is None and "Height" in recorded:
        height = recorded["Height"] / 1000.0
        print(f"height {height:g} m from {markers.source} (PROCESSING:Height, mm; --height overrides it)")
    missing = [f"--{n}" for n, v in (("mass", mass), ("height", height)) if v is None]
    if missing:
        raise ValueError(
            f"{markers.source} records no subject {' or '.join(m[2:] for m in missing)} (a C3D's "
            f"PROCESSING:Bodymass, kg, and Height, mm); give {' and '.join(missing)}"
        )
    return mass, height


def _batch(args: argparse.Namespace) -> int:
    """`gaitjax batch`: the manifest's trials here, on a local Dask cluster (`--workers`) or on
    a running scheduler (`--scheduler`); one line per failed trial, then the totals."""
    from gaitjax import batch

    start = time.perf_counter()
    from gaitjax.io import check_output_folder

    try:
        manifest = batch.load_manifest(args.manifest)
        check_output_folder(args.out)
    except ValueError as e:  # a ManifestError, an OutputError
        print(f"gaitjax batch: {e}", file=sys.stderr)
        return 2
    client = None
    try:
        if args.workers:
            if args.workers < 1:
                raise ValueError(f"--workers must be at least 1, got {args.workers}")
            client = batch.local_client(args.workers)
        elif args.scheduler:
            from distributed import Client

            client = Client(args.scheduler)
        cohort = batch.run(manifest, args.out, client=client, progress=not args.no_progress, plots=args.plots)
    except (ImportError, ValueError, OSError) as e:
        print(f"gaitjax batch: {e}", file=sys.stderr)
        return 2
    finally:
        if client is not None:
            cluster = client.cluster if args.workers else None
            client.close()
            if cluster is not None:
                cluster.close()
    for row in cohort.failed:
        print(f"failed: {row['subject']}/{row['trial']}: {row['error']}")
    for row in cohort.flagged:
        print(
            f"flagged: {row['subject']}/{row['trial']}: {row['flags']} (see summary.json; not in the cohort's cycles)"
        )
    ok = len(cohort.rows) - len(cohort.failed)
    print(
        f"{ok} of {len(cohort.rows)} trials analysed ({len(cohort.skipped)} already complete), "
        f"{len(cohort.flagged)} flagged, {len(cohort.failed)} failed; cohort tables and plots in "
        f"{Path(args.out) / 'cohort'}; "
        f"{time.perf_counter() - start:.1f} s"
    )
    return 1 if cohort.failed else 0


def _fit(args: argparse.Namespace) -> int:
    """`gaitjax fit`: `gaitjax analyze --fit` (the dynamics pass unless ``--fit segments``)."""
    args.fit = args.fit or "motion"
    return _analyze(args)


def _analyze_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `analyze` (and `fit`)."""
    parser.add_argument(
        "--example",
        nargs="?",
        const="walking",
        choices=["walking", "isb-running"],
        help="a bundled trial (default when no --markers: walking)",
    )
    parser.add_argument("--markers", help="marker file: .c3d, .trc or .csv")
    parser.add_argument("--forces", help="force file: .c3d (its plates), OpenSim .mot (with its .xml), or .csv")
    parser.add_argument("--static", help="static (standing) trial for the marker map's clusters")
    parser.add_argument(
        "--model",
        choices=["whole-body", "lower-body", "sagittal"],
        help="the 33-body model, the pelvis and both legs, or one sagittal leg; default: the model "
        "the marker map is for (whole-body, or lower-body for a map of pelvis and legs only)",
    )
    parser.add_argument("--side", choices=["r", "l"], default="r", help="the leg of the sagittal model")
    parser.add_argument("--marker-map", help="TOML marker map, or a bundled map's name")
    parser.add_argument("--segments", help="TOML file of measured segment properties")
    parser.add_argument(
        "--hip-centre",
        choices=["harrington", "bell", "score"],
        help="hip joint centres by this estimator instead of the marker map's: Harrington et al. "
        "2007, Bell et al. 1990, or the functional centre of the thigh's motion (SCoRE)",
    )
    parser.add_argument(
        "--hip-trial",
        help="range-of-motion trial (.c3d, .trc, .csv) --hip-centre score is fitted to (default: the movement trial)",
    )
    parser.add_argument("--mass", type=float, help="subject mass, kg")
    parser.add_argument("--height", type=float, help="subject height, m")
    parser.add_argument(
        "--up",
        choices=["y", "z"],
        help="vertical axis of every file (default: a C3D's own, an OpenSim .mot's y, else the marker map's up, "
        "else y)",
    )
    parser.add_argument(
        "--units",
        choices=["mm", "cm", "m"],
        help="length unit of marker files whose header declares none (TRC Units, CSV [unit], C3D POINT:UNITS)",
    )
    parser.add_argument("--out", required=True, help="directory to write the results into")
    parser.add_argument(
        "--cutoff",
        default="auto",
        type=_cutoff,
        help="low-pass cut-off of markers and plates: 'auto' (default: the residual closest to white noise), "
        "'residual' (Winter's residual analysis), 'dynamic' (least on-plate base residual force; whole-body and "
        "lower-body trials with plates) or Hz",
    )
    parser.add_argument(
        "--ends",
        choices=("odd", "curvature"),  # gaitjax.pipeline.condition.ENDS
        default="odd",
        help="how the low-pass extends the trial at its ends: 'odd' (default: odd reflection, as other tools) or "
        "'curvature' (continuing the filtered curvature too, so the first and last accelerations are not pulled "
        "toward zero)",
    )
    parser.add_argument(
        "--fit",
        nargs="?",
        const="motion",
        choices=("motion", "segments"),
        help="the dynamics pass (whole body): smooth corrections of every joint angle's history, segment masses "
        "(total held) and centres of mass fitted to the base residuals where the loads are measured and to the "
        "markers ('motion', the default); 'segments': masses and centres of mass alone",
    )
    parser.add_argument(
        "--fit-steps",
        type=int,
        help="most Levenberg–Marquardt steps of the dynamics pass (default 15), or Adam steps of --fit segments (150)",
    )
    parser.add_argument(
        "--fit-acceleration",
        type=float,
        default=0.0,
        metavar="W",
        help="weight of the dynamics pass's corrections' accelerations (default 0: the lowest residuals; 1000 keeps "
        "the joint moments within a few N·m of the unfitted ones, at higher residuals)",
    )
    parser.add_argument(
        "--uncertainty",
        choices=("off", "linear", "montecarlo"),
        default="off",
        help="each moment's uncertainty from marker noise, hip-centre error, segment parameters and the centre of "
        "pressure (moments_uncertainty.csv, bands on the plots): 'linear' (first order by autodiff) or "
        "'montecarlo' (--samples perturbed trials through the same programs); default off",
    )
    parser.add_argument("--samples", type=int, default=100, help="Monte Carlo samples of --uncertainty montecarlo")
    from gaitjax.uncertainty.noise import NOISE_OPTIONS

    for name, what in NOISE_OPTIONS.items():
        metavar = "MM" if name.endswith("_mm") else "CV"
        parser.add_argument(_noise_flag(name), dest=name, type=float, metavar=metavar, help=what)
    parser.add_argument(
        "--program-cache",
        metavar="DIR|off",
        help="where compiled programs are kept between runs ('off': compile in every process); "
        "default $GAITJAX_CACHE_DIR, else the user cache directory",
    )
    isb = parser.add_argument_group("isb-running example")
    isb.add_argument("--rate", type=float, default=100.0, help="marker rate, Hz (divides 10 kHz)")
    isb.add_argument("--force-rate", type=float, default=1000.0, help="plate rate, Hz (divides 10 kHz)")
    isb.add_argument("--noise", type=float, default=1.0, help="noise added to every marker coordinate, mm")
    isb.add_argument("--seed", type=int, default=0)


def main(argv: list[str] | None = None) -> int:
    from gaitjax.programs import CACHE_MAX_MB, cache_dir

    where = cache_dir()
    epilog = (
        f"Compiled programs are kept in {where or '(nowhere: GAITJAX_CACHE=off)'} and reused by later runs; "
        "GAITJAX_CACHE_DIR or --program-cache moves it, GAITJAX_CACHE=off turns it off, "
        f"GAITJAX_CACHE_MAX_MB bounds it (default {CACHE_MAX_MB} MB; least recently used entries go "
        "first)."
    )
    parser = argparse.ArgumentParser(prog="gaitjax", description=__doc__, epilog=epilog)
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="project a noisy bundled trial onto its constraints")
    demo.add_argument("--rate", type=float, default=100.0, help="sampling rate, Hz (divides 10 kHz)")
    demo.add_argument("--noise", type=float, default=1.0, help="noise added to every coordinate, mm")
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(run=_demo)
    model = commands.add_parser("model", help="print a ready-made model's counts and check them")
    model.add_argument("name", choices=["whole-body", "lower-body", "sagittal"])
    model.add_argument("--height", type=float, default=1.70, help="subject height, m")
    model.add_argument("--mass", type=float, default=70.0, help="subject mass, kg (whole-body)")
    model.add_argument("--segments", default=None, help="TOML file of measured segment properties (whole-body)")
    model.add_argument("--side", choices=["r", "l"], default="r", help="leg (sagittal)")
    model.add_argument("--trunk", action="store_true", help="add a trunk as the base body (sagittal)")
    model.set_defaults(run=_model)
    analyze = commands.add_parser(
        "analyze", help="joint moments of a lab trial (or a bundled one), tables and plots", epilog=epilog
    )
    _analyze_arguments(analyze)
    analyze.set_defaults(run=_analyze)
    fit = commands.add_parser(
        "fit",
        help="analyze --fit: the dynamics pass (joint-angle corrections, segment masses, centres of mass)",
        epilog=epilog,
    )
    _analyze_arguments(fit)
    fit.set_defaults(run=_fit)
    batch = commands.add_parser(
        "batch",
        help="a cohort: every trial of a manifest, tables per trial, tables and plots for the cohort",
        epilog=epilog,
    )
    batch.add_argument("manifest", help="TOML manifest of subjects and trials (see gaitjax.batch.manifest)")
    batch.add_argument("--out", required=True, help="folder: <subject>/<trial>/ per trial, cohort/ for the cohort")
    where_to = batch.add_mutually_exclusive_group()
    where_to.add_argument("--workers", type=int, help="run on a local Dask cluster of this many processes")
    where_to.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask scheduler (tcp://host:8786)")
    batch.add_argument(
        "--plots",
        action="store_true",
        help="each trial's plots too, as analyze draws them (three to four times the time)",
    )
    batch.add_argument("--no-progress", action="store_true", help="no progress bar")
    batch.add_argument("--program-cache", metavar="DIR|off", help="as for analyze")
    batch.set_defaults(run=_batch)
    args = parser.parse_args(argv)
    cache = getattr(args, "program_cache", None)
    if cache is not None:
        os.environ.update({"GAITJAX_CACHE": "off"} if cache == "off" else {"GAITJAX_CACHE_DIR": cache})
    return args.run(args)


def run() -> None:
    """The ``gaitjax`` command: `main`, then out of the process without Python's teardown of JAX
    and XLA (half a second after a run), once the programs built in the background are in the
    program cache and the output is flushed."""
    code = main()
    from gaitjax.programs import wait_for_builds

    wait_for_builds()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
