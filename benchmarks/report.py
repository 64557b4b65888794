"""``results.md`` from ``results.json``: the tables of `python -m benchmarks`."""

from __future__ import annotations

from pathlib import Path


def _us(stats: dict, n: int) -> str:
    """``median (min–max)`` µs per frame."""
    return f"{stats['median'] / n * 1e6:,.1f} ({stats['min'] / n * 1e6:,.1f}–{stats['max'] / n * 1e6:,.1f})"


def run_line(r: dict) -> str:
    if r.get("status") != "ok":
        return r.get("status", "?")
    n = r["frames"]
    return (
        f"consistency {_us(r['consistency']['run'], n)} µs/frame, compile {r['consistency']['compile_s']:.1f} s; "
        f"mass-orthogonal {_us(r['mass_orthogonal']['run'], n)} µs/frame; "
        f"ID {_us(r['dynamics']['run'], n)} µs/frame, compile {r['dynamics']['compile_s']:.1f} s; "
        f"peak {r['peak_rss_mb']:.0f} MB"
    )


def startup_line(s: dict) -> str:
    if s.get("status") != "ok":
        return s.get("status", "?")
    return (
        f"first run {s['first_run_s']:.1f} s; later runs {s['second_run']['median']:.2f} s "
        f"({s['second_run']['min']:.2f}–{s['second_run']['max']:.2f}); in one process "
        f"{s['in_process']['median']:.2f} s; peak {s['peak_rss_mb']:,.0f} MB"
    )


def frame_profile_lines(fp: dict, runs: list[dict]) -> list[str]:
    """The "Inside a consistency frame" section: the pieces, and the frame they add up to."""
    lines = ["", "## Inside a consistency frame", ""]
    if fp.get("status") != "ok":
        return lines + [f"{fp['status']}."]
    us, n = fp["us_per_frame"], fp["mean_iterations"]
    factor, sub = us["factorization: gradients + block inverses"], us["forward substitution (one right-hand side)"]
    counts = {
        "factorization: gradients + block inverses": n + 1,
        "forward substitution (one right-hand side)": n + 2,
        "Φ": 2,
    }
    total = sum(v * counts.get(k, 1) for k, v in us.items() if k != "Φ and its nonzero gradients (local_jacobian)")
    measured = [r["consistency"]["run"]["median"] / r["frames"] * 1e6 for r in runs if r["flags"] == "default"]
    histogram = ", ".join(f"{k}: {v}" for k, v in fp["iterations"].items())
    lines += [
        f"Each piece of `solve_frame` compiled on its own and run as the program runs it (vmapped, chunks of "
        f"{fp['chunk']} frames; {fp['frames']:,} frames of the synthetic trial, default flags). The trial's "
        f"frames took {n:.2f} Newton iterations on average ({histogram} "
        "frames); a frame factors ``Φ_q`` once per iteration and once more at the solution (the "
        "check that stops the loop, and the factorization ``q̇`` and ``q̈`` use), and runs one "
        "substitution per iteration and two more:",
        "",
        "| piece | µs/frame | times per frame | µs/frame in all |",
        "|---|---:|---:|---:|",
    ]
    for k, v in us.items():
        if k == "Φ and its nonzero gradients (local_jacobian)":
            lines.append(f"| {k} (part of the factorization) | {v:.1f} | | |")
        else:
            c = counts.get(k, 1)
            lines.append(f"| {k} | {v:.1f} | {c:.2f} | {v * c:.0f} |")
    lines += [
        f"| **sum** | | | **{total:.0f}** |",
        "",
        f"The sum (each piece on one thread) against the whole program's "
        f"{', '.join(f'{m:.0f}' for m in measured)} µs/frame (table above, on every core): "
        f"the factorizations are {factor * (n + 1) / total:.0%} of it, the substitutions "
        f"{sub * (n + 2) / total:.0%}.",
    ]
    return lines


HISTORY = "## History"


