"""Files and plots of a pipeline `Result` (`gaitjax.pipeline`): CSV tables, `summary.json`, PNGs.

```python
paths = write_outputs(result, "out/")
```

- `moments.csv`: `time`, one column per driver named as in the model (N·m; N for the base
  translations; positive tends to increase the coordinate), `support_<side>` (Winter's support
  moment, extensors +); `moments_consistent.csv`, `moments_nonconsistent.csv`,
  `moments_consistent_positions.csv`: the same from the comparison variants
  (`gaitjax.pipeline.VARIANTS`).
- `moments_jcs.csv` (models with a pelvis and 3D legs): each hip's, knee's and ankle's net
  moment resolved on the ISB joint coordinate system and on the distal segment's frame, N·m and
  N·m/kg (`gaitjax.dynamics.jcs`: columns ``{joint}_{side}_{component}_{jcs|distal}[_per_kg]``).
- `reactions.csv`: every joint's reaction force and moment (lab axes).
- `residuals.csv`: base residual force and moment of each variant; max|Φ| before and after the
  projection; Newton–Raphson iterations.
- `kinematics.csv`: consistent point coordinates (m) and driver values (rad; the whole-body
  model's anatomical angles in degrees).
- `moments.sto`, `kinematics.sto`: the same two tables as OpenSim storage files (`inDegrees`
  set as the angles are), for OpenSim's plotter and tools.
- `summary.json`: subject, cut-offs, constraint violation, convergence, checks, timings, and
  the gait cycle (events and strides per side, stance %).
- `events.csv`: heel strikes and toe offs (`side, event, time [s], frame, source`: ``plate``
  or ``kinematic``; `gaitjax.cycles`); `cycles.csv`: hip, knee and ankle moments (N·m, N·m/kg)
  and angles (deg) over each stride, long format (`subject, trial, side, stride, percent,
  variable, value`); `cycles.png`: their mean ± SD per side, toe off marked.
- with a fit (`gaitjax analyze --fit`): `fit.json` (also under ``fit`` in `summary.json`),
  `fit.png`, `fit_segments.toml` (the fitted segment masses, for ``--segments``); after the
  dynamics pass also `moments_fitted.csv` (the corrected kinematics with the fitted segments)
  and `kinematics_fitted.csv`, beside the unfitted tables, and the fitted variant's residual
  columns in `residuals.csv`.
- with the moments' uncertainty (`gaitjax.uncertainty.moment_uncertainty`, ``gaitjax analyze
  --uncertainty``): `moments_uncertainty.csv` (`time`, then per column of `moments.csv` —
  and the sagittal leg's ``hip_<side>`` — its SD and its 5 % and 95 % quantiles,
  ``<column>_sd``, ``<column>_q05``, ``<column>_q95``), each source's share under
  ``uncertainty`` in `summary.json`, the 90 % band on `moments.png` and, averaged over each
  side's strides, on `cycles.png`.
- `moments.png` (per side: hip, knee, ankle and support moments of the four variants, the
  paper's Figs 10–13), `residuals.png` (base residuals), `cutoff.png` (the curve the cut-off
  was chosen on: the residual's whiteness, the residual analysis, or the on-plate base residual
  force against the cut-off), `constraints.png` (max|Φ|).

matplotlib is imported only here, and only its object-oriented `Figure` (never pyplot).
"""

from __future__ import annotations

import csv
import gc
import io
import os
import threading
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .cycles import ANGLES, MOMENTS, PERCENT, GaitCycles, gait_cycles, normalize
from .io import check_output_folder, replaced_folder, table_rows, write_csv, write_json_summary, write_sto
from .io.trial import Table
from .kinematics import driver_histories
from .pipeline import VARIANTS, Result

__all__ = ["OUTPUT_NAMES", "check_output", "plot_cycles", "preload_plotting", "write_cycles", "write_outputs"]

_LABELS = {
    "mass_orthogonal": "consistent, mass-orthogonal",
    "consistent": "consistent, drivers' splines (paper)",
    "nonconsistent": "non-consistent",
    "consistent_positions": "consistent positions only",
}
_STYLES = {"mass_orthogonal": "-", "consistent": "-.", "nonconsistent": "--", "consistent_positions": ":"}


