"""Subject-specific model parameters by gradient descent through the whole pipeline (issue 7).

```python
from gaitjax import fitting
trials = [fitting.make_trial(model.topology, points, t, loads)]
problem = fitting.fit_problem(model, trials, inertia=inertia, free=("lengths", "angles", "mass"))
report = fitting.fit(problem, steps=200)            # any optax optimizer: optimizer=...
model, inertia = problem.apply(report.params)
```
"""

from .fit import FitReport, default_optimizer, fit
from .objective import TERMS, FitProblem, Trial, Weights, fit_problem, make_trial
from .parameters import KINDS, Bounds, Parameters
from .projection import frame_kinematics, project, project_unrolled

__all__ = [
    "KINDS",
    "TERMS",
    "Bounds",
    "FitProblem",
    "FitReport",
    "Parameters",
    "Trial",
    "Weights",
    "default_optimizer",
    "fit",
    "fit_problem",
    "frame_kinematics",
    "make_trial",
    "project",
    "project_unrolled",
]
