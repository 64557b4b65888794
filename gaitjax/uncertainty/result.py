"""`Uncertainty`: a run's joint moments with their spread, frame by frame, and what causes it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..dynamics import support_moment

__all__ = ["Z90", "Uncertainty", "moment_columns"]

#: The standard normal's 95 % quantile: a Gaussian's 90 % band is ``mean ± Z90 · SD``.
Z90 = 1.6448536269514722


def moment_columns(res, drivers, joints: dict) -> dict[str, np.ndarray]:
    """The columns of `moments.csv` of one `InverseDynamics` `res` (every driver, each side's
    ``support_<side>``), and ``<joint>_<side>`` for each of `joints`' moments (`Result.joints`)
    that is not a driver's column (the sagittal leg's hip: its thigh's base residual moment)."""
    out = {d.name: res.column(d.name) for d in drivers}
    for s, keys in joints.items():
        out[f"support_{s}"] = support_moment(res, {key: sign for key, sign in keys.values()})
        for j, (key, _) in keys.items():
            if key not in out:
                out[f"{j}_{s}"] = res.column(key)
    return out


@dataclass(frozen=True, eq=False)
class Uncertainty:
    """The spread of every moment column of a run (`moment_columns`).

    **Fields:**
    - `method`: ``"montecarlo"`` or ``"linear"``.
    - `t` `(T,)`; `names`: the columns; `nominal` `(T, C)`: the run's own moments.
    - `sd`, `q05`, `q95` `(T, C)`: the SD and the 5 % and 95 % quantiles (Monte Carlo: of the
      samples; linear: ``nominal ∓ Z90 · sd``).
    - `contributions`: source (`SOURCES`) → `(C,)` RMS over frames of the SD that source alone
      causes (N·m, N).
    - `samples`: `(N, T, C)` the Monte Carlo samples (``None`` for the linear estimate).
    - `noise`: the noise model as applied (`NoiseModel.as_dict`); `stats`: samples, seconds,
      programs compiled while propagating (0: every sample ran through the run's programs).
    """

    method: str
    t: np.ndarray
    names: tuple[str, ...]
    nominal: np.ndarray
    sd: np.ndarray
    q05: np.ndarray
    q95: np.ndarray
    contributions: dict
    samples: np.ndarray | None = None
    noise: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def column(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(sd, q05, q95)`` of column `name`, each `(T,)`."""
        k = self.names.index(name)
        return self.sd[:, k], self.q05[:, k], self.q95[:, k]

    def dominant(self) -> dict[str, str]:
        """Column → the source whose contribution is largest (empty without contributions)."""
        keys = list(self.contributions)
        if not keys:
            return {}
        c = np.stack([self.contributions[s] for s in keys])
        return {n: keys[int(np.argmax(c[:, k]))] for k, n in enumerate(self.names)}

    def summary(self) -> dict:
        """For `summary.json`: method, noise model, each column's RMS SD and each source's share."""
        rms = np.sqrt(np.mean(self.sd**2, axis=0))
        return {
            "method": self.method,
            "noise_model": dict(self.noise),
            "sd_rms": dict(zip(self.names, rms.tolist(), strict=True)),
            "contributions_sd_rms": {
                s: dict(zip(self.names, c.tolist(), strict=True)) for s, c in self.contributions.items()
            },
            "dominant_source": self.dominant(),
            "stats": dict(self.stats),
        }
