"""The cohort's own outputs, in ``OUT/cohort/``, built from the trials' files (so that trials
finished in an earlier run count too):

- ``summary.csv``: one row per trial — status (``ok``, ``flagged``, ``failed``) and error,
  frames, cut-off, max|Φ| after the projection, convergence, flagged frames, peak base
  residuals, peak plantarflexor moments, strides per side, seconds, the plausibility checks
  that flagged (``flags``) or repaired (``repaired``) and each check's value (``check_<name>``,
  docs/method.md §16); with the manifest's ``uncertainty``, each hip, knee and ankle moment
  column's within-trial RMS SD (``uncertainty_sd_<column>``, docs/method.md §17); for a fitted
  subject's trials the fit's status and its residuals after (``fit``,
  ``fit_residual_force_peak_n``, ``fit_residual_moment_peak_nm``, ``fit_marker_rmse_mm``, and the
  largest RMS change of a joint angle and of a joint moment, ``fit_angle_change_max_deg``,
  ``fit_moment_change_max_nm``);
- ``cycles.csv``: every trial's ``cycles.csv`` rows in one long table;
- ``cycles.png`` (all strides of the cohort) and ``<subject>_cycles.png`` (each subject's):
  mean ± SD per side over the gait cycle.

``cycles.csv`` and the plots hold the ``ok`` trials only: a flagged trial's files are written,
but its strides are not averaged into the cohort's.
"""

from __future__ import annotations

import csv
import json
import shutil
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..cycles import PERCENT, GaitCycles, Stride
from ..io import replaced_folder
from ..report import plot_cycles

__all__ = ["read_cycles", "write_cohort"]

_UNITS = {"_per_kg": "N·m/kg", "_moment": "N·m", "_angle": "deg"}


def write_cohort(out: Path, rows) -> None:
    """Write ``out/cohort/`` from the trials' rows and their output folders, whole (a temporary
    folder renamed onto it)."""
    with replaced_folder(Path(out) / "cohort") as folder:
        _write_cohort(folder, Path(out), rows)


def _write_cohort(folder: Path, out: Path, rows) -> None:
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with open(folder / "summary.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, columns)
        writer.writeheader()
        writer.writerows(rows)
    trials = [Path(out) / r["subject"] / r["trial"] for r in rows if r["status"] == "ok"]
    with open(folder / "cycles.csv", "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerow(("subject", "trial", "side", "stride", "percent", "variable", "value"))
        for trial in trials:  # the rows as the trial wrote them, below its header
            with open(trial / "cycles.csv", newline="", encoding="utf-8") as src:
                src.readline()
                fh.write(src.read())
    strides = {trial: _trial_strides(trial) for trial in trials}  # each trial's files read once
    by_subject = defaultdict(list)
    for trial in trials:
        by_subject[trial.parent.name].append(strides[trial])
    title = f"cohort: {len(by_subject)} subject(s), {len(trials)} trial(s)"
    if len(by_subject) == 1:  # the cohort's strides are its one subject's: drawn once, under both names
        (subject,) = by_subject
        plot_cycles(_joined(strides.values()), str(folder / "cycles.png"), title=f"{title} ({subject})")
        shutil.copyfile(folder / "cycles.png", folder / f"{subject}_cycles.png")
        return
    for subject, each in by_subject.items():
        plot_cycles(_joined(each), str(folder / f"{subject}_cycles.png"), title=f"{subject}: {len(each)} trial(s)")
    plot_cycles(_joined(strides.values()), str(folder / "cycles.png"), title=title)


def read_cycles(trials) -> GaitCycles:
    """The strides of the trials' output folders (their ``cycles.csv`` and the stance % of their
    ``summary.json``) as one `GaitCycles`, each stride normalized to [0, 1] s."""
    return _joined([_trial_strides(Path(trial)) for trial in trials])


def _trial_strides(trial: Path) -> tuple[dict[tuple[str, str], list[np.ndarray]], list[Stride]]:
    """One trial's curves, ``(side, variable)`` → its strides' `(101,)` curves in stride order,
    and its strides (normalized to [0, 1] s, toe off from the stance % of ``summary.json``)."""
    series: dict[tuple[str, str, int], np.ndarray] = {}
    with open(trial / "cycles.csv", newline="", encoding="utf-8") as fh:
        rows = csv.reader(fh)
        next(rows)
        for _, _, side, stride, percent, variable, value in rows:
            key = (side, variable, int(stride))
            if key not in series:
                series[key] = np.full(len(PERCENT), np.nan)
            series[key][int(float(percent))] = float(value)
    curves: dict[tuple[str, str], list[np.ndarray]] = defaultdict(list)
    for (side, variable, _), curve in sorted(series.items()):
        curves[(side, variable)].append(curve)
    strides = []
    gait = json.loads((trial / "summary.json").read_text()).get("gait_cycle", {})
    for side, info in gait.items():
        for number, stance in enumerate(info["stance_percent"], start=1):
            toe_off = stance / 100 if stance is not None and np.isfinite(stance) else None
            strides.append(Stride(side, number, 0.0, 1.0, toe_off))
    return curves, strides


def _joined(trials) -> GaitCycles:
    """The `_trial_strides` of several trials as one `GaitCycles`."""
    curves: dict[tuple[str, str], list[np.ndarray]] = defaultdict(list)
    strides = []
    for each, their_strides in trials:
        for key, trial_curves in each.items():
            curves[key].extend(trial_curves)
        strides.extend(their_strides)
    units = {v: next(u for suffix, u in _UNITS.items() if v.endswith(suffix)) for _, v in curves}
    return GaitCycles([], strides, {k: np.stack(v) for k, v in curves.items()}, units)
