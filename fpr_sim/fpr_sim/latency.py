"""End-to-end latency of the MAVLink path (no ROS): wall time from a MOCAP frame's publication
to the first set-point stamped with its time, per drone (sim_node's latency_file)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


class LatencyLog:
    """Wall times [s, monotonic] of the published frames by simulated time [ms] (the last second
    or two) and per drone the latencies [s] of the set-points answering them."""

    def __init__(self, n: int) -> None:
        self.frame_wall: dict[int, float] = {}
        self.answered_ms = [-1] * n
        self.latencies_s: list[list[float]] = [[] for _ in range(n)]

    def frame_published(self, t_s: float, wall_s: float) -> None:
        """A MOCAP frame went out at simulated time t_s [s], wall time wall_s [s]."""
        self.frame_wall[round(t_s * 1000.0)] = wall_s
        if len(self.frame_wall) > 400:  # keep the last second or two
            for key in sorted(self.frame_wall)[:200]:
                del self.frame_wall[key]

    def setpoint(self, k: int, stamp_s: float, wall_s: float) -> None:
        """The first set-point of drone k stamped with a published frame's time answers it."""
        ms = round(stamp_s * 1000.0)
        if ms <= self.answered_ms[k]:
            return
        self.answered_ms[k] = ms
        wall = self.frame_wall.get(ms)
        if wall is not None:
            self.latencies_s[k].append(wall_s - wall)

    def summary(self) -> dict:
        """Per drone: count, median and p99 [ms] of the end-to-end latencies, and the samples."""
        out = {}
        for k, lat in enumerate(self.latencies_s):
            a = np.asarray(lat) * 1e3
            out[f"drone{k + 1}"] = {
                "count": len(lat),
                "median_ms": float(np.median(a)) if len(a) else None,
                "p99_ms": float(np.percentile(a, 99)) if len(a) else None,
                "samples_ms": [round(float(x), 4) for x in a],
            }
        return out

    def write(self, path: str | Path) -> list[str]:
        """Write summary() as JSON to `path`; one report line per drone with samples."""
        summary = self.summary()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(summary))
        return [
            f"{name}: MOCAP -> SET_ATTITUDE_TARGET latency median "
            f"{r['median_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms ({r['count']} frames)"
            for name, r in summary.items()
            if r["count"]
        ]
