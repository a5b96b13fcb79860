"""Is an input's header stamp plausible against the receiver's own clock? One check for every
node (docs/operations.md, "Time"): a message outside the window is rejected and counted by
reason, and a rejected message never moves the reference the next ones are judged by, so one
stamp from the future cannot make the good messages after it look old. Pure: no rclpy.

Two references:

- ``clock``: the receiver's clock runs on the stamps' time base (the same ROS clock: the
  simulated /clock in simulation, the system clock on the real robot). A stamp s is accepted at
  the receiver's time t when t - window_s <= s <= t + window_s. Stateless.
- ``tracked``: the receiver's clock is not the stamps' (a node on the wall clock reading
  simulated stamps). The reference is the last accepted stamp s_a, received at t_a: s is
  accepted when s_a - window_s <= s <= s_a + rate_max (t - t_a) + window_s (stamps advance no
  faster than rate_max times the receiver's clock). After `reanchor_after` consecutive
  rejections that advance and are consistent among themselves by the same rule (the stamp
  clock really jumped or ran faster: a simulator restarted, a long gap), with nothing accepted for
  `reanchor_quiet_s` of the receiver's clock, the last of them is accepted and becomes the
  reference (counted ``stamp_reanchored``); a lone bad stamp between good ones never does, nor
  a stranger's consistent stream between the good messages of a stream that goes on. The first
  `reanchor_after` - 1 messages are rejected (``stamp_no_reference``) for the same reason: a
  lone first message cannot set the reference.
"""

from __future__ import annotations

import math
from collections import Counter

from builtin_interfaces.msg import Time

REFERENCES = ("clock", "tracked")

#: every reason StampWindow counts
REASONS = (
    "stamp_not_finite",
    "stamp_from_future",
    "stamp_too_old",
    "stamp_no_reference",
    "stamp_reanchored",
    "stamp_unchecked_no_clock",
)

#: MAVLink's time_boot_ms is a uint32 of milliseconds
TIME_BOOT_MS_MAX = 0xFFFFFFFF


