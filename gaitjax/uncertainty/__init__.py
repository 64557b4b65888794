"""Every joint moment with its uncertainty (docs/method.md §17).

```python
u = monte_carlo(result, NoiseModel(cop_sd=0.005), samples=100)   # through the run's programs
sd, q05, q95 = u.column("knee_r_flexion")
u.dominant()                                                     # column → the largest source
```
"""

from .montecarlo import draw, monte_carlo, propagate
from .noise import HIP_CENTRE_SD, MARKER_SD, SOURCES, NoiseModel
from .result import Z90, Uncertainty, moment_columns

__all__ = [
    "HIP_CENTRE_SD",
    "MARKER_SD",
    "NoiseModel",
    "SOURCES",
    "Uncertainty",
    "Z90",
    "draw",
    "moment_columns",
    "monte_carlo",
    "propagate",
]
