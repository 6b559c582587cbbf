"""Timing helpers shared by the benchmarks.

Every timing is reported with a reference measured in the same run, so that
``ratio`` (value / reference) is comparable across machines and loads.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def best_time_s(func: Callable[[], object], repeat: int = 5, min_time_s: float = 0.2) -> float:
    """Best wall time of one call, in seconds, over ``repeat`` rounds.

    Each round calls ``func`` enough times to last ``min_time_s`` and keeps
    the mean; the best round is the least disturbed by other load.
    """
    func()  # warm up (imports, JIT compilation, caches)
    best = float("inf")
    for _ in range(repeat):
        n, start = 0, time.perf_counter()
        while True:
            func()
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time_s:
                break
        best = min(best, elapsed / n)
    return best


def calibration_s() -> float:
    """Time of a fixed numpy workload (sorting 1e6 float64): the machine's speed."""
    data = np.random.default_rng(0).random(1_000_000)
    return best_time_s(lambda: np.sort(data))


def result(
    name: str, value_s: float, reference_name: str, reference_s: float, unit="s", **extra
) -> dict:
    """One entry of ``results.json``."""
    return {
        "name": name,
        "value": value_s,
        "unit": unit,
        "reference": reference_name,
        "reference_value": reference_s,
        "ratio": value_s / reference_s,
        **extra,
    }
