"""A run's moments with their uncertainty, by the method asked for."""

from __future__ import annotations

from dataclasses import replace

from .linear import linearized
from .montecarlo import SAMPLES, monte_carlo
from .noise import NoiseModel

__all__ = ["METHODS", "moment_uncertainty"]

#: ``off``; ``linear``: first order by autodiff (`linearized`); ``montecarlo`` (`monte_carlo`).
METHODS = ("off", "linear", "montecarlo")


def moment_uncertainty(
    result, method: str = "linear", *, samples: int = SAMPLES, noise: NoiseModel | None = None, seed: int = 0
):
    """`result` (`gaitjax.pipeline.analyze_trial`, `analyze_sagittal`) with its moments'
    `Uncertainty` in `Result.uncertainty` (``method="off"``: `result` as it is); `samples`: the
    Monte Carlo's N; `noise`: the `NoiseModel` (default: its defaults)."""
    if method not in METHODS:
        raise ValueError(f"uncertainty method {method!r}: choose one of {', '.join(METHODS)}")
    if method == "off":
        return result
    if method == "linear":
        return replace(result, uncertainty=linearized(result, noise, seed=seed))
    if samples < 2:
        raise ValueError(f"the Monte Carlo needs at least 2 samples, got {samples}; pass --samples 100, say")
    return replace(result, uncertainty=monte_carlo(result, noise, samples=samples, seed=seed))