def _table(columns: dict[str, tuple[np.ndarray, str | None]]) -> Table:
    names = tuple(columns)
    return Table(
        names,
        tuple(u for _, u in columns.values()),
        np.column_stack([np.asarray(v, dtype=np.float64) for v, _ in columns.values()]),
    )


def _moments_table(result: Result, variant: str) -> Table:
    res = result.dynamics[variant]
    cols = {"time": (result.t, "s")}
    for d in res.topology.drivers:
        cols[d.name] = (res.column(d.name), "N" if d.kind == "position" else "N·m")
    for s in result.sides:
        cols[f"support_{s}"] = (result.joint_moments(variant, s)["support"], "N·m")
    return _table(cols)


def _uncertainty_table(result: Result) -> Table:
    """`moments_uncertainty.csv`: per moment column its SD, 5 % and 95 % quantiles."""
    u = result.uncertainty
    forces = {d.name for d in result.model.topology.drivers if d.kind == "position"}
    cols = {"time": (result.t, "s")}
    for k, name in enumerate(u.names):
        unit = "N" if name in forces else "N·m"
        for what, a in (("sd", u.sd), ("q05", u.q05), ("q95", u.q95)):
            cols[f"{name}_{what}"] = (a[:, k], unit)
    return _table(cols)


def _band(result: Result, side: str, joint: str):
    """The 90 % band ``(q05, q95)`` `(T,)` of a side's ``hip``/``knee``/``ankle``/``support``
    moment (`Result.joint_moments`' convention), or ``None`` without an uncertainty."""
    u = result.uncertainty
    if u is None:
        return None
    key = f"support_{side}" if joint == "support" else result.joints[side][joint][0]
    k = u.names.index(key if key in u.names else f"{joint}_{side}")
    return u.q05[:, k], u.q95[:, k]


def _cycle_bands(result: Result, cycles: GaitCycles) -> dict:
    """``(side, variable)`` → the 90 % band's offsets from the moment `(2, 101)`, averaged over
    the side's strides (`cycles.png`), in the curves' convention (extension +, per kg too)."""
    out = {}
    mass = result.subject.get("mass_kg")
    for side in result.sides:
        mine = [s for s in cycles.strides if s.side == side]
        if result.uncertainty is None or not mine:
            continue
        nominal = result.joint_moments("mass_orthogonal", side)
        for joint, (_, sign) in result.joints[side].items():
            lo, hi = (sign * (b - nominal[joint]) for b in _band(result, side, joint))
            offsets = normalize(result.t, np.column_stack([np.minimum(lo, hi), np.maximum(lo, hi)]), mine).mean(axis=0)
            out[(side, MOMENTS[joint])] = offsets.T
            if mass:
                out[(side, MOMENTS[joint] + "_per_kg")] = offsets.T / mass
    return out


def _jcs_table(result: Result) -> Table | None:
    """`moments_jcs.csv`, or ``None`` for a model without a pelvis and both hips (the sagittal leg)."""
    columns = result.jcs_moments()
    if columns is None:
        return None
    cols = {"time": (result.t, "s")}
    cols |= {name: (v, "N·m/kg" if name.endswith("_per_kg") else "N·m") for name, v in columns.items()}
    return _table(cols)


def _kinematics_table(result: Result, variant: str | None = None) -> Table:
    k = result.kinematics if variant is None else result.variants[variant]
    cols = {"time": (result.t, "s")}
    for name in k.topology.point_names:
        for ax, c in zip("xyz", np.asarray(k.point(name)).T, strict=True):
            cols[f"{name}_{ax}"] = (c, "m")
    if result.angles is not None and variant is None:  # anatomical angles of the whole-body model
        values, angle_unit = np.asarray(result.angles), "deg"
        values = np.where([d.kind == "position" for d in k.topology.drivers], values, np.degrees(values))
    else:
        values, angle_unit = driver_histories(result.model, k.q), "rad"
    for i, d in enumerate(k.topology.drivers):
        cols[d.name] = (values[:, i], "m" if d.kind == "position" else angle_unit)
    return _table(cols)


