"""The pipeline end to end, as the paper runs it (Silva & Ambrósio 2002, §5):

```python
result = analyze_trial(markers, plates, marker_map=m, static=s, mass=72.6, height=1.80)  # lab trial
result = analyze_sagittal(points, t, forces, force_t, segments=SEGMENTS)                # planar leg
```

Both run these stages, one module each (`analyze_sagittal` starts from points: its step 1
filters them, and it has no step 2):

1. **Condition** (`condition`). Trim to the frames from the first to the last in which every
   marker the marker map needs is seen; fill the gaps between by spline (refuse longer ones);
   low-pass the markers by a zero-phase Butterworth filter at one cut-off: by default the one
   whose residual is closest to white noise (Challis 1999), or Winter's residual analysis, or
   the least on-plate base residual force (``dynamic``), or given.
2. **Points** (`analyze.lab_points`). The anatomical points from the markers by the
   marker map (`gaitjax.landmarks`), turned into the model's axes (y up, facing +x).
3. **Ground reaction** (`ground`). Filtered at the *same* cut-off by default: van den Bogert &
   de Koning (1996) showed that filtering the two sides of the Newton–Euler equations
   differently makes artefacts in the joint moments at impact. The plate's force and its
   moment about the lab origin are filtered (they are linear in the plate's outputs; a centre
   of pressure is not, and is undefined in swing), at the plate's own rate, then resampled to
   the marker frames and assigned to the foot standing on each plate.
4. **Subject model** (`subject`). The model's description (`MODELS`) builds the topology, the
   calibration data and the inertia scaled to the subject.
5. **Consistent kinematics and inverse dynamics** (`variants`). Calibrate the model
   (trial-average lengths) and project every frame onto ``Φ(q, t) = 0`` (drivers: cubic
   splines of the measured angles). Velocities and accelerations: the cubic-spline derivatives
   of the filtered measured coordinates, projected mass-orthogonally onto ``Φᴿ_q q̇ = 0`` and
   ``Φᴿ_q q̈ = γᴿ`` of the rigid-body and joint rows (`gaitjax.dynamics.mass_orthogonal_kinematics`).
   They stay linear in the filtered data and so pair with the equally filtered ground reaction;
   the paper's ``Φ_q q̇ = ν``, ``Φ_q q̈ = γ`` from the drivers' splines (the ``consistent``
   variant) differentiate angles of the filtered points, a nonlinear filter that the force did
   not go through (measured in `tests/test_pipeline_isb.py` and notebook 02). Then
   ``Φ_qᵀ λ = g − M q̈ − …`` with gravity and the ground load on each foot, for every variant
   of `VARIANTS`.
6. **Checks** (`checks`, `plausibility`) and the **result** (`result.Result`): joint moments,
   reactions, residuals, the frames any solve flagged, plain numbers on the run's quality, and
   a lab trial's physical plausibility (docs/method.md §16: markers at the origin or jumping
   are made gaps in step 1; the rest flags the result, `Result.status`).

`gaitjax.fitting.fit_subject` then optionally fits segment masses and centres of mass to the
base residuals. Core math stays in `gaitjax.kinematics`, `gaitjax.dynamics` and
`gaitjax.fitting`; this package only orders the calls. Whole-body moments are the drivers'
generalized forces: positive tends to increase the coordinate. Files and plots are written by
`gaitjax.report.write_outputs`.

Moment convention of `Result.joint_moments` for the sagittal leg: the data's (Winter's, the
ISB set's) — the moment of the proximal segment on the distal one about the joint,
counter-clockwise (+z of the lab, seen from the right) positive. Hip: the thigh's base residual
moment about the hip (the thigh is the base). Winter's support moment: extensors positive,
``−hip + knee − ankle`` in that convention.
"""

from .analyze import analyze_sagittal, analyze_trial, facing_axis
from .result import VARIANTS, Result
from .subject import MODELS, default_model

__all__ = ["MODELS", "Result", "VARIANTS", "analyze_sagittal", "analyze_trial", "default_model", "facing_axis"]
