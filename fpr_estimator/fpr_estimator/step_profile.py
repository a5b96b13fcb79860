"""Where the estimator's step time goes in a running graph (issue 32): a per-section timer on
one FprKalmanFilter, switched on by the environment variable FPR_ESTIMATOR_PROFILE (a JSON file
path, written at the node's exit). Pure Python, no rclpy.

Each measurement's step (the node's update + the prediction and estimate it publishes) gets, in
thread CPU time [us]: the input checks, every prediction sub-step (and inside it the forward
dynamics and the force-shaped noise's G G^T), the correction, the estimate; the Python garbage
collections that ran inside it (generation, us) and the thread's minor page faults and context
switches (getrusage). The wrappers cost ~1 us a section warm, far more with cold caches (a
flight's step measured ~100 us longer with them): compare profiled flights with each other.
"""

from __future__ import annotations

import gc
import json
import os
import resource
import time
from pathlib import Path

import numpy as np

#: the environment variable that names the output file ("" or unset: no profile)
ENV = "FPR_ESTIMATOR_PROFILE"

#: filter methods timed, by section name (instance attributes shadow the class's methods)
SECTIONS = {
    "checked": "_checked",
    "step": "_step",
    "accel": "_accel",
    "ggt": "_with_force_shaped_noise",
    "correct": "_correct",
    "estimate": "estimate",
}


class StepProfile:
    """Per-section thread CPU time of each measured step of the filters it is attached to."""

    def __init__(self, path: str):
        self.path = Path(path)
        self.rows: list[dict] = []
        self._cur: dict | None = None
        self._gc_t0 = 0.0
        gc.callbacks.append(self._on_gc)

    def attach(self, kf) -> None:
        """Time kf's sections (call again for a new filter)."""
        for name, attr in SECTIONS.items():
            setattr(kf, attr, self._timed(name, getattr(kf, attr)))

    def _timed(self, name: str, fn):
        def wrapper(*args, **kwargs):
            cur = self._cur
            if cur is None:
                return fn(*args, **kwargs)
            c0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                cur[name] = cur.get(name, 0.0) + (time.thread_time() - c0) * 1e6
                cur[f"n_{name}"] = cur.get(f"n_{name}", 0) + 1

        return wrapper

    def _on_gc(self, phase: str, info: dict) -> None:
        if self._cur is None:
            return
        if phase == "start":
            self._gc_t0 = time.thread_time()
        else:
            self._cur.setdefault("gc", []).append(
                (info["generation"], (time.thread_time() - self._gc_t0) * 1e6)
            )

    def begin(self) -> None:
        """A measured step starts."""
        ru = resource.getrusage(resource.RUSAGE_THREAD)
        self._ru = (ru.ru_minflt, ru.ru_nvcsw, ru.ru_nivcsw)
        self._cur = {}

    def end(self, wall_s: float, cpu_s: float) -> None:
        """The step ended, with the node's own wall and CPU time for it [s]."""
        cur, self._cur = self._cur, None
        if cur is None:
            return
        ru = resource.getrusage(resource.RUSAGE_THREAD)
        cur["minflt"] = ru.ru_minflt - self._ru[0]
        cur["nvcsw"] = ru.ru_nvcsw - self._ru[1]
        cur["nivcsw"] = ru.ru_nivcsw - self._ru[2]
        cur["wall"] = wall_s * 1e6
        cur["cpu"] = cpu_s * 1e6
        self.rows.append(cur)

    def summary(self) -> dict:
        """Median and p99 of each section [us], counts, and the GC and fault totals."""
        rows = self.rows
        out: dict = {"steps": len(rows), "pid": os.getpid()}
        if not rows:
            return out
        keys = ["cpu", "wall", *SECTIONS]
        for k in keys:
            x = np.array([r.get(k, 0.0) for r in rows])
            out[k] = {
                "median_us": float(np.median(x)),
                "p99_us": float(np.percentile(x, 99)),
                "mean_us": float(x.mean()),
            }
        for k in SECTIONS:
            out[f"calls_per_step_{k}"] = float(np.mean([r.get(f"n_{k}", 0) for r in rows]))
        gcs = [g for r in rows for g in r.get("gc", [])]
        out["gc_in_steps"] = {
            str(gen): {
                "count": sum(1 for g, _ in gcs if g == gen),
                "us_total": float(sum(us for g, us in gcs if g == gen)),
            }
            for gen in (0, 1, 2)
        }
        cpu = np.array([r["cpu"] for r in rows])
        tail = cpu >= np.percentile(cpu, 99)
        with_gc = np.array(["gc" in r for r in rows])
        out["steps_with_gc"] = int(with_gc.sum())
        out["tail_steps_with_gc"] = int((with_gc & tail).sum())
        out["tail_steps"] = int(tail.sum())
        for k in ("minflt", "nvcsw", "nivcsw"):
            x = np.array([r[k] for r in rows])
            out[f"{k}_total"] = int(x.sum())
            out[f"{k}_tail_mean"] = float(x[tail].mean())
        return out

    def write(self) -> None:
        """The summary and every step's row to the file."""
        gc.callbacks.remove(self._on_gc)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps({"summary": self.summary(), "rows": self.rows}))


def from_environment() -> StepProfile | None:
    """The profile the environment asks for (FPR_ESTIMATOR_PROFILE), or None."""
    path = os.environ.get(ENV, "")
    return StepProfile(path) if path else None
