"""Run a cohort: every trial of a manifest through `gaitjax.pipeline.analyze_trial`, one after
the other in this process or spread over the workers of a Dask cluster, then the cohort's
tables and plots.

Each trial's outputs go to ``OUT/<subject>/<trial>/`` as ``gaitjax analyze`` writes them
(every table and ``summary.json``; its plots only with ``plots=True``, which cost three to four
times a trial's analysis): into a temporary folder first, renamed when whole, so a folder that
exists is complete, and a rerun skips it while its inputs are those its ``status.json``
records (`input_digest`: the files' contents, the subject, the options, gaitjax's version; and
its plots, when they are asked for). A trial that fails is recorded with its error (in
``OUT/cohort/summary.csv``) and the others go on. On Dask every worker is a process that loads
or compiles each program once and reuses it for all the trials it gets (the on-disk program
cache is shared); a trial whose worker dies is retried once on another (`local_client` sets the
scheduler's ``distributed.scheduler.allowed-failures`` to 1; set it so on a scheduler of your
own), and a trial lost twice is recorded as failed. A subject with a manifest ``fit`` is one task: its
trials analysed, then fitted together (`analyze_subject`), complete only as a whole.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import shutil
import time
import traceback
from dataclasses import dataclass, replace
from importlib import metadata
from pathlib import Path

from ..fitting import FIT_KINDS, fit_trials
from ..io import check_output_folder, collected_warnings
from ..pipeline import analyze_trial
from ..pipeline.inputs import read_lab_files
from ..report import preload_plotting, write_outputs
from ..uncertainty import moment_uncertainty, noise_model
from .cohort import write_cohort
from .manifest import Manifest, TrialSpec, load_manifest

__all__ = ["Cohort", "analyze_spec", "analyze_subject", "analyze_task", "input_digest", "local_client", "run"]

STATUS_FILE = "status.json"  # per trial: what `run` needs to rebuild its summary row
FIT_SEGMENTS = "fit_segments.toml"  # per fitted subject: its fitted segments, for --segments


@dataclass(frozen=True)
class Cohort:
    """A cohort run: `rows` (one dict per trial, the columns of ``summary.csv``; ``status``
    ``ok``, ``flagged`` — analysed, but a plausibility check failed, docs/method.md §16 — or
    ``failed``), `out` the output folder, `skipped` trials already complete before this run."""

    rows: tuple[dict, ...]
    out: Path
    skipped: tuple[str, ...]

    @property
    def failed(self) -> tuple[dict, ...]:
        return tuple(r for r in self.rows if r["status"] == "failed")

    @property
    def flagged(self) -> tuple[dict, ...]:
        return tuple(r for r in self.rows if r["status"] == "flagged")


def run(manifest, out, *, client=None, progress: bool = True, plots: bool = False) -> Cohort:
    """Analyse every trial of `manifest` (a `Manifest` or a path) into `out`; with a Dask
    `client` (``distributed.Client``) on its workers, else here, one after the other; `plots`:
    each trial's plots too (the cohort's plots are always drawn). A subject with a ``fit`` is one
    task (`analyze_subject`), complete only when all its trials are.
    **Returns:** the `Cohort` (also written: ``out/cohort/summary.csv``, ``cycles.csv``, plots)."""
    manifest = manifest if isinstance(manifest, Manifest) else load_manifest(manifest)
    out = check_output_folder(out, what="the cohort's output folder")
    out.mkdir(exist_ok=True)
    tasks = _tasks(manifest)
    done = {}
    for task in tasks:
        finished = [_finished(out, spec, plots, task) for spec in task]
        if all(row is not None for row in finished):
            done |= {spec.name: row for spec, row in zip(task, finished, strict=True)}
    todo = [task for task in tasks if task[0].name not in done]
    bar = _Progress(len(manifest.trials), len(done), enabled=progress)
    rows = dict(done)
    if client is None:
        for task in todo:
            for row in analyze_task(task, str(out), plots=plots):
                rows[f"{row['subject']}/{row['trial']}"] = row
                bar.update(row)
    else:
        from distributed import as_completed

        preload_plotting()  # the cohort's plots' import, while the workers analyse
        futures = {
            client.submit(
                analyze_task, task, str(out), plots=plots, key=f"gaitjax-{task[0].name}-{time.time_ns()}", pure=False
            ): task
            for task in todo
        }
        for future in as_completed(futures):
            task = futures.pop(future)
            try:
                result = future.result()
            except Exception as e:  # noqa: BLE001  (a worker lost twice: the task fails, the cohort goes on)
                result = []
                for spec in task:
                    _remove_partial(out, spec)  # the dead workers' half-written folders
                    result.append(_row(spec, "failed", f"{type(e).__name__}: {e}"))
            future.release()  # else a worker that dies later takes the rows with it, and Dask reruns the task
            for row in result:
                rows[f"{row['subject']}/{row['trial']}"] = row
                bar.update(row)
    bar.close()
    ordered = tuple(rows[spec.name] for spec in manifest.trials)
    write_cohort(out, ordered)
    return Cohort(ordered, out, tuple(spec.name for spec in manifest.trials if spec.name in done))


def _tasks(manifest: Manifest) -> list[tuple[TrialSpec, ...]]:
    """The cohort's units of work: a fitted subject's trials together, every other trial alone."""
    tasks: dict[str, list[TrialSpec]] = {}
    for spec in manifest.trials:
        tasks.setdefault(spec.subject if spec.fit != "off" else spec.name, []).append(spec)
    return [tuple(task) for task in tasks.values()]


def local_client(workers: int):
    """A Dask client of a local cluster of `workers` processes, one thread each, whose programs
    share the cores among them (`gaitjax.programs.threads`); a worker lost twice fails its trial.
    Needs the ``distributed`` extra (``pip install 'gaitjax[distributed]'``).

    The workers are forked from one server process that has imported Dask and gaitjax (Python's
    ``forkserver``, preloaded; where the platform has one): a worker starts with its imports
    done, where a spawned one does them itself, and the cluster closes in 0.1 s instead of 0.8
    (24 walking trials on 2 workers, median of 6 runs interleaved: 10.9 s, spawned 13.2 s;
    2026-12-25, a 2-core AMD EPYC). The server holds no JAX backend (importing gaitjax starts
    none), so each worker starts its own. Each worker gets this process's environment as it is
    at this call, with ``OPENBLAS_NUM_THREADS=1``; what is read at import (OpenBLAS's threads,
    JAX's configuration variables) is the server's, from the environment of the call that
    started it, and OpenBLAS's is set to 1 there while it starts (this process's own is left as
    it was)."""
    try:
        import dask
        from distributed import Client, LocalCluster
        from distributed.utils import get_mp_context
    except ImportError:
        raise ImportError("gaitjax batch --workers needs Dask: pip install 'gaitjax[distributed]'") from None
    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which turns off glibc's
    # adaptive thresholds: every large buffer is mapped afresh and its pages faulted in again,
    # and a trial runs 1.3× slower (filter 2×, ID 1.4×). Unset, the workers inherit this
    # process's environment (a threshold the user set still applies). Each worker's sampling
    # profiler (every 10 ms, for a dashboard this cluster does not serve) holds the GIL a trial
    # needs.
    dask.config.set(
        {
            "distributed.scheduler.allowed-failures": 1,
            "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
            "distributed.worker.profile.enabled": False,
        }
    )
    if "forkserver" in multiprocessing.get_all_start_methods():  # not on Windows: spawned there
        dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"})
        get_mp_context().set_forkserver_preload(["distributed", __name__])
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", GAITJAX_THREADS=str(max(1, (os.cpu_count() or 1) // workers)))
    blas = os.environ.get("OPENBLAS_NUM_THREADS")
    os.environ["OPENBLAS_NUM_THREADS"] = "1"  # the server's, if this call starts it
    try:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, env=env)
    finally:
        if blas is None:
            del os.environ["OPENBLAS_NUM_THREADS"]
        else:
            os.environ["OPENBLAS_NUM_THREADS"] = blas
    return Client(cluster)


def analyze_task(specs: tuple[TrialSpec, ...], out: str, *, plots: bool = False) -> list[dict]:
    """A unit of `run`'s work: a fitted subject's trials (`analyze_subject`) or one trial
    (`analyze_spec`). **Returns:** their summary rows."""
    if specs[0].fit != "off":
        return analyze_subject(specs, out, plots=plots)
    return [analyze_spec(spec, out, plots=plots) for spec in specs]


def analyze_spec(spec: TrialSpec, out: str, *, plots: bool = False) -> dict:
    """One trial, as ``gaitjax analyze`` runs it, into ``out/<subject>/<trial>/`` (its plots
    only if `plots`); its summary row (status ``failed`` with the error message instead of
    raising)."""
    _remove_partial(out, spec)  # left by a worker that died on this trial
    start = time.perf_counter()
    try:
        inputs = input_digest(spec)
        result = _with_uncertainty(_analyze(spec), spec)
        return _write(spec, result, out, inputs=inputs, plots=plots, start=start)
    except Exception as e:  # noqa: BLE001  (`_failed` tells input errors from bugs)
        return _failed(spec, e, start)


def _with_uncertainty(result, spec: TrialSpec):
    """`result` with its moments' uncertainty as `spec` asks (`moment_uncertainty`)."""
    return moment_uncertainty(result, spec.uncertainty, samples=spec.samples, noise=noise_model(**dict(spec.noise)))


