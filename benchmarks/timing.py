"""Timing helpers shared by the benchmarks: repeated wall-clock timings, peak memory, and
JAX's own split of a first call into tracing, lowering and XLA compilation."""

from __future__ import annotations

import resource
import time
from collections import defaultdict
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Stats:
    """Wall-clock seconds of `repeats` calls: median, min, max."""

    median: float
    min: float
    max: float
    repeats: int

    @staticmethod
    def of(seconds) -> Stats:
        """The statistics of measured `seconds`."""
        return Stats(float(np.median(seconds)), float(np.min(seconds)), float(np.max(seconds)), len(seconds))

    def per(self, n: int) -> Stats:
        """The same statistics divided by `n` (e.g. per frame)."""
        return Stats(self.median / n, self.min / n, self.max / n, self.repeats)

    def asdict(self) -> dict:
        return asdict(self)


def block(x):
    """Wait for JAX results (a no-op on anything else)."""
    import jax

    return jax.block_until_ready(x)


def timed(fn):
    """``(result, seconds)`` of one call of `fn`, waiting for JAX results."""
    start = time.perf_counter()
    out = block(fn())
    return out, time.perf_counter() - start


def repeat(fn, repeats: int) -> Stats:
    """`Stats` of `repeats` calls of `fn` (waits for JAX results)."""
    times = [timed(fn)[1] for _ in range(repeats)]
    return Stats(float(np.median(times)), float(np.min(times)), float(np.max(times)), repeats)


def peak_rss_mb() -> float:
    """This process's peak resident set size so far (MB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class CompileEvents:
    """Seconds JAX spends tracing, lowering and compiling, summed since the last `reset`
    (from `jax.monitoring`'s duration events)."""

    NAMES = {
        "/jax/core/compile/jaxpr_trace_duration": "trace",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
        "/jax/core/compile/backend_compile_duration": "xla_compile",
    }

    def __init__(self):
        import jax

        self.seconds: dict[str, float] = defaultdict(float)
        jax.monitoring.register_event_duration_secs_listener(self._record)

    def _record(self, event: str, duration: float, **_) -> None:
        if event in self.NAMES:
            self.seconds[self.NAMES[event]] += duration

    def reset(self) -> None:
        self.seconds.clear()

    def snapshot(self) -> dict[str, float]:
        return {name: round(self.seconds.get(name, 0.0), 3) for name in self.NAMES.values()}
