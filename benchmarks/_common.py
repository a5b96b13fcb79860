"""Small helpers shared by the benchmark scripts: timing statistics and result files."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def time_calls(fn: Callable[[], object], n: int, warmup: int = 200) -> np.ndarray:
    """Wall time of `n` calls of fn [us], one sample per call."""
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        fn()
        out[k] = clock() - t0
    return out / 1000.0


def stats_us(samples_us: np.ndarray) -> dict[str, float]:
    return {
        "median_us": float(np.median(samples_us)),
        "p99_us": float(np.percentile(samples_us, 99)),
        "mean_us": float(np.mean(samples_us)),
        "n": int(samples_us.size),
    }


def machine() -> dict[str, object]:
    return {
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_results(name: str, data: dict, markdown: str) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(data, indent=2) + "\n")
    (RESULTS / f"{name}.md").write_text(markdown)
    print(markdown)
