"""Run a cohort: every trial of a manifest through `gaitjax.pipeline.analyze_trial`, one after
the other in this process or spread over the workers of a Dask cluster, then the cohort's
tables and plots.

Each trial's outputs go to ``OUT/<subject>/<trial>/`` exactly as ``gaitjax analyze`` writes
them: into a temporary folder first, renamed when whole, so a folder that exists is complete
and a rerun skips it. A trial that fails is recorded with its error (in ``OUT/cohort/
summary.csv``) and the others go on. On Dask every worker is a process that loads or compiles
each program once and reuses it for all the trials it gets (the on-disk program cache is
shared); a trial whose worker dies is retried once on another (`local_client` sets the
scheduler's ``distributed.scheduler.allowed-failures`` to 1; set it so on a scheduler of your
own), and a trial lost twice is recorded as failed.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from ..io import read_forces, read_markers
from ..landmarks import guess_marker_map, load_marker_map
from ..pipeline import analyze_trial
from ..report import write_outputs
from .cohort import write_cohort
from .manifest import Manifest, TrialSpec, load_manifest

__all__ = ["Cohort", "analyze_spec", "local_client", "run"]

STATUS_FILE = "status.json"  # per trial: what `run` needs to rebuild its summary row


@dataclass(frozen=True)
class Cohort:
    """A cohort run: `rows` (one dict per trial, the columns of ``summary.csv``; ``status``
    ``ok``, ``flagged`` — analysed, but a plausibility check failed, docs/method.md §15 — or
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


def run(manifest, out, *, client=None, progress: bool = True) -> Cohort:
    """Analyse every trial of `manifest` (a `Manifest` or a path) into `out`; with a Dask
    `client` (``distributed.Client``) on its workers, else here, one after the other.
    **Returns:** the `Cohort` (also written: ``out/cohort/summary.csv``, ``cycles.csv``, plots)."""
    manifest = manifest if isinstance(manifest, Manifest) else load_manifest(manifest)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = {spec.name: _finished(out, spec) for spec in manifest.trials}
    todo = [spec for spec in manifest.trials if done[spec.name] is None]
    bar = _Progress(len(manifest.trials), len(manifest.trials) - len(todo), enabled=progress)
    rows = {name: row for name, row in done.items() if row is not None}
    if client is None:
        for spec in todo:
            rows[spec.name] = analyze_spec(spec, str(out))
            bar.update(rows[spec.name])
    else:
        from distributed import as_completed

        futures = {
            client.submit(analyze_spec, spec, str(out), key=f"gaitjax-{spec.name}-{time.time_ns()}", pure=False): spec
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
    # process's environment (a threshold the user set still applies).
    dask.config.set(
        {
            "distributed.scheduler.allowed-failures": 1,
            "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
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


def analyze_spec(spec: TrialSpec, out: str) -> dict:
    """One trial, as ``gaitjax analyze`` runs it, into ``out/<subject>/<trial>/``; its summary
    row (status ``failed`` with the error message instead of raising)."""
    final = Path(out) / spec.subject / spec.trial
    _remove_partial(out, spec)  # left by a worker that died on this trial
    tmp = final.with_name(f".{spec.trial}.tmp-{os.getpid()}")
    start = time.perf_counter()
    try:
        result = _analyze(spec)
        shutil.rmtree(tmp, ignore_errors=True)
        write_outputs(result, tmp, subject=spec.subject, trial=spec.trial)
        summary = json.loads((tmp / "summary.json").read_text())
        row = _row(spec, summary.get("status", "ok"), "", summary, seconds=time.perf_counter() - start)
        (tmp / STATUS_FILE).write_text(json.dumps(row, indent=1))
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        return row
    except (ValueError, KeyError, RuntimeError, OSError) as e:  # gaitjax's input errors, files
        shutil.rmtree(tmp, ignore_errors=True)
        return _row(spec, "failed", f"{type(e).__name__}: {e}", seconds=time.perf_counter() - start)
    except Exception as e:  # noqa: BLE001  (a bug: say where, keep the cohort going)
        shutil.rmtree(tmp, ignore_errors=True)
        where = traceback.extract_tb(e.__traceback__)[-1]
        return _row(
            spec,
            "failed",
            f"{type(e).__name__}: {e} (at {where.filename}:{where.lineno})",
            seconds=time.perf_counter() - start,
        )


def _remove_partial(out, spec: TrialSpec) -> None:
    """Remove the temporary folders ``.<trial>.tmp-<pid>`` of this trial's unfinished attempts."""
    for partial in (Path(out) / spec.subject).glob(f".{spec.trial}.tmp-*"):
        shutil.rmtree(partial, ignore_errors=True)


def _analyze(spec: TrialSpec):
    markers = read_markers(spec.markers, spec.up)
    plates = read_forces(spec.forces, spec.up or markers.up.lstrip("+-"))
    static = read_markers(spec.static, spec.up) if spec.static else None
    marker_map = load_marker_map(spec.marker_map) if spec.marker_map else guess_marker_map(markers)
    return analyze_trial(
        markers,
        plates,
        marker_map=marker_map,
        static=static,
        mass=spec.mass,
        height=spec.height,
        model=spec.model,
        side=spec.side,
        segments=spec.segments,
        cutoff=spec.cutoff,
    )


def _finished(out: Path, spec: TrialSpec) -> dict | None:
    """The row of a trial whose outputs are complete from an earlier run, else ``None``."""
    status = out / spec.subject / spec.trial / STATUS_FILE
    try:
        row = json.loads(status.read_text())
    except (OSError, ValueError):
        return None
    return row if row.get("status") in ("ok", "flagged") else None


def _row(spec: TrialSpec, status: str, error: str, summary: dict | None = None, seconds: float = 0.0) -> dict:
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