OUTPUT_NAMES = frozenset(
    {
        "moments.csv",
        "moments.sto",
        "moments_nonconsistent.csv",
        "moments_consistent_positions.csv",
        "moments_consistent.csv",
        "moments_jcs.csv",
        "reactions.csv",
        "residuals.csv",
        "kinematics.csv",
        "kinematics.sto",
        "summary.json",
        "events.csv",
        "cycles.csv",
        "cycles.png",
        "moments.png",
        "residuals.png",
        "constraints.png",
        "cutoff.png",
        "fit.json",
        "fit.png",
        "fit_segments.toml",
        "moments_fitted.csv",
        "kinematics_fitted.csv",
        "moments_uncertainty.csv",
        "status.json",  # a cohort's trial (`gaitjax.batch`)
    }
)
"""Every name `write_outputs` (or a cohort, for its trials) may write into an output folder."""


def check_output(out, what: str = "--out") -> Path:
    """`out` as an absolute path, after refusing one `write_outputs` could not write whole
    (`gaitjax.io.check_output_folder`: a file, not writable, or a folder holding files other
    than a run's outputs); call it before the analysis."""
    return check_output_folder(out, what=what, owned=OUTPUT_NAMES)


def write_outputs(
    result: Result,
    out,
    *,
    truth: dict[str, np.ndarray] | None = None,
    fit=None,
    subject: str = "subject",
    trial: str | None = None,
    extra: Callable[[Path], dict[str, str]] | None = None,
    progress: Callable[[str], object] | None = None,
    plots: bool = True,
) -> list[str]:
    """Write every table, `summary.json` and (unless `plots` is false) the plots of `result`
    into directory `out`, whole:
    into a temporary folder beside it, which then replaces `out` (`gaitjax.io.replaced_folder`;
    a previous run's files do not stay, and a failure leaves `out` as it was).

    `truth`: optional ``hip``/``knee``/``ankle`` `(T,)` moments of the first side, drawn too.
    `subject`, `trial`: the names in `cycles.csv` (default trial: the marker file's name).
    `fit`: a `gaitjax.fitting.SubjectFit` (then `result` is the fitted one): adds `fit.json`
    (parameters before and after, objective history, each term's share, base residuals before
    and after, each driver's change) and `fit.png` (the objective's history; after the dynamics
    pass the residuals before and after and each joint's change of angle, acceleration and moment).
    `extra`: called with the (temporary) folder once every file is in it, returns more files
    to write there, name (of `OUTPUT_NAMES`) → text: a cohort's ``status.json``.
    `progress`: called with each group of files' name as it starts (tables, cycles, plots).
    **Returns:** the paths written."""
    final = check_output(out, "the output folder")
    with _older_objects_frozen(), replaced_folder(final) as tmp:
        paths = _write_outputs(result, tmp, truth, fit, subject, trial, progress or (lambda stage: None), plots)
        for name, text in (extra(tmp) if extra is not None else {}).items():
            (tmp / name).write_text(text, encoding="utf-8")
            paths.append(str(tmp / name))
    return [str(final / Path(p).name) for p in paths]