def analyze_subject(specs: tuple[TrialSpec, ...], out: str, *, plots: bool = False) -> list[dict]:
    """The trials of one subject with a manifest ``fit``: each analysed as `analyze_spec` does,
    then fitted together (`gaitjax.fitting.fit_trials`: the segments shared, each trial's
    corrections its own) and written with its fit, as ``gaitjax analyze --fit`` writes it; the
    subject's fitted segments also in ``out/<subject>/fit_segments.toml``. A trial that fails,
    or whose plausibility checks flag it, is left out of the fit (a flagged one is written
    unfitted). If the fit fails, every trial is written unfitted and its row is ``failed`` with
    the fit's error, so a rerun tries again. **Returns:** the trials' rows."""
    subject, start = specs[0].subject, time.perf_counter()
    segments = Path(out) / subject / FIT_SEGMENTS
    segments.unlink(missing_ok=True)  # an earlier fit's, for other trials
    rows, results = {}, {}
    for spec in specs:
        _remove_partial(out, spec)
        try:
            results[spec.name] = _analyze(spec)
        except Exception as e:  # noqa: BLE001
            rows[spec.name] = _failed(spec, e, start)
    fitted = [name for name, result in results.items() if result.status == "ok"]
    fits, error, notes = {}, "", {}
    for name in results.keys() - set(fitted):
        notes[name] = f"left out of the fit of subject {subject}: its plausibility checks flagged it"
    if fitted:
        try:
            trials = [results[name] for name in fitted]
            pairs = fit_trials(
                trials, free=FIT_KINDS[specs[0].fit], steps=specs[0].fit_steps, acceleration=specs[0].fit_acceleration
            )
        except Exception as e:  # noqa: BLE001  (the trials are still written, unfitted)
            error = f"the fit of subject {subject}: {type(e).__name__}: {e}"
        else:
            for name, (result, how) in zip(fitted, pairs, strict=True):
                results[name], fits[name] = result, how
            _write_text(segments, pairs[0][1].segments_toml())
    share = (time.perf_counter() - start) / len(specs)  # each row: its share of the analyses and the fit
    for spec in specs:
        if spec.name in rows:
            continue
        begun = time.perf_counter()
        try:
            result = _with_uncertainty(results[spec.name], spec)
            inputs = input_digest(spec, fitted_with=specs)
            fit, failed = fits.get(spec.name), error if spec.name in fitted else ""
            note = notes.get(spec.name, "")
            rows[spec.name] = _write(
                spec,
                result,
                out,
                inputs=inputs,
                plots=plots,
                start=begun - share,
                fit=fit,
                error=failed,
                note=note,
            )
        except Exception as e:  # noqa: BLE001
            rows[spec.name] = _failed(spec, e, start)
    return [rows[spec.name] for spec in specs]


