"""The noise model: each source of a joint moment's uncertainty, with a default a user can change
(docs/method.md §17)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..signal import ResidualAnalysis

__all__ = ["HIP_CENTRE_SD", "MARKER_SD", "NoiseModel", "SOURCES"]

#: The sources, in the order contributions are reported.
SOURCES = ("markers", "hip_centre", "segments", "cop")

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
    """

    marker_sd: float | None = None
    hip_centre_sd: dict = field(default_factory=lambda: dict(HIP_CENTRE_SD))
    mass_cv: float = 0.05
    com_sd: float = 0.01
    cop_sd: float = 0.003

    def only(self, source: str) -> NoiseModel:
        """This model with every source but `source` (of `SOURCES`) switched off."""
        if source not in SOURCES:
            raise ValueError(f"no source {source!r}: choose one of {', '.join(SOURCES)}")
        off = {
            "markers": dict(marker_sd=0.0),
            "hip_centre": dict(hip_centre_sd={}),
            "segments": dict(mass_cv=0.0, com_sd=0.0),
            "cop": dict(cop_sd=0.0),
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
        }
