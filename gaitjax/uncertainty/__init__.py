"""Every joint moment with its uncertainty (docs/method.md §17).

```python
result = moment_uncertainty(result, "linear")                     # Result.uncertainty
u = linearized(result)                                           # first order, by autodiff
u = monte_carlo(result, NoiseModel(cop_sd=0.005), samples=100)   # through the run's programs
noise = noise_model(marker_sd_mm=1.5, cutoff_sd=0.3)            # the CLI's and manifest's units
sd, q05, q95 = u.column("knee_r_flexion")
u.dominant()                                                     # column → the largest source
```
"""

from .estimate import METHODS, moment_uncertainty
from .linear import MARKER_DIRECTIONS, linearized
from .montecarlo import cutoff_levels, draw, monte_carlo, propagate, refiltered
from .noise import CUTOFF_SD, HIP_CENTRE_SD, MARKER_SD, NOISE_OPTIONS, SOURCES, NoiseModel, noise_model
from .result import Z90, Uncertainty, moment_columns

__all__ = [
    "CUTOFF_SD",
    "HIP_CENTRE_SD",
    "MARKER_DIRECTIONS",
    "MARKER_SD",
    "METHODS",
    "NOISE_OPTIONS",
    "NoiseModel",
    "SOURCES",
    "Uncertainty",
    "Z90",
    "cutoff_levels",
    "draw",
    "linearized",
    "moment_columns",
    "moment_uncertainty",
    "monte_carlo",
    "noise_model",
    "propagate",
    "refiltered",
]