def _write(
    spec: TrialSpec,
    result,
    out: str,
    *,
    inputs: str,
    plots: bool,
    start: float,
    fit=None,
    error: str = "",
    note: str = "",
) -> dict:
    """Write `result` (and its `fit`) into ``out/<subject>/<trial>/`` with its ``status.json``;
    its row (``failed`` with `error` when one is given; `note` in its error column otherwise;
    its seconds since `start`)."""
    row = {}

    def status(folder: Path) -> dict[str, str]:
        summary = json.loads((folder / "summary.json").read_text())
        state = "failed" if error else summary.get("status", "ok")
        row.update(_row(spec, state, error or note, summary, seconds=time.perf_counter() - start, inputs=inputs))
        row["plots"] = plots
        return {STATUS_FILE: json.dumps(row, indent=1)}

    final = Path(out) / spec.subject / spec.trial
    write_outputs(result, final, subject=spec.subject, trial=spec.trial, extra=status, fit=fit, plots=plots)
    return row


def _failed(spec: TrialSpec, e: Exception, start: float) -> dict:
    """The row of a trial that raised `e`: gaitjax's input errors and files' errors by their
    message, anything else (a bug) with where it was raised."""
    seconds = time.perf_counter() - start
    if isinstance(e, (ValueError, KeyError, RuntimeError, OSError)):
        return _row(spec, "failed", f"{type(e).__name__}: {e}", seconds=seconds)
    where = traceback.extract_tb(e.__traceback__)[-1]
    return _row(spec, "failed", f"{type(e).__name__}: {e} (at {where.filename}:{where.lineno})", seconds=seconds)


