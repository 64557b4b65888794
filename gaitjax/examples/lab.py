"""Loaders for the bundled lab walking trials (data/opensim_subject01 and data/c3d).

Each returns markers and per-foot ground reactions at the marker frames, in the file's own lab
axes (OpenSim trial: y up; C3D trials: z up; `to_lab` converts).
"""

from __future__ import annotations

from contextlib import ExitStack
from dataclasses import dataclass
from importlib import resources

from ..io import FootReactions, GroundReactions, MarkerTrial, foot_reactions, read_c3d, read_grf_mot, read_trc

__all__ = ["C3D_TRIALS", "LabTrial", "WalkingExample", "c3d_walking", "opensim_walking", "walking_example"]

C3D_TRIALS = ("gait-raw", "BMC_Gait")
OPENSIM_MASS = 72.6  # kg, subject01 of the OpenSim Gait2354 example
OPENSIM_HEIGHT = 1.80  # m: the static trial's head-top marker stands at 1.815 m, less the marker


@dataclass(frozen=True, eq=False)
class LabTrial:
    """A walking trial: `markers`, `reactions` per foot at the marker frames, body `mass` (kg)
    when the data set states it."""

    markers: MarkerTrial
    reactions: FootReactions
    mass: float | None = None


def _load(folder: str, loader, *names):
    with ExitStack() as stack:
        paths = [
            stack.enter_context(resources.as_file(resources.files("gaitjax.examples") / "data" / folder / n))
            for n in names
        ]
        return loader(*paths)


def opensim_walking() -> LabTrial:
    """OpenSim subject01 walk1: 41 markers at 60 Hz with both feet's reactions (600 Hz file)."""

    def load(trc, mot, xml):
        markers = read_trc(trc)
        return LabTrial(markers, foot_reactions(markers, list(read_grf_mot(mot, xml).values())), OPENSIM_MASS)

    return _load("opensim_subject01", load, "subject01_walk1.trc", "subject01_walk1_grf.mot", "subject01_walk1_grf.xml")


def c3d_walking(name: str = "gait-raw") -> LabTrial:
    """One of the bundled C3D trials (`C3D_TRIALS`), plates assigned to the feet by marker."""
    if name not in C3D_TRIALS:
        raise ValueError(f"unknown C3D trial {name!r}; bundled: {', '.join(C3D_TRIALS)}.")

    def load(path):
        trial = read_c3d(path)
        return LabTrial(trial.markers, foot_reactions(trial.markers, [p.reactions for p in trial.plates]))

    return _load("c3d", load, f"{name}.c3d")


@dataclass(frozen=True, eq=False)
class WalkingExample:
    """The inputs of `gaitjax analyze --example walking`: the movement trial's `markers`, the
    per-foot reactions of its `.mot` as `plates` (at 600 Hz), the `static` trial, the subject's
    `mass` (kg) and `height` (m), and the bundled `marker_map`'s name."""

    markers: MarkerTrial
    plates: list[GroundReactions]
    static: MarkerTrial
    mass: float
    height: float
    marker_map: str = "opensim-gait2354"

    def analyze(self, **options):
        """This trial through `gaitjax.pipeline.analyze_trial` as ``gaitjax analyze --example
        walking`` runs it; `options` are `analyze_trial`'s other keywords (``hip_centre``, …)."""
        from ..landmarks import load_marker_map
        from ..pipeline import analyze_trial

        return analyze_trial(
            self.markers,
            self.plates,
            marker_map=load_marker_map(self.marker_map),
            static=self.static,
            mass=self.mass,
            height=self.height,
            **options,
        )


def walking_example() -> WalkingExample:
    """OpenSim subject01: walk1 (41 markers, 60 Hz), its ground reactions and its static trial."""

    def load(trc, mot, xml, static):
        plates = list(read_grf_mot(mot, xml).values())
        return WalkingExample(read_trc(trc), plates, read_trc(static), OPENSIM_MASS, OPENSIM_HEIGHT)

    return _load(
        "opensim_subject01",
        load,
        "subject01_walk1.trc",
        "subject01_walk1_grf.mot",
        "subject01_walk1_grf.xml",
        "subject01_static.trc",
    )
