"""The notebooks (`notebooks/*.ipynb`) executed top to bottom in a fresh kernel, as a user runs
them, with matplotlib's Agg backend and a temporary working directory.

Each notebook ends with assertions on its own numbers against independent truth — the walking
trial's documented checks (constraints after projection, the adult plantarflexor peak, joint
centres against the static calibration), and for the ISB running data the exact moments and
the 20-seed comparison of the variants its text states, and for parameter fitting the gradient
checks, the synthetic mass recovery and the walking trial's residuals before and after — so a
change to gaitjax that makes a notebook's text wrong fails here, not only one that makes it
crash.

Needs `nbclient`, `nbformat` and `ipykernel` (the `test` extra).
"""

import os
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

pytestmark = pytest.mark.slow

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
TIMEOUT_S = 900  # per cell; the walking trial's one pipeline call compiles for 60–130 s on 2 cores


def test_there_are_notebooks():
    assert {
        "01_walking_trial.ipynb",
        "02_consistency_experiment.ipynb",
        "03_parameter_fitting.ipynb",
        "04_cohort.ipynb",
    } <= {p.name for p in NOTEBOOKS}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name}: strip the outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")  # no display; the kernel inherits this environment
    # XLA's CPU fusion emitters double the compile time of gaitjax's unrolled tree programs
    # (README, How it works); the results do not depend on it. Keep any flags CI sets itself.
    if "XLA_FLAGS" not in os.environ:
        monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    start = time.perf_counter()
    client.execute()  # raises CellExecutionError, with the cell and its traceback, on any error
    print(f"{path.name}: {time.perf_counter() - start:.1f} s")
    assert list(tmp_path.iterdir()) == [], "a notebook wrote files into its working directory"