@contextmanager
def _older_objects_frozen():
    """Keep the objects that exist now out of the garbage collector's passes for the block
    (`gc.freeze`), then hand them back (`gc.unfreeze`): matplotlib allocates enough to trigger
    collections that would otherwise walk every JAX and NumPy object of the process, a quarter
    of the plots' time. A process that froze objects itself is left as it is."""
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _write_outputs(
    result: Result, out, truth, fit, subject: str, trial: str | None, progress, plots: bool
) -> list[str]:
    paths: list[str] = []

    def path(name: str) -> str:
        paths.append(os.path.join(out, name))
        return paths[-1]

    progress("write_tables")
    moments = _moments_table(result, "mass_orthogonal")
    rows = table_rows(moments.values)  # once for the CSV and the storage file
    write_csv(path("moments.csv"), moments, rows=rows)
    write_sto(
        path("moments.sto"),
        moments,
        name="gaitjax net joint moments (mass-orthogonal)",
        rows=rows.replace(",", "\t"),
    )
    write_csv(path("moments_nonconsistent.csv"), _moments_table(result, "nonconsistent"))
    write_csv(path("moments_consistent_positions.csv"), _moments_table(result, "consistent_positions"))
    write_csv(path("moments_consistent.csv"), _moments_table(result, "consistent"))
    if result.uncertainty is not None:
        write_csv(path("moments_uncertainty.csv"), _uncertainty_table(result))
    jcs = _jcs_table(result)
    if jcs is not None:
        write_csv(path("moments_jcs.csv"), jcs)
    res = result.dynamics["mass_orthogonal"]
    cols = {"time": (result.t, "s")}
    for key, col in res.labels():
        if col.quantity.startswith("reaction"):
            cols[key.replace("/", "_")] = (res.column(key), col.unit)
    write_csv(path("reactions.csv"), _table(cols))
    k = result.kinematics
    cols = {
        "time": (result.t, "s"),
        "phi_max_measured": (k.phi_initial, None),
        "phi_max_consistent": (k.phi_max, None),
        "iterations": (k.iterations, None),
        "converged": (k.converged, None),
    }
    for v in VARIANTS + (("fitted",) if "fitted" in result.dynamics else ()):
        d = result.dynamics[v]
        for what, arr, unit in (("force", d.base_force, "N"), ("moment", d.base_moment, "N·m")):
            for i, ax in enumerate("xyz"):
                cols[f"residual_{what}_{ax}_{v}"] = (np.asarray(arr)[:, i], unit)
        cols[f"dynamics_residual_{v}"] = (d.residual, None)
    write_csv(path("residuals.csv"), _table(cols))
    kinematics = _kinematics_table(result)
    rows = table_rows(kinematics.values)
    write_csv(path("kinematics.csv"), kinematics, rows=rows)
    write_sto(
        path("kinematics.sto"),
        kinematics,
        name="gaitjax consistent kinematics",
        in_degrees=result.angles is not None,
        rows=rows.replace(",", "\t"),
    )
    progress("write_gait_cycles")
    cycles = gait_cycles(result)
    fitted = {} if fit is None else {"fit": fit.summary()}  # also in fit.json
    write_json_summary(path("summary.json"), result.summary() | {"gait_cycle": cycles.summary()} | fitted)
    _write_events(path("events.csv"), cycles)
    trial = trial or Path(str(result.subject.get("markers") or "trial")).stem
    write_cycles(path("cycles.csv"), cycles, subject, trial)
    if "fitted" in result.dynamics:
        write_csv(path("moments_fitted.csv"), _moments_table(result, "fitted"))
        write_csv(path("kinematics_fitted.csv"), _kinematics_table(result, "fitted"))
    if fit is not None:
        write_json_summary(path("fit.json"), fit.summary())
        Path(path("fit_segments.toml")).write_text(fit.segments_toml(), encoding="utf-8")
    if not plots:
        return paths
    progress("write_plots")
    plot_cycles(cycles, path("cycles.png"), bands=_cycle_bands(result, cycles))
    _plot_moments(result, path("moments.png"), truth)
    _plot_residuals(result, path("residuals.png"))
    _plot_cutoff(result, path("cutoff.png"))
    _plot_constraints(result, path("constraints.png"))
    if fit is not None:
        _plot_fit(fit, path("fit.png"), result)
    return paths


def write_cycles(path: str, cycles: GaitCycles, subject: str, trial: str) -> None:
    """`cycles.csv`, the rows of `GaitCycles.rows`, a stride's 101 lines at a time."""
    header = ("subject", "trial", "side", "stride", "percent", "variable", "value")
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for (side, variable), curves in cycles.curves.items():
            numbers = [s.number for s in cycles.strides if s.side == side]
            for number, curve in zip(numbers, curves, strict=True):
                fields = io.StringIO()
                csv.writer(fields).writerow((subject, trial, side, number, ""))  # quoted as csv would
                head = fields.getvalue().removesuffix("\r\n")
                lines = [f"{p},{variable},%.12g\r\n" % v for p, v in zip(PERCENT.tolist(), curve.tolist(), strict=True)]
                fh.write(head + head.join(lines))


