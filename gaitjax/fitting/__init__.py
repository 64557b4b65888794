"""Subject-specific model parameters by gradient descent through the whole pipeline.

```python
from gaitjax import fitting
trials = [fitting.make_trial(model.topology, points, t, loads)]
problem = fitting.fit_problem(model, trials, inertia=inertia, free=("lengths", "angles", "mass"))
report = fitting.fit(problem, steps=200)            # any optax optimizer: optimizer=...
report = fitting.fit_least_squares(problem)         # or Levenberg–Marquardt on the residuals
model, inertia = problem.apply(report.params)
fitted, how = fitting.fit_subject(result)           # the dynamics pass of a lab trial
fitted, how = fitting.fit_subject(result, free=("mass", "com"))  # its segment masses and COMs alone
pairs = fitting.fit_trials([walk1, walk2])          # one subject: shared segments, each trial's corrections
```
"""

from .fit import FitReport, default_optimizer, fit
from .least_squares import fit_least_squares, normal_equations
from .objective import (
    FRAME_BUCKET,
    KNOT_SPACING,
    TERMS,
    FitProblem,
    Trial,
    Weights,
    fit_problem,
    make_trial,
    pad_trial,
    weighted_residuals,
)
from .parameters import KINDS, Bounds, Parameters
from .projection import frame_kinematics, project, project_unrolled
from .subject import (
    FIT_KINDS,
    PASS_BOUNDS,
    PASS_STEPS,
    PASS_WEIGHTS,
    SUBJECT_BOUNDS,
    SUBJECT_PRIOR,
    SubjectFit,
    fit_subject,
    fit_trials,
    subject_problem,
)

__all__ = [
    "FIT_KINDS",
    "FRAME_BUCKET",
    "KINDS",
    "KNOT_SPACING",
    "PASS_BOUNDS",
    "PASS_STEPS",
    "PASS_WEIGHTS",
    "SUBJECT_BOUNDS",
    "SUBJECT_PRIOR",
    "TERMS",
    "Bounds",
    "FitProblem",
    "FitReport",
    "Parameters",
    "SubjectFit",
    "Trial",
    "Weights",
    "default_optimizer",
    "fit",
    "fit_least_squares",
    "fit_problem",
    "fit_subject",
    "fit_trials",
    "frame_kinematics",
    "make_trial",
    "normal_equations",
    "pad_trial",
    "project",
    "project_unrolled",
    "subject_problem",
    "weighted_residuals",
]
