"""MOCAP ingestion core: one frame of per-body poses of a MOCAP exposure -> checked configuration
q with covariance and flags, plus the statistics /diagnostics reports. The sources that make
those frames (pose topics, frame topic, Qualisys QTM) are fpr_estimator.mocap_sources. Pure
core: no rclpy."""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from fpr_estimator.bodies import BodyPose, ConfigurationSolver
from fpr_estimator.sample_filter import SampleGate


@dataclass
class MocapOutput:
    """One measured configuration: stamp [s] (exposure time), q (n_q + 1), covariance (n_q x
    n_q), Configuration flags."""

    stamp_s: float
    q: np.ndarray
    covariance: np.ndarray
    flags: int


class MocapCore:
    """Frames of body poses -> checked configurations, with counters by reason and rate /
    latency statistics."""

    #: an arrival this far from its stamp [s] is on another clock (the simulator's stamps while
    #: this node runs on the wall clock, as in the flight graph): no latency, counted instead
    MAX_LATENCY_S = 3600.0

    def __init__(self, solver: ConfigurationSolver, gate: SampleGate | None = None):
        self.solver = solver
        self.gate = gate or SampleGate()
        self.q_last = solver.model.nominal_configuration()
        self.counts: Counter[str] = Counter()
        self.published = 0
        self._stamps: deque[float] = deque(maxlen=400)
        self._latency: deque[float] = deque(maxlen=400)
        self.last_message = ""

    def process(
        self,
        stamp_s: float,
        poses: dict[str, BodyPose],
        arrival_s: float | None = None,
        rejected_bodies: dict[str, str] | None = None,
    ) -> MocapOutput | None:
        """One MOCAP frame (already validated poses; `rejected_bodies` maps a body to why it was
        dropped, for the counters). None when no configuration could be made."""
        for reason in (rejected_bodies or {}).values():
            self.counts[reason] += 1
        res = self.solver.solve(poses, self.q_last)
        if res.missing:
            self.counts["body_missing"] += 1
        if res.q is None:
            self.counts["unsolvable"] += 1
            self.last_message = res.message
            return None
        g = self.gate.check(stamp_s, res.q)
        if not g.accepted:
            self.counts[g.reason] += 1
            return None
        if g.reason:
            self.counts[g.reason] += 1
        self.q_last = res.q
        self.published += 1
        self._stamps.append(stamp_s)
        if arrival_s is not None:
            if abs(arrival_s - stamp_s) <= self.MAX_LATENCY_S:
                self._latency.append(arrival_s - stamp_s)
            else:
                self.counts["stamp_on_other_clock"] += 1
        return MocapOutput(stamp_s, res.q, res.covariance, res.flags | g.flags)

    def rate_hz(self) -> float:
        if len(self._stamps) < 2 or self._stamps[-1] <= self._stamps[0]:
            return 0.0
        return (len(self._stamps) - 1) / (self._stamps[-1] - self._stamps[0])

    def latency_s(self) -> tuple[float, float]:
        """Median and max latency (arrival - stamp) over the recent frames [s]."""
        if not self._latency:
            return math.nan, math.nan
        a = np.array(self._latency)
        return float(np.median(a)), float(np.max(a))
