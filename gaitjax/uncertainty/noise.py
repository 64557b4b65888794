"""The noise model: each source of a joint moment's uncertainty, with a default a user can change
(docs/method.md §17)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..signal import ResidualAnalysis

__all__ = ["CUTOFF_SD", "HIP_CENTRE_SD", "MARKER_SD", "NOISE_OPTIONS", "NoiseModel", "SOURCES", "noise_model"]

#: The sources, in the order contributions are reported.
SOURCES = ("markers", "hip_centre", "segments", "cop", "cutoff")

#: The cut-off's relative SD (of its logarithm) by default: cut-offs within about ±20 % of the
#: one chosen are as defensible (the whiteness and residual-analysis choices on the walking
#: example are 11 % apart; the running trial's coordinates, each on its own, choose with a
#: spread of 0.22–0.28).
CUTOFF_SD = 0.2

#: Marker noise (m, SD of each coordinate) where the run has no residual analysis to estimate it.
MARKER_SD = 1e-3

#: Hip-centre error (m, SD per axis) of each estimator. Harrington et al. (2007): standard errors
#: of 5–6 mm per axis against MRI; Bell et al. (1990): 1–2 cm; SCoRE (Ehrig et al. 2006) from a
#: walking trial: about 12 mm in all (Ravera & Peterson 2021), 7 mm per axis.
HIP_CENTRE_SD = {"harrington": 0.006, "bell": 0.010, "score": 0.007}


@dataclass(frozen=True)
class NoiseModel:
    """What perturbs a trial, each source independent of the others.

    **Fields:**
    - `marker_sd`: white noise on every varying coordinate of every point (m, SD), before the
      filter; ``None``: the residual analysis' noise RMS of the run (`ResidualAnalysis.noise_rms`,
      the median over its coordinates) where it has one, else `MARKER_SD`.
    - `hip_centre_sd`: estimator → SD per axis (m) of a hip centre's offset, the same in every
      frame of a trial (`HIP_CENTRE_SD`); hips of an estimator not listed are not perturbed.
    - `mass_cv`: relative SD of each segment's mass (the total held: the subject was weighed).
    - `com_sd`: SD (m) of each component of each segment's centre of mass.
    - `cop_sd`: SD (m) of the centre of pressure's offset along each floor axis, the same in
      every frame of a trial (a plate's calibration).
    - `cutoff_sd`: relative SD of the markers' cut-off (of its logarithm), the same for the
      whole trial: each sample low-passes the trial again at its own cut-off, and the ground
      reaction with it where the run filtered both at one (`Result.refilter`).
    """

    marker_sd: float | None = None
    hip_centre_sd: dict = field(default_factory=lambda: dict(HIP_CENTRE_SD))
    mass_cv: float = 0.05
    com_sd: float = 0.01
    cop_sd: float = 0.003
    cutoff_sd: float = CUTOFF_SD

    def only(self, source: str) -> NoiseModel:
        """This model with every source but `source` (of `SOURCES`) switched off."""
        if source not in SOURCES:
            raise ValueError(f"no source {source!r}: choose one of {', '.join(SOURCES)}")
        off = {
            "markers": dict(marker_sd=0.0),
            "hip_centre": dict(hip_centre_sd={}),
            "segments": dict(mass_cv=0.0, com_sd=0.0),
            "cop": dict(cop_sd=0.0),
            "cutoff": dict(cutoff_sd=0.0),
        }
        kept = {k: v for s, o in off.items() if s != source for k, v in o.items()}
        return replace(self, **kept)

    def marker_noise(self, residual) -> float:
        """The marker SD (m) this model applies to a run whose cut-off analysis is `residual`."""
        if self.marker_sd is not None:
            return float(self.marker_sd)
        if isinstance(residual, ResidualAnalysis):
            return float(np.median(np.asarray(residual.noise_rms)))
        return MARKER_SD

    def as_dict(self, residual=None) -> dict:
        """For `summary.json`: every source's value as applied."""
        return {
            "marker_sd_m": self.marker_noise(residual),
            "marker_sd_from": "given"
            if self.marker_sd is not None
            else ("residual analysis" if isinstance(residual, ResidualAnalysis) else "default"),
            "hip_centre_sd_m": dict(self.hip_centre_sd),
            "mass_cv": self.mass_cv,
            "com_sd_m": self.com_sd,
            "cop_sd_m": self.cop_sd,
            "cutoff_sd": self.cutoff_sd,
        }


#: A user's settings of the sources (`noise_model`'s arguments; ``gaitjax analyze`` flags with
#: ``-`` for ``_`` and without the unit, manifest keys as they stand) → what each sets.
NOISE_OPTIONS = {
    "marker_sd_mm": "marker noise, mm (SD of each coordinate; default: the residual analysis' estimate)",
    "hip_centre_sd_mm": "hip-centre error, mm (SD per axis, for every estimator; default: each estimator's, "
    + ", ".join(f"{k} {1000 * v:g}" for k, v in HIP_CENTRE_SD.items())
    + ")",
    "mass_cv": f"segment masses' relative SD (the total held; default {NoiseModel.mass_cv:g})",
    "com_sd_mm": f"segments' centres of mass, mm (SD per axis; default {1000 * NoiseModel.com_sd:g})",
    "cop_sd_mm": f"centre-of-pressure offset, mm (SD per floor axis; default {1000 * NoiseModel.cop_sd:g})",
    "cutoff_sd": f"the markers' cut-off, relative SD (of its log; default {CUTOFF_SD:g})",
}


def noise_model(**given: float | None) -> NoiseModel:
    """`NoiseModel()` with the sources a user set (`NOISE_OPTIONS`: lengths in mm; ``None`` or
    absent: the default). Raises `ValueError` naming an unknown option or a value that is
    negative or not finite."""
    values = {}
    for name, value in given.items():
        if name not in NOISE_OPTIONS:
            raise ValueError(f"no noise option {name!r}: choose from {', '.join(NOISE_OPTIONS)}")
        if value is not None:
            if isinstance(value, bool) or not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number ≥ 0, got {value!r}")
            values[name] = float(value)
    fields = {}
    if "marker_sd_mm" in values:
        fields["marker_sd"] = values["marker_sd_mm"] / 1000
    if "hip_centre_sd_mm" in values:
        fields["hip_centre_sd"] = dict.fromkeys(HIP_CENTRE_SD, values["hip_centre_sd_mm"] / 1000)
    if "mass_cv" in values:
        fields["mass_cv"] = values["mass_cv"]
    if "com_sd_mm" in values:
        fields["com_sd"] = values["com_sd_mm"] / 1000
    if "cop_sd_mm" in values:
        fields["cop_sd"] = values["cop_sd_mm"] / 1000
    if "cutoff_sd" in values:
        fields["cutoff_sd"] = values["cutoff_sd"]
    return NoiseModel(**fields)