def stamp_s(stamp) -> float:
    """builtin_interfaces/Time (sec, nanosec) -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def time_msg(t_s: float) -> Time:
    """Seconds -> builtin_interfaces/Time, rounded to the nanosecond (stamp_s's inverse)."""
    ns = round(t_s * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class StampWindow:
    """Judges header stamps [s] against the receiver's time now_s [s] (see the module doc).

    window_s: half-width of the window [s] (a few control periods in lockstep simulation, a
    fraction of a second on the wall clock). reference: "clock" or "tracked"."""

    def __init__(
        self,
        window_s: float,
        reference: str = "clock",
        *,
        rate_max: float = 1.0,
        reanchor_after: int = 5,
        reanchor_quiet_s: float = 1.0,
    ) -> None:
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"stamp window_s = {window_s}: must be a positive number of seconds")
        if reference not in REFERENCES:
            raise ValueError(f"stamp reference {reference!r}: expected one of {list(REFERENCES)}")
        if not (math.isfinite(rate_max) and rate_max > 0.0):
            raise ValueError(f"stamp rate_max = {rate_max}: must be positive")
        if reanchor_after < 2:
            raise ValueError(f"stamp reanchor_after = {reanchor_after}: must be >= 2")
        if not (math.isfinite(reanchor_quiet_s) and reanchor_quiet_s >= 0.0):
            raise ValueError(f"stamp reanchor_quiet_s = {reanchor_quiet_s}: must be >= 0 s")
        self.window_s = float(window_s)
        self.reference = reference
        self.rate_max = float(rate_max)
        self.reanchor_after = int(reanchor_after)
        self.reanchor_quiet_s = float(reanchor_quiet_s)
        self.counts: Counter[str] = Counter()
        self.accepted = 0
        self.last_rejection = ""
        self._anchor: tuple[float, float] | None = None  # (stamp, receiver time) last accepted
        self._rejected: list[tuple[float, float]] = []  # consecutive rejections since then
        self._reported = 0

    def like(self) -> StampWindow:
        """A new window with the same settings, for another input stream."""
        return StampWindow(
            self.window_s,
            self.reference,
            rate_max=self.rate_max,
            reanchor_after=self.reanchor_after,
            reanchor_quiet_s=self.reanchor_quiet_s,
        )

    @property
    def rejected(self) -> int:
        """Messages rejected so far (every reason but the counted-only ones)."""
        return sum(
            v
            for k, v in self.counts.items()
            if k not in ("stamp_reanchored", "stamp_unchecked_no_clock")
        )

    def check(self, stamp_s: float, now_s: float) -> str:
        """ "" when stamp_s is accepted at now_s, else the reason (also counted)."""
        if not math.isfinite(stamp_s):
            return self._reject("stamp_not_finite", f"stamp {stamp_s} is not finite")
        if self.reference == "clock":
            return self._check_clock(stamp_s, now_s)
        return self._check_tracked(stamp_s, now_s)

    def _check_clock(self, s: float, now: float) -> str:
        if now <= 0.0:
            # use_sim_time before the first /clock: nothing to compare with
            self.counts["stamp_unchecked_no_clock"] += 1
            self.accepted += 1
            return ""
        if s > now + self.window_s:
            return self._reject(
                "stamp_from_future",
                f"stamp {s:.6f} s is {s - now:.6f} s ahead of this node's clock "
                f"({now:.6f} s; window {self.window_s} s)",
            )
        if s < now - self.window_s:
            return self._reject(
                "stamp_too_old",
                f"stamp {s:.6f} s is {now - s:.6f} s behind this node's clock "
                f"({now:.6f} s; window {self.window_s} s)",
            )
        self.accepted += 1
        return ""

    def _follows(self, prev: tuple[float, float], s: float, now: float) -> str:
        s_a, t_a = prev
        if s > s_a + self.rate_max * max(now - t_a, 0.0) + self.window_s:
            return "stamp_from_future"
        if s < s_a - self.window_s:
            return "stamp_too_old"
        return ""

    def _check_tracked(self, s: float, now: float) -> str:
        why = "stamp_no_reference" if self._anchor is None else self._follows(self._anchor, s, now)
        if not why:
            self._anchor = (s, now)
            self._rejected.clear()
            self.accepted += 1
            return ""
        self._rejected.append((s, now))
        del self._rejected[: -self.reanchor_after]
        run = self._rejected
        # the stream judged by the reference must have gone quiet: a stranger's consistent
        # copies between its messages (5 or more at a high rate) must not take it over
        quiet = self._anchor is None or now - self._anchor[1] >= self.reanchor_quiet_s
        # ... and the run must advance: a stranger repeating its last copy through a stall of
        # the graph is no time base, a restarted clock's stamps advance
        pairs = list(zip(run, run[1:], strict=False))
        if (
            quiet
            and len(run) == self.reanchor_after
            and all(b[0] > a[0] and not self._follows(a, b[0], b[1]) for a, b in pairs)
        ):
            if self._anchor is not None:
                self.counts["stamp_reanchored"] += 1
            self._anchor = (s, now)
            self._rejected = []
            self.accepted += 1
            return ""
        if why == "stamp_no_reference":
            return self._reject(why, f"stamp {s:.6f} s: no reference yet (the first messages)")
        s_a, _ = self._anchor
        return self._reject(
            why,
            f"stamp {s:.6f} s is {s - s_a:+.6f} s from the last accepted one ({s_a:.6f} s; "
            f"window {self.window_s} s)",
        )

    def _reject(self, reason: str, text: str) -> str:
        self.counts[reason] += 1
        self.last_rejection = f"{reason}: {text}"
        return reason

    def new_rejections(self) -> int:
        """Rejections since the last call, the start-up's stamp_no_reference excepted (a node
        reports WARN in /diagnostics for a period with any)."""
        n = self.rejected - self.counts["stamp_no_reference"]
        new, self._reported = n - self._reported, n
        return new

    def diagnostics(self) -> dict[str, str]:
        """Key/values for a node's /diagnostics status (count_<reason>, last rejection)."""
        kv = {f"count_{k}": str(v) for k, v in sorted(self.counts.items())}
        kv["stamp_window_s"] = f"{self.window_s:g}"
        kv["stamp_reference"] = self.reference
        if self.last_rejection:
            kv["stamp_last_rejection"] = self.last_rejection
        return kv


def newest_accepted(window: StampWindow, stamps_s: list[float], now_s: float) -> int | None:
    """Judge every stamp [s] of a reader's queue in order at now_s [s] (each rejection counted
    by `window`); the index of the last one accepted, None when none is. What a keep-last-1
    reader would have used, without a stranger's message taking its place
    (docs/operations.md, "Senders")."""
    chosen = None
    for k, s in enumerate(stamps_s):
        if not window.check(s, now_s):
            chosen = k
    return chosen


def time_boot_ms(t_s: float) -> int:
    """Seconds -> MAVLink time_boot_ms (uint32 ms). Raises ValueError instead of wrapping: a
    negative, non-finite or >= 2^32 ms value would reach the autopilot as another time."""
    if not math.isfinite(t_s):
        raise ValueError(f"time {t_s} s is not finite: no time_boot_ms")
    ms = int(round(t_s * 1000.0))
    if not 0 <= ms <= TIME_BOOT_MS_MAX:
        raise ValueError(
            f"time {t_s:.3f} s is outside MAVLink's time_boot_ms range [0, {TIME_BOOT_MS_MAX}] ms"
        )
    return ms
