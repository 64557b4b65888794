"""Signal conditioning: zero-phase filtering, residual analysis, gap filling, resampling."""

from .filter import (
    FilterError,
    butterworth_lowpass,
    butterworth_lowpass_jax,
    butterworth_sos,
    design_cutoff,
    lowpass_residuals,
    min_samples,
    residual_rms,
)
from .gaps import Gap, GapError, fill_gaps
from .resample import ResampleError, resample
from .residual import SEARCH_RANGES, ResidualAnalysis, residual_analysis, same_cutoff
from .whiteness import WhitenessAnalysis, whiteness_cutoff

__all__ = [
    "SEARCH_RANGES",
    "FilterError",
    "Gap",
    "GapError",
    "ResampleError",
    "ResidualAnalysis",
    "WhitenessAnalysis",
    "butterworth_lowpass",
    "butterworth_lowpass_jax",
    "butterworth_sos",
    "design_cutoff",
    "fill_gaps",
    "lowpass_residuals",
    "min_samples",
    "resample",
    "residual_rms",
    "residual_analysis",
    "same_cutoff",
    "whiteness_cutoff",
]