def _write_text(path: Path, text: str) -> None:
    """`path` holding `text`, whole: written beside it, then renamed onto it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def input_digest(spec: TrialSpec, fitted_with: tuple[TrialSpec, ...] = ()) -> str:
    """A SHA-256 of everything a trial's outputs depend on: the contents of its files (markers,
    forces and a ``.mot``'s ``.xml``, static trial, segments, a marker map's TOML), the subject's
    mass, height, fit and its steps, the options (model, side, cut-off, axes, units, map) and gaitjax's
    version; for a fitted subject's trial, also the digests of every trial `fitted_with` it.
    A trial is complete only for the digest its ``status.json`` records."""
    files = {k: getattr(spec, k) for k in ("markers", "forces", "static", "segments")}
    if spec.forces.suffix.lower() == ".mot":
        files["forces_xml"] = spec.forces.with_suffix(".xml")
    if spec.marker_map and spec.marker_map.endswith(".toml"):
        files["marker_map"] = Path(spec.marker_map)
    what = {
        "files": {k: _file_digest(p) for k, p in files.items() if p is not None},
        "subject": {"mass": spec.mass, "height": spec.height},
        "options": {
            k: getattr(spec, k)
            for k in ("model", "side", "cutoff", "up", "units", "marker_map", "uncertainty", "samples", "noise", "fit")
        },
        "gaitjax": _version(),
    }
    if spec.fit_steps is not None:  # only where given: the digests of trials without it stay as they were
        what["options"]["fit_steps"] = spec.fit_steps
    if spec.fit_acceleration:
        what["options"]["fit_acceleration"] = spec.fit_acceleration
    if spec.ends != "odd":  # likewise
        what["options"]["ends"] = spec.ends
    if fitted_with:
        what["fitted_with"] = [input_digest(other) for other in fitted_with]
    return hashlib.sha256(json.dumps(what, sort_keys=True, default=str).encode()).hexdigest()


def _file_digest(path: Path) -> str:
    try:
        with open(path, "rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    except OSError:
        return "missing"


def _version() -> str:
    try:
        return metadata.version("gaitjax")
    except metadata.PackageNotFoundError:
        return "unknown"


def _remove_partial(out, spec: TrialSpec) -> None:
    """Remove the temporary folders ``.<trial>.tmp-<pid>`` (and ``.old-<pid>``) of this trial's
    unfinished attempts."""
    for pattern in (f".{spec.trial}.tmp-*", f".{spec.trial}.old-*"):
        for partial in (Path(out) / spec.subject).glob(pattern):
            shutil.rmtree(partial, ignore_errors=True)


def _analyze(spec: TrialSpec):
    """The trial's `Result` (without its uncertainty), with the warnings its stages gave."""
    with collected_warnings() as noted:
        files = read_lab_files(
            spec.markers,
            spec.forces,
            static=spec.static,
            marker_map=spec.marker_map,
            model=spec.model,
            up=spec.up,
            units=spec.units,
        )
        result = analyze_trial(
            files.markers,
            files.plates,
            marker_map=files.marker_map,
            static=files.static,
            mass=spec.mass,
            height=spec.height,
            model=files.model,
            side=spec.side,
            segments=spec.segments,
            cutoff=spec.cutoff,
            ends=spec.ends,
        )
    return replace(result, warnings=tuple(noted) + result.warnings)


