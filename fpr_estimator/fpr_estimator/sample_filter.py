"""Checks on the stream of MOCAP configurations before they reach the filter: stamps going
backwards or repeating, NaN, non-unit quaternions, jumps. Each rejection or flag is counted by
reason, for /diagnostics. Pure core: no rclpy."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from fpr_estimator.bodies import FLAG_JUMP
from fpr_model import quaternion as quat

#: every reason :class:`SampleGate` (and the nodes) count
REASONS = (
    "nan",
    "non_unit_quaternion",
    "out_of_order",
    "duplicate",
    "jump",
    "body_missing",
    "unsolvable",
)


@dataclass
class GateResult:
    accepted: bool
    flags: int
    reason: str = ""


class SampleGate:
    """Stateful check of configurations q (n_q + 1) with stamps [s].

    Rejected: NaN/Inf ("nan"), quaternion norm off by more than `quat_norm_tol`
    ("non_unit_quaternion"), stamp equal to the last accepted one ("duplicate") or older
    ("out_of_order"). Kept but flagged FLAG_JUMP ("jump"): a platform displacement larger than
    jump_m + max_speed_m_s dt, or a rotation / joint change larger than
    jump_rad + max_rate_rad_s dt, from the last accepted sample."""

    def __init__(
        self,
        *,
        quat_norm_tol: float = 0.01,
        jump_m: float = 0.05,
        max_speed_m_s: float = 10.0,
        jump_rad: float = math.radians(10.0),
        max_rate_rad_s: float = 20.0,
    ):
        self.quat_norm_tol = quat_norm_tol
        self.jump_m = jump_m
        self.max_speed_m_s = max_speed_m_s
        self.jump_rad = jump_rad
        self.max_rate_rad_s = max_rate_rad_s
        self.counts: Counter[str] = Counter()
        self.accepted = 0
        self.last_stamp_s: float | None = None
        self.last_q: np.ndarray | None = None

    def _reject(self, reason: str) -> GateResult:
        self.counts[reason] += 1
        return GateResult(False, 0, reason)

    def check(self, stamp_s: float, q: np.ndarray) -> GateResult:
        q = np.asarray(q, dtype=float)
        if not math.isfinite(stamp_s) or not np.all(np.isfinite(q)):
            return self._reject("nan")
        if abs(float(np.linalg.norm(q[3:7])) - 1.0) > self.quat_norm_tol:
            return self._reject("non_unit_quaternion")
        flags = 0
        reason = ""
        if self.last_stamp_s is not None:
            if stamp_s == self.last_stamp_s:
                return self._reject("duplicate")
            if stamp_s < self.last_stamp_s:
                return self._reject("out_of_order")
            dt = stamp_s - self.last_stamp_s
            lq = self.last_q
            dp = float(np.linalg.norm(q[0:3] - lq[0:3]))
            dth = float(
                np.linalg.norm(quat.log_map(quat.hamilton(q[3:7], quat.conjugate(lq[3:7]))))
            )
            dj = float(np.max(np.abs(q[7:] - lq[7:]))) if q.size > 7 else 0.0
            if (
                dp > self.jump_m + self.max_speed_m_s * dt
                or max(dth, dj) > self.jump_rad + self.max_rate_rad_s * dt
            ):
                flags |= FLAG_JUMP
                reason = "jump"
                self.counts["jump"] += 1
        self.last_stamp_s = stamp_s
        self.last_q = q.copy()
        self.accepted += 1
        return GateResult(True, flags, reason)