def headline(res: dict) -> str:
    """One line of the run's main figures, for the history: a user's first and later run, the
    33-body stages per frame at 1,000 frames, the cohort's rate on two workers."""
    parts = [res["date"]]
    st = res.get("startup", {})
    if st.get("status") == "ok":
        parts.append(f"walking run first {st['first_run_s']:.1f} s, later {st['second_run']['median']:.2f} s")
    run = next(
        (r for r in res["runs"] if r.get("status") == "ok" and r["flags"] == "default" and r["frames"] == 1000), None
    )
    if run:
        us = [run[k]["run"]["median"] / 1000 * 1e6 for k in ("consistency", "mass_orthogonal", "dynamics")]
        parts.append("per frame {:.0f} / {:.0f} / {:.0f} µs".format(*us))
    co = res.get("cohort", {})
    if co.get("status") == "ok":
        per = co["trials_per_minute"]
        peer = f" (OpenSim two at a time {per['opensim_two_at_a_time']:.0f})" if "opensim_two_at_a_time" in per else ""
        parts.append(f"cohort {per['batch_2_workers']:.0f} trials/min on 2 workers{peer}")
    return "- " + "; ".join(parts)


def history(previous: str, res: dict) -> list[str]:
    """The history section of a new `results.md`: this run's `headline` above the lines of the
    `previous` file's history (newest first), so that a rerun never loses the record."""
    old = previous.split(HISTORY, 1)[1].strip().splitlines() if HISTORY in previous else []
    old = [line for line in old if line.startswith("- ")]
    note = "Each run's main figures, newest first (machines and loads differ: see each run's own file in git):"
    return ["", HISTORY, "", note, "", headline(res), *old]