def _write_events(path: str, cycles: GaitCycles) -> None:
    rows = ([e.side, e.kind, f"{e.time:.6f}", e.frame, e.source] for e in cycles.events)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(("side", "event", "time [s]", "frame", "source"))
        writer.writerows(rows)


def plot_cycles(cycles: GaitCycles, png: str, *, title: str | None = None, bands: dict | None = None) -> None:
    """`cycles.png`: hip, knee and ankle moments (N·m/kg when the mass is known) and angles over
    the gait cycle, mean ± SD per side over the strides, the mean toe off as a dashed line
    (stance before, swing after); `bands`: ``(side, variable)`` → `(2, 101)` offsets of a
    within-trial 90 % band from the mean, drawn dotted."""
    fig, axes = _figure(2, 3, figsize=(13, 6.4), sharex=True)
    if title:
        fig.subplots_adjust(top=1 - 0.6 / 6.4)
        fig.suptitle(title, fontsize=10, y=1 - 0.12 / 6.4, va="top")
    colours = {"r": "tab:red", "l": "tab:blue"}
    per_kg = "_per_kg" if any(v.endswith("_per_kg") for v in cycles.variables()) else ""
    for col, joint in enumerate(("hip", "knee", "ankle")):
        for row, variable in enumerate((MOMENTS[joint] + per_kg, f"{joint}_{ANGLES[joint]}_angle")):
            ax = axes[row, col]
            ax.set_title(variable.replace("_", " "), fontsize=9, y=1.0)
            for side in ("r", "l"):
                if (side, variable) not in cycles.curves:
                    continue
                mean, sd = cycles.mean_sd(side, variable)
                n = len(cycles.curves[(side, variable)])
                ax.fill_between(PERCENT, mean - sd, mean + sd, color=colours[side], alpha=0.2, lw=0)
                ax.plot(PERCENT, mean, color=colours[side], label=f"{side} ({n} stride{'s' * (n > 1)})")
                if bands and (side, variable) in bands:
                    lo, hi = bands[(side, variable)]
                    ax.plot(
                        PERCENT, mean + lo, ":", color=colours[side], lw=1.0, label=f"{side}: 90 % band, within trial"
                    )
                    ax.plot(PERCENT, mean + hi, ":", color=colours[side], lw=1.0)
                stance = np.nanmean([s.stance_percent for s in cycles.strides if s.side == side])
                if np.isfinite(stance):
                    ax.axvline(stance, color=colours[side], ls="--", lw=0.8)
                ax.set_ylabel(cycles.units[variable])
    for ax in axes[-1]:
        ax.set_xlabel("gait cycle (%): stance | swing at the dashed toe off")
        ax.set_xlim(0, 100)
    if cycles.curves:
        axes[0, 0].legend(fontsize=8)
    else:
        fig.text(0.5, 0.5, "no complete stride (heel strike to heel strike) in this trial", ha="center")
    _save(fig, png)