def _finished(out: Path, spec: TrialSpec, plots: bool, task: tuple[TrialSpec, ...]) -> dict | None:
    """The row of a trial whose outputs are complete from an earlier run on the same inputs
    (`input_digest`; of the whole `task` for a fitted subject), with its plots if `plots`, else
    ``None``."""
    status = out / spec.subject / spec.trial / STATUS_FILE
    try:
        row = json.loads(status.read_text())
    except (OSError, ValueError):
        return None
    if row.get("status") not in ("ok", "flagged") or (plots and not row.get("plots")):
        return None
    inputs = input_digest(spec, fitted_with=task) if spec.fit != "off" else input_digest(spec)
    return row if row.get("inputs") == inputs else None


def _row(
    spec: TrialSpec, status: str, error: str, summary: dict | None = None, seconds: float = 0.0, inputs: str = ""
) -> dict:
    """The trial's ``summary.csv`` row: what, its status, and the numbers of its summary."""
    row = {
        "subject": spec.subject,
        "trial": spec.trial,
        "status": status,
        "error": error,
        "markers": str(spec.markers),
        "seconds": round(seconds, 3),
    }
    if summary is None:
        return row
    row["inputs"] = inputs
    checks, base = summary["checks"], summary["base_residuals"]["mass_orthogonal"]
    row |= {
        "frames": summary["frames"],
        "cutoff_hz": summary["cutoff_hz"]["markers"],
        "max_phi_after": summary["max_constraint_violation"]["after_projection"],
        "all_converged": summary["convergence"]["all_converged"],
        "flagged_frames": "; ".join(f"{k}: {v}" for k, v in summary.get("flagged_frames", {}).items() if v),
        "residual_force_peak_n": max(base["force_peak_n"]),
        "residual_moment_peak_nm": max(base["moment_peak_nm"]),
        "warnings": len(summary["warnings"]),
    }
    plausibility = checks.get("plausibility", {})
    row["flags"] = "; ".join(n for n, c in plausibility.items() if c["status"] == "flagged")
    row["repaired"] = "; ".join(n for n, c in plausibility.items() if c["status"] == "repaired")
    row |= {f"check_{n}": c["value"] for n, c in plausibility.items()}
    for side, value in checks.get("peak_plantarflexor_moment_nm_per_kg", {}).items():
        row[f"peak_plantarflexor_{side}_nm_per_kg"] = value
    for side, cycle in summary.get("gait_cycle", {}).items():
        row[f"strides_{side}"] = cycle["strides"]
    if "fit" in summary:  # the fitted variant's residuals (the dynamics pass: on the measured frames)
        fit = summary["fit"]
        after = fit["base_residuals"]["after"]
        row |= {
            "fit": fit["status"],
            "fit_residual_force_peak_n": max(after["force_peak_n"]),
            "fit_residual_moment_peak_nm": max(after["moment_peak_nm"]),
        }
        if "marker_rmse_mm" in fit:
            row["fit_marker_rmse_mm"] = fit["marker_rmse_mm"]["after"]
            row["fit_angle_change_max_deg"] = fit["driver_rms_change"]["largest_joint"][1]
            row["fit_moment_change_max_nm"] = fit["moment_rms_change"]["largest_joint"][1]
    for name, sd in summary.get("uncertainty", {}).get("sd_rms", {}).items():
        if name.startswith(("hip_", "knee_", "ankle_")):  # within-trial: RMS SD over the trial
            row[f"uncertainty_sd_{name}"] = sd
    return row


class _Progress:
    """Trials done, failed and remaining, as a tqdm bar (nothing when disabled)."""

    def __init__(self, total: int, skipped: int, *, enabled: bool):
        self.failed = 0
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=skipped, unit="trial", desc="gaitjax batch")
            self.bar.set_postfix(failed=0, skipped=skipped)
            self.skipped = skipped

    def update(self, row: dict) -> None:
        self.failed += row["status"] == "failed"
        if self.bar is not None:
            self.bar.set_postfix(failed=self.failed, skipped=self.skipped, last=f"{row['subject']}/{row['trial']}")
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
