"""The relay's clock offset to the computer that stamps its commands, from the stamps alone.

Each command gives  received_s - stamp_s = offset + delay  (delay >= 0: the way over the network
and through the executors). The smallest value over a sliding window is the estimate: it is the
offset plus the smallest delay (0.1-3 ms on a LAN or Wi-Fi), so it errs on the high side by that
much, never low by more than the clocks' drift over the window. No extra messages, no ROS: the
node feeds it and publishes DroneStatus.clock_offset_s.
"""

from __future__ import annotations

import math
from collections import deque


class ClockOffsetEstimator:
    """Offset = min(received_s - stamp_s) over the samples of the last `window_s` [s]."""

    def __init__(self, window_s: float = 5.0, max_samples: int = 4000) -> None:
        if not window_s > 0.0 or max_samples < 1:
            raise ValueError("clock offset: window_s must be > 0 and max_samples >= 1")
        self.window_s = window_s
        self._samples: deque[tuple[float, float]] = deque(maxlen=max_samples)

    def add(self, stamp_s: float, received_s: float) -> None:
        """One command: its header stamp and this computer's clock when it arrived [s, same
        epoch]. A zero or non-finite stamp (an unstamped command) is no sample."""
        if math.isfinite(stamp_s) and math.isfinite(received_s) and stamp_s > 0.0:
            self._samples.append((received_s, received_s - stamp_s))

    def offset_s(self, now_s: float) -> float:
        """The estimate at `now_s` (this computer's clock) [s]; NaN without a sample in the
        window."""
        while self._samples and now_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        if not self._samples:
            return math.nan
        return min(d for _, d in self._samples)


def arm_refusal(offset_s: float, max_offset_s: float) -> str | None:
    """Why arming is refused for this clock offset (None: allowed). max_offset_s 0 turns the
    check off (a simulation whose commands carry simulated time)."""
    if max_offset_s <= 0.0:
        return None
    if not math.isfinite(offset_s):
        return (
            "arm refused: clock offset to the central computer unknown (no recent command "
            "stamps); publish commands first"
        )
    if abs(offset_s) > max_offset_s:
        return (
            f"arm refused: clock offset to the central computer {offset_s * 1e3:+.1f} ms, "
            f"beyond max_clock_offset_s = {max_offset_s * 1e3:.1f} ms: synchronise the clocks "
            "(chrony, docs/deploy.md)"
        )
    return None