def _plot_fit(fit, png: str, result: Result) -> None:
    """The objective's history; after the dynamics pass also the base residual force and
    moment before (``consistent``) and after (``fitted``), the measured frames shaded, and each
    joint's RMS change of angle, of angular acceleration and of moment."""
    if "fitted" not in result.dynamics:
        fig, ax = _figure(figsize=(6, 3.6))
        ax.semilogy(np.asarray(fit.report.history))
        _decades(ax)
        ax.set_xlabel("step")
        ax.set_ylabel("objective")
        ax.set_title(f"fit of {', '.join(fit.free)}: {fit.report.status}", fontsize=9, y=1.0)
        _save(fig, png)
        return
    fig, axes = _figure(2, 3, figsize=(16, 7.2), squeeze=False)
    fig.subplots_adjust(left=1.3 / 16)  # room for the joints' names
    ax = axes[0, 0]
    ax.semilogy(np.asarray(fit.report.history))
    ax.set_xlabel("step")
    ax.set_ylabel("objective")
    ax.set_title(f"fit of {', '.join(fit.free)}: {fit.report.status}", fontsize=9, y=1.0)
    measured = np.asarray(fit.frames, dtype=float)
    for ax, what, unit in ((axes[0, 1], "base_force", "N"), (axes[0, 2], "base_moment", "N·m")):
        for i, (axis, colour) in enumerate(zip("xyz", ("tab:red", "tab:green", "tab:blue"), strict=True)):
            for v, style, when in (("consistent", ":", "before"), ("fitted", "-", "after")):
                values = np.asarray(getattr(result.dynamics[v], what))[:, i]
                ax.plot(result.t, values, style, color=colour, label=f"{axis} {when}")
        ax.fill_between(result.t, 0, 1, where=measured > 0, transform=ax.get_xaxis_transform(), color="0.92", lw=0)
        ax.set_xlabel("time (s); shaded: loads measured")
        ax.set_ylabel(f"{what.replace('_', ' ')} ({unit})")
        ax.legend(fontsize=7, ncol=3)
    drivers = result.model.topology.drivers
    joints = [d.name for d in drivers if d.kind == "angle"]
    base = [d.name for d in drivers if d.kind == "position"]
    change = fit.changes["driver_rms_change"]["per_driver"]
    for ax, key, label in (
        (axes[1, 0], "driver_rms_change", "RMS change of angle (deg)"),
        (axes[1, 1], "driver_acceleration_rms_change", "RMS change of angular acceleration (deg/s²)"),
        (axes[1, 2], "moment_rms_change", "RMS change of joint moment (N·m)"),
    ):
        values = fit.changes[key]["per_driver"]
        ax.barh(np.arange(len(joints)), [values[n] for n in joints], color="0.4")
        ax.set_yticks(np.arange(len(joints)), joints if ax is axes[1, 0] else [], fontsize=5)
        ax.set_xlabel(label)
    axes[1, 0].set_title("the base's position: " + " / ".join(f"{change[n]:.1f}" for n in base) + " mm", fontsize=8)
    _save(fig, png)


def preload_plotting(after: Callable[[], object] | None = None) -> threading.Thread:
    """Import matplotlib's figure and Agg modules in a background thread, so that the import
    (a third of a second) overlaps the analysis, whose compiled programs run outside the GIL,
    instead of delaying the plots; first call `after` there (e.g. wait a moment for the programs
    to load: the import's Python code would otherwise hold the GIL they need). Importing them
    again later waits for this import."""

    def load():
        if after is not None:
            after()
        import matplotlib.backends.backend_agg  # noqa: F401
        import matplotlib.figure  # noqa: F401

    thread = threading.Thread(target=load, name="gaitjax-matplotlib", daemon=True)
    thread.start()
    return thread


def _figure(rows: int = 1, cols: int = 1, *, figsize, **kwargs):
    """A `matplotlib.figure.Figure` and its axes, outside pyplot (no GUI backend, no global
    state), with fixed margins instead of a tight layout (which costs a draw per figure) and
    at most five ticks per axis."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    axes = fig.subplots(rows, cols, **kwargs)
    for ax in np.ravel(axes):
        ax.locator_params(nbins=4)  # a few ticks a panel: readable, and most of a figure's drawing
    w, h = figsize
    fig.subplots_adjust(left=0.75 / w, right=1 - 0.2 / w, bottom=0.55 / h, top=1 - 0.35 / h, wspace=0.3, hspace=0.35)
    return fig, axes


def _decades(ax) -> None:
    """A log y axis labelled at a few decades only, without minor ticks (the default labels
    every decade of a range that spans twenty, and draws the minor ticks between them)."""
    from matplotlib.ticker import LogLocator, NullLocator

    ax.yaxis.set_major_locator(LogLocator(numticks=6))
    ax.yaxis.set_minor_locator(NullLocator())


def _save(fig, png: str) -> None:
    """Write `fig` as a PNG at 90 dpi, zlib level 1: plots of a few colours compress almost as
    well at the fastest level, in half the encoding time of the default (6)."""
    fig.savefig(png, dpi=90, pil_kwargs={"compress_level": 1})


def _plot_moments(result: Result, png: str, truth) -> None:
    """The paper's Figs 10–13: hip, knee, ankle and support moments, consistent vs not."""
    sides = result.sides
    fig, axes = _figure(len(sides), 4, figsize=(15, 3.4 * len(sides)), sharex=True, squeeze=False)
    for row, s in zip(axes, sides, strict=True):
        m = {v: result.joint_moments(v, s) for v in VARIANTS}
        for ax, joint in zip(row, ("hip", "knee", "ankle", "support"), strict=True):
            for v in VARIANTS:
                ax.plot(result.t, m[v][joint], _STYLES[v], label=_LABELS[v])
            band = _band(result, s, joint)
            if band is not None:
                label = f"90 % band ({result.uncertainty.method})"
                ax.fill_between(result.t, *band, color="C0", alpha=0.25, lw=0, label=label)
            if truth is not None and s == sides[0] and joint in truth:
                ax.plot(result.t, truth[joint], "k", lw=0.8, label="true")
            key = result.joints[s].get(joint, ("support",))[0]
            ax.set_title(f"{joint} ({s})" + (": extensors +" if joint == "support" else f": {key}"), fontsize=9, y=1.0)
            ax.set_ylabel("N·m")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8)
    _save(fig, png)


