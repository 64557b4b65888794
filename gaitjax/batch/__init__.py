"""Cohorts: a manifest of subjects and trials, run in one process or on a Dask cluster.

```python
from gaitjax import batch
cohort = batch.run("study.toml", "out/")                       # here, one trial after the other
cohort = batch.run("study.toml", "out/", client=batch.local_client(2))   # 2 worker processes
cohort.rows                                                     # summary.csv, one dict per trial
```
"""

from .manifest import Manifest, ManifestError, TrialSpec, load_manifest
from .run import Cohort, analyze_spec, analyze_subject, analyze_task, input_digest, local_client, run

__all__ = [
    "Cohort",
    "Manifest",
    "ManifestError",
    "TrialSpec",
    "analyze_spec",
    "analyze_subject",
    "analyze_task",
    "input_digest",
    "load_manifest",
    "local_client",
    "run",
]