def markdown(res: dict, previous: str = "") -> str:
    """`results.md`: machine, the timing table, ratios, targets, the profile, OpenSim, the
    bundled trial, and the history kept from the `previous` file."""
    m = res["machine"]
    la = lambda x: " ".join(f"{v:.1f}" for v in x)  # noqa: E731
    lines = [
        "# gaitjax benchmark results",
        "",
        f"Generated by `python -m benchmarks{' --quick' if res['quick'] else ''}` on {res['date']}; "
        f"whole run {res['wall_s']:.0f} s.",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, {m['memory_mb']} MB; Python {m['python']}, jax {m['jax']} "
        f"(jaxlib {m['jaxlib']}), numpy {m['numpy']}, pin {m['pin']}, opensim {m['opensim']}. "
        f"`OPENBLAS_NUM_THREADS=1`. Load average (1, 5, 15 min) at start {la(res['load_average_start'])}, "
        f"at end {la(res['load_average_end'])}: the machine is shared, so read medians and the min–max spread.",
        "",
        "Model: the 33-body, 44-DOF humanoid of `gaitjax.testing.models` (26 revolute + 6 universal joints, "
        "free base; 138 natural coordinates), synthetic gait-like motion at 100 Hz with 5 mm noise. "
        "Consistency = Newton–Raphson projection + velocities + accelerations (`consistent_kinematics`); "
        "ID = `inverse_dynamics` (multipliers, driver moments, every reaction, base residual; tree path). "
        "Times are µs per frame, median (min–max) of whole-trial calls after compilation, a call's chunks on "
        "every core (`gaitjax.programs.threads`). Compile = first "
        "call − median steady call. Peak = the process's peak RSS (each row is its own process).",
        "",
        "| frames | XLA flags | consistency µs/frame | compile s | mass-orthogonal q̇, q̈ µs/frame | compile s "
        "| ID µs/frame | compile s | NumPy µs/frame† | NumPy ÷ gaitjax | Pinocchio RNEA µs/frame | gaitjax ID ÷ RNEA "
        "| peak RSS MB |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in res["runs"]:
        if r.get("status") != "ok":
            lines.append(f"| {r['frames']} | {r['flags']} | {r['status']} |||||||||||")
            continue
        n, c, d, p = r["frames"], r["consistency"], r["dynamics"], r["pinocchio"]
        npy = r.get("numpy")
        np_cell = f"{npy['per_frame']['median'] * 1e6:,.0f} (mean {npy['mean_per_frame_s'] * 1e6:,.0f})" if npy else "–"
        ratio = f"{npy['extrapolated_trial_s'] / c['run']['median']:.1f}×" if npy else "–"
        lines.append(
            f"| {n:,} | {r['flags']} | {_us(c['run'], n)} | {c['compile_s']:.1f} | "
            f"{_us(r['mass_orthogonal']['run'], n)} | {r['mass_orthogonal']['compile_s']:.1f} | {_us(d['run'], n)} | "
            f"{d['compile_s']:.1f} | {np_cell} | {ratio} | {_us(p['run'], n)} | "
            f"{d['run']['median'] / p['run']['median']:.1f}× | {r['peak_rss_mb']:,.0f} |"
        )
    ok = [r for r in res["runs"] if r.get("status") == "ok"]
    if ok:
        npy = next((r["numpy"] for r in ok if "numpy" in r), None)
        lines += (
            [
                "",
                f"† NumPy: `benchmarks/numpy_kinematics.py`, the same algorithm a frame at a time, timed on "
                f"{npy['frames_timed'] if npy else 0} evenly spaced frames of each trial and extrapolated per frame "
                "(median and mean per frame; the ratio uses the mean × frames against gaitjax's median trial time). "
                "It agrees with gaitjax (max|Δ| ÷ max|gaitjax| per frame) to "
                + ", ".join(
                    f"{k} {max(r['numpy']['max_rel_diff'][k] for r in ok if 'numpy' in r):.0e}"
                    for k in ("q", "qd", "qdd")
                )
                + " (q̈: its γ is a central second difference, inexact where it straddles a spline knot). "
                "Pinocchio: `pin.rnea` in a Python loop over the frames of the exact motion, external wrench on the "
                "hand prepared beforehand; it returns driver moments and the base wrench, not the intersegmental "
                "reactions gaitjax also reports. gaitjax's driver moments on the same exact motion agree with it to "
                f"{max(r['pinocchio']['max_rel_diff_driver_moments'] for r in ok):.1e} (relative, max over frames).",
                "",
            ]
            if npy
            else [""]
        )
    lines += ["## Targets", "", "| target | XLA flags | value | met? |", "|---|---|---:|---|"]
    names = {
        "speedup_vs_numpy_1000": ("≥ 10× faster than NumPy per frame, 1,000 frames", "{:.1f}×"),
        "compile_s": ("compile of the three stages ≤ 5 s cold", "{:.1f} s"),
        "peak_mb_10000": ("10,000 frames within 2 GB peak RSS", "{:,.0f} MB"),
        "first_run_s": ("walking example, first run after install ≤ 20 s", "{:.1f} s"),
        "second_run_s": ("walking example, later runs (new process) ≤ 3 s", "{:.2f} s"),
    }
    for n in (1000, 10000):
        names |= {
            f"consistency_us_{n}": (f"consistency ≤ 100 µs/frame, {n:,} frames", "{:.0f} µs"),
            f"mass_orthogonal_us_{n}": (f"mass-orthogonal ≤ 100 µs/frame, {n:,} frames", "{:.0f} µs"),
            f"dynamics_us_{n}": (f"inverse dynamics ≤ 20 µs/frame, {n:,} frames", "{:.0f} µs"),
        }
    for label, row in res["targets"].items():
        for key, value in row.items():
            text, fmt = names[key]
            lines.append(f"| {text} | {label} | {fmt.format(value['value'])} | {'met' if value['met'] else 'MISSED'} |")
    st = res["startup"]
    lines += ["", "## What a user waits for", ""]
    if st.get("status") == "ok":
        stages = ", ".join(f"{k} {v:.2f}" for k, v in st["stages_s_last_in_process"].items())
        lines += [
            "`gaitjax analyze --example walking` (151 frames, the four kinematic variants, every table and plot), "
            "wall clock of the whole process:",
            "",
            "| run | seconds |",
            "|---|---:|",
            f"| first, new process, empty program cache (as after installing) | {st['first_run_s']:.1f} |",
            f"| later, new process, programs loaded from the cache (median of {st['second_run']['repeats']}) | "
            f"{st['second_run']['median']:.2f} ({st['second_run']['min']:.2f}–{st['second_run']['max']:.2f}) |",
            f"| repeated inside one process (the same-run baseline; median of {st['in_process']['repeats']}) | "
            f"{st['in_process']['median']:.2f} ({st['in_process']['min']:.2f}–{st['in_process']['max']:.2f}) |",
            "",
            f"A later run costs {st['second_run']['median'] / st['in_process']['median']:.1f}× the in-process "
            f"repeat: Python and JAX imports and loading the programs. Stages of the last in-process run "
            f"(s): {stages}. Peak RSS of these processes: {st['peak_rss_mb']:,.0f} MB.",
        ]
    else:
        lines.append(f"{st['status']}.")
    lines += [
        "",
        "## Where the time goes",
        "",
        "First-call time split by JAX's monitoring events (trace → lower to StableHLO → XLA compile), "
        "and the size of the optimized XLA program of one chunk of frames (characters of HLO text; XLA's flop "
        "estimate per frame). Every trial length runs the same chunk program.",
        "",
        "| frames | XLA flags | stage | trace s | lower s | XLA compile s | steady run s | HLO chars | kFLOP/frame |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in ok:
        for stage in ("consistency", "mass_orthogonal", "dynamics"):
            s = r[stage]
            lines.append(
                f"| {r['frames']:,} | {r['flags']} | {stage} | {s['split_s']['trace']:.2f} | "
                f"{s['split_s']['lower']:.2f} | {s['split_s']['xla_compile']:.2f} | "
                f"{s['run']['median']:.3f} | {s['program']['hlo_chars']:,} | "
                f"{s['program']['flops_per_frame'] / 1e3:.0f} |"
            )
    lines += frame_profile_lines(res.get("frame_profile", {"status": "not run"}), ok)
    co = res.get("cohort", {"status": "not run"})
    lines += ["", "## A cohort", ""]
    if co.get("status") == "ok":
        per = co["trials_per_minute"]
        peer = per.get("opensim_two_at_a_time")
        hows = [
            ("one `gaitjax analyze` process per trial (every table and plot)", "sequential_processes"),
            ("`gaitjax batch`, one process", "batch"),
            ("`gaitjax batch --workers 1`", "batch_1_worker"),
            ("`gaitjax batch --workers 2`", "batch_2_workers"),
            ("`gaitjax batch --workers 2 --plots`", "batch_2_workers_plots"),
        ]
        if peer:
            hows += [
                ("OpenSim IK + ID, a process per trial, one at a time", "opensim_processes"),
                ("OpenSim IK + ID, a process per trial, two at a time", "opensim_two_at_a_time"),
            ]
        lines += [
            f"{co['trials']} copies of the walking trial (151 frames, each with its own noise; {co['ok']} analysed "
            "by batch), every table written (and the plots where the row says so), program cache warm; "
            "the peer in the same run:",
            "",
            "| how | wall s | trials per minute | ÷ OpenSim two at a time |",
            "|---|---:|---:|---:|",
            *(
                f"| {how} | {co[key + '_s']:.1f} | {per[key]:.0f} | " + (f"{per[key] / peer:.2f}× |" if peer else "– |")
                for how, key in hows
                if key + "_s" in co
            ),
            "",
            f"Inside a worker a trial takes {co['in_worker_s']['median']:.2f} s (median; reading, analysis, "
            f"tables), {co['in_worker_plots_s']['median']:.2f} s with its plots; the rest of a batch's wall time is "
            "starting the cluster (a server process imports JAX and gaitjax once; the workers are forked from it), "
            "each worker loading the programs, and the cohort's own tables and plots. The cost per trial as the "
            "cohort grows (`--workers 2`, the first n trials):",
            "",
            "| trials | wall s | s per trial | trials per minute | s per trial inside a worker |",
            "|---:|---:|---:|---:|---:|",
            *(
                f"| {n} | {g['wall_s']:.1f} | {g['per_trial_s']:.2f} | {60 / g['per_trial_s']:.0f} | "
                f"{g['in_worker_s']['median']:.2f} |"
                for n, g in co["growing_2_workers"].items()
            ),
        ]
    else:
        lines.append(f"{co['status']}.")
    o = res["opensim"]
    lines += ["", "## OpenSim", ""]
    if o.get("status") == "ok":
        lines.append(
            f"OpenSim {o['version']}, model `{Path(o['model']).name}`, bundled subject01 walk "
            f"({o['frames']} frames): InverseKinematicsTool {o['ik_s']:.2f} s "
            f"({o['ik_s'] / o['frames'] * 1e3:.1f} ms/frame), InverseDynamicsTool {o['id_s']:.2f} s "
            f"({o['id_s'] / o['frames'] * 1e3:.1f} ms/frame); "
            f"peak RSS {o['peak_rss_mb']:,.0f} MB."
        )
    else:
        lines.append(f"OpenSim {o.get('version', '')}: {o['status']}.")
    b = res["bundled_trial"]
    lines += ["", "## Bundled trial through the whole-body pipeline", ""]
    if b.get("status") == "ok":
        stages = ", ".join(f"{k} {v:.2f} s" for k, v in b["stages_s"].items())
        lines.append(
            f"`gaitjax.pipeline.analyze_trial` on the OpenSim subject01 walk ({b['frames']} frames, "
            f"height {b['height_m_assumed']} m assumed): {b['total_s']:.1f} s including compilation "
            f"({stages}); peak RSS {b['peak_rss_mb']:,.0f} MB."
        )
    else:
        lines.append(f"{b['status']}.")
    lines += history(previous, res)
    return "\n".join(lines) + "\n"