def _plot_residuals(result: Result, png: str) -> None:
    fig, axes = _figure(1, 2, figsize=(11, 3.6), sharex=True)
    for v in VARIANTS:
        d = result.dynamics[v]
        axes[0].plot(result.t, np.linalg.norm(np.asarray(d.base_force), axis=1), _STYLES[v], label=_LABELS[v])
        axes[1].plot(result.t, np.linalg.norm(np.asarray(d.base_moment), axis=1), _STYLES[v], label=_LABELS[v])
    axes[0].set_ylabel("|base residual force| (N)")
    axes[1].set_ylabel("|base residual moment| (N·m)")
    for ax in axes:
        ax.set_xlabel("time (s)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"markers and plates low-passed at {result.cutoff:.2f} Hz ({result.cutoff_method})", fontsize=9)
    _save(fig, png)


def _plot_cutoff(result: Result, png: str) -> None:
    """`cutoff.png`: the curve the cut-off was chosen on (`Result.cutoff_choice`), the choice marked."""
    choice = result.cutoff_choice()
    fig, ax = _figure(1, 1, figsize=(6.5, 3.6))
    method = choice["method"]
    if method == "auto":
        ax.plot(choice["fc_grid_hz"], choice["whiteness"], "k")
        ax.set_ylabel(f"residual's Σ ρ_k², k = 1…{result.residual.lags} (mean)")
    elif method == "dynamic":
        curve = choice["curve"]
        ax.plot(curve["cutoff_hz"], curve["on_plate_base_force_rms_n"], "k.-")
        ax.set_ylabel("on-plate base residual force, RMS (N)")
    elif method == "residual":
        a = result.residual
        r = np.asarray(a.residual).reshape(len(a.fc_grid), -1)
        ax.plot(a.fc_grid, 1e3 * np.sqrt(np.mean(r**2, axis=1)), "k", label="residual, RMS over coordinates")
        ax.axvspan(*a.search_range, color="0.9", label="search band")
        ax.set_ylabel("residual (mm)")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "cut-off given", ha="center", va="center", transform=ax.transAxes)
    ax.axvline(result.cutoff, color="C3", lw=1)
    ax.set_xlabel("cut-off (Hz)")
    ax.set_title(f"{method}: {result.cutoff:.2f} Hz", fontsize=9)
    _save(fig, png)


def _plot_constraints(result: Result, png: str) -> None:
    k = result.kinematics
    fig, ax = _figure(figsize=(7, 3.6))
    tiny = 1e-18  # an exactly satisfied Φ is drawn at the floor of the log axis
    ax.semilogy(result.t, np.maximum(np.asarray(k.phi_initial), tiny), label="measured (before projection)")
    ax.semilogy(result.t, np.maximum(np.asarray(k.phi_max), tiny), label="consistent (after projection)")
    _decades(ax)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("max |Φ|")
    ax.legend()
    _save(fig, png)
