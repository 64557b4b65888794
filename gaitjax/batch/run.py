"""Run a cohort: every trial of a manifest through `gaitjax.pipeline.analyze_trial`, one after
the other in this process or spread over the workers of a Dask cluster, then the cohort's
tables and plots.

Each trial's outputs go to ``OUT/<subject>/<trial>/`` as ``gaitjax analyze`` writes them
(every table and ``summary.json``; its plots only with ``plots=True``, which triple a trial's
time): into a temporary folder first, renamed when whole, so a folder that exists is complete,
and a rerun skips it while its inputs are those its ``status.json`` records (`input_digest`:
the files' contents, the subject, the options, gaitjax's version; and its plots, when they are
asked for). A trial that fails is recorded with its error (in ``OUT/cohort/summary.csv``) and
the others go on. On Dask every worker is a process that loads or compiles each program once
and reuses it for all the trials it gets (the on-disk program cache is shared); a trial whose
worker dies is retried once on another (`local_client` sets the scheduler's
``distributed.scheduler.allowed-failures`` to 1; set it so on a scheduler of your own), and a
trial lost twice is recorded as failed.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
import traceback
from dataclasses import dataclass, replace
from importlib import metadata
from pathlib import Path

from ..io import check_output_folder, collected_warnings
from ..pipeline import analyze_trial
from ..pipeline.inputs import read_lab_files
from ..report import write_outputs
from ..uncertainty import moment_uncertainty
from .cohort import write_cohort
from .manifest import Manifest, TrialSpec, load_manifest

__all__ = ["Cohort", "analyze_spec", "input_digest", "local_client", "run"]

STATUS_FILE = "status.json"  # per trial: what `run` needs to rebuild its summary row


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
    each trial's plots too (the cohort's plots are always drawn).
    **Returns:** the `Cohort` (also written: ``out/cohort/summary.csv``, ``cycles.csv``, plots)."""
    manifest = manifest if isinstance(manifest, Manifest) else load_manifest(manifest)
    out = check_output_folder(out, what="the cohort's output folder")
    out.mkdir(exist_ok=True)
    done = {spec.name: _finished(out, spec, plots) for spec in manifest.trials}
    todo = [spec for spec in manifest.trials if done[spec.name] is None]
    bar = _Progress(len(manifest.trials), len(manifest.trials) - len(todo), enabled=progress)
    rows = {name: row for name, row in done.items() if row is not None}
    if client is None:
        for spec in todo:
            rows[spec.name] = analyze_spec(spec, str(out), plots=plots)
            bar.update(rows[spec.name])
    else:
        from distributed import as_completed

        futures = {
            client.submit(
                analyze_spec, spec, str(out), plots=plots, key=f"gaitjax-{spec.name}-{time.time_ns()}", pure=False
            ): spec
            for spec in todo
        }
        for future in as_completed(futures):
            spec = futures.pop(future)
            try:
                rows[spec.name] = future.result()
            except Exception as e:  # noqa: BLE001  (a worker lost twice: the trial fails, the cohort goes on)
                _remove_partial(out, spec)  # the dead workers' half-written folders
                rows[spec.name] = _row(spec, "failed", f"{type(e).__name__}: {e}")
            future.release()  # else a worker that dies later takes the row with it, and Dask reruns the trial
            bar.update(rows[spec.name])
    bar.close()
    ordered = tuple(rows[spec.name] for spec in manifest.trials)
    write_cohort(out, ordered)
    return Cohort(ordered, out, tuple(n for n, r in done.items() if r is not None))


def local_client(workers: int):
    """A Dask client of a local cluster of `workers` processes, one thread each (a trial's
    compiled programs use the cores themselves); a worker lost twice fails its trial.
    Needs the ``distributed`` extra (``pip install 'gaitjax[distributed]'``)."""
    try:
        import dask
        from distributed import Client, LocalCluster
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
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        env={"OPENBLAS_NUM_THREADS": "1"},
    )
    return Client(cluster)


def analyze_spec(spec: TrialSpec, out: str, *, plots: bool = False) -> dict:
    """One trial, as ``gaitjax analyze`` runs it, into ``out/<subject>/<trial>/`` (its plots
    only if `plots`); its summary row (status ``failed`` with the error message instead of
    raising)."""
    final = Path(out) / spec.subject / spec.trial
    _remove_partial(out, spec)  # left by a worker that died on this trial
    start = time.perf_counter()
    try:
        inputs = input_digest(spec)
        with collected_warnings() as noted:
            result = _analyze(spec)
        result = replace(result, warnings=tuple(noted) + result.warnings)
        row = {}

        def status(folder: Path) -> dict[str, str]:
            summary = json.loads((folder / "summary.json").read_text())
            row.update(
                _row(spec, summary.get("status", "ok"), "", summary, seconds=time.perf_counter() - start, inputs=inputs)
            )
            row["plots"] = plots
            return {STATUS_FILE: json.dumps(row, indent=1)}

        write_outputs(result, final, subject=spec.subject, trial=spec.trial, extra=status, plots=plots)
        return row
    except (ValueError, KeyError, RuntimeError, OSError) as e:  # gaitjax's input errors, files
        return _row(spec, "failed", f"{type(e).__name__}: {e}", seconds=time.perf_counter() - start)
    except Exception as e:  # noqa: BLE001  (a bug: say where, keep the cohort going)
        where = traceback.extract_tb(e.__traceback__)[-1]
        return _row(
            spec,
            "failed",
            f"{type(e).__name__}: {e} (at {where.filename}:{where.lineno})",
            seconds=time.perf_counter() - start,
        )


def input_digest(spec: TrialSpec) -> str:
    """A SHA-256 of everything a trial's outputs depend on: the contents of its files (markers,
    forces and a ``.mot``'s ``.xml``, static trial, segments, a marker map's TOML), the subject's
    mass and height, the options (model, side, cut-off, axes, units, map) and gaitjax's version.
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
            for k in ("model", "side", "cutoff", "up", "units", "marker_map", "uncertainty", "samples")
        },
        "gaitjax": _version(),
    }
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
    )
    return moment_uncertainty(result, spec.uncertainty, samples=spec.samples)


def _finished(out: Path, spec: TrialSpec, plots: bool) -> dict | None:
    """The row of a trial whose outputs are complete from an earlier run on the same inputs
    (`input_digest`), with its plots if `plots`, else ``None``."""
    status = out / spec.subject / spec.trial / STATUS_FILE
    try:
        row = json.loads(status.read_text())
    except (OSError, ValueError):
        return None
    if row.get("status") not in ("ok", "flagged") or (plots and not row.get("plots")):
        return None
    return row if row.get("inputs") == input_digest(spec) else None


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
