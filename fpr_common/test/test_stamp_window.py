"""fpr_common.stamp_window: the window on both references, one bad stamp never poisoning the
good ones after it, re-anchoring on a real clock jump only, and time_boot_ms never wrapping."""

import math

import pytest

from fpr_common.stamp_window import StampWindow, newest_accepted, stamp_s, time_boot_ms

PERIOD = 0.005


def test_module_never_imports_rclpy():
    import fpr_common.stamp_window as sw

    assert "rclpy" not in sw.__dict__
    src = open(sw.__file__).read()
    assert "import rclpy" not in src and "from rclpy" not in src


def test_clock_reference_window_both_sides():
    w = StampWindow(0.02, "clock")
    assert w.check(10.0, 10.0) == ""
    assert w.check(10.019, 10.0) == ""
    assert w.check(9.981, 10.0) == ""
    assert w.check(10.021, 10.0) == "stamp_from_future"
    assert w.check(9.979, 10.0) == "stamp_too_old"
    assert w.check(math.nan, 10.0) == "stamp_not_finite"
    assert w.check(math.inf, 10.0) == "stamp_not_finite"
    assert w.accepted == 3 and w.rejected == 4
    assert w.counts["stamp_from_future"] == 1 and w.counts["stamp_too_old"] == 1
    assert "not finite" in w.last_rejection
    assert w.new_rejections() == 4 and w.new_rejections() == 0
    kv = w.diagnostics()
    assert kv["count_stamp_from_future"] == "1" and kv["stamp_window_s"] == "0.02"


def test_clock_reference_without_clock_yet_is_counted_not_judged():
    w = StampWindow(0.02, "clock")
    assert w.check(1000.0, 0.0) == ""
    assert w.counts["stamp_unchecked_no_clock"] == 1 and w.rejected == 0


def _stream(w, t0_stamp, t0_now, n, now_step=0.02, stamp_step=PERIOD):
    """n good messages: stamps at stamp_step, received every now_step (lockstep at 0.25x)."""
    out = []
    for i in range(n):
        out.append(w.check(t0_stamp + i * stamp_step, t0_now + i * now_step))
    return out


def test_tracked_one_future_stamp_does_not_poison_the_good_ones():
    """Finding 1: one /mocap/frame copy stamped 1000 s ahead, between good frames."""
    w = StampWindow(0.05, "tracked")
    res = _stream(w, 10.0, 1.7e9, 20)
    assert res[:4] == ["stamp_no_reference"] * 4 and set(res[4:]) == {""}
    assert w.check(10.0 + 20 * PERIOD + 1000.0, 1.7e9 + 20 * 0.02) == "stamp_from_future"
    after = [w.check(10.0 + i * PERIOD, 1.7e9 + i * 0.02 + 0.001) for i in range(21, 60)]
    assert set(after) == {""}, after
    assert w.counts["stamp_reanchored"] == 0
    # far in the past too, and a wrapped negative stamp
    assert w.check(-5.0, 1.7e9 + 61 * 0.02) == "stamp_too_old"
    assert w.check(10.0 + 61 * PERIOD, 1.7e9 + 61 * 0.02) == ""


def test_tracked_interleaved_bad_stream_never_reanchors():
    w = StampWindow(0.05, "tracked")
    _stream(w, 0.0, 100.0, 10)
    for i in range(10, 200):
        now = 100.0 + i * 0.02
        assert w.check(i * PERIOD, now) == ""
        assert w.check(1000.0 + i * PERIOD, now + 0.001) == "stamp_from_future"
    assert w.counts["stamp_reanchored"] == 0 and w.counts["stamp_from_future"] == 190


def test_tracked_reanchors_on_a_real_jump_only_after_consistent_run():
    """A simulator restarted (stamps back to 0) or a gap the stamps crossed faster than the
    wall clock: after reanchor_after consistent messages, with nothing accepted for
    reanchor_quiet_s, the new time base is followed."""
    w = StampWindow(0.05, "tracked", reanchor_after=5)
    _stream(w, 50.0, 100.0, 10)  # last accepted at 100.18 s
    res = _stream(w, 0.0, 100.3, 60)  # the restarted stream, from 100.3 s
    first = res.index("")
    assert set(res[:first]) == {"stamp_too_old"} and set(res[first:]) == {""}, res
    # accepted once 1 s (reanchor_quiet_s) has passed since 100.18 s, not after 5 messages
    assert 100.3 + first * 0.02 >= 100.18 + 1.0 > 100.3 + (first - 1) * 0.02
    assert w.counts["stamp_reanchored"] == 1
    quick = StampWindow(0.05, "tracked", reanchor_after=5, reanchor_quiet_s=0.0)
    _stream(quick, 50.0, 100.0, 10)
    res = _stream(quick, 0.0, 100.3, 8)
    assert res[:4] == ["stamp_too_old"] * 4 and res[4:] == [""] * 4


def test_tracked_a_strangers_consistent_stream_between_good_messages_never_reanchors():
    """Issue 26, finding 3: a stranger republishing the flight 1 s late at a high rate puts five
    or more consistent old stamps between two good messages; the good stream goes on, so it
    keeps the reference (before reanchor_quiet_s, the stranger's stream took it over and every
    good message was then rejected as from the future)."""
    w = StampWindow(0.05, "tracked", reanchor_after=5)
    _stream(w, 10.0, 100.0, 10)
    for i in range(10, 300):
        now = 100.0 + i * 0.02
        assert w.check(10.0 + i * PERIOD, now) == "", i
        for j in range(8):  # eight copies of the last good message, 1 s older
            assert w.check(10.0 + i * PERIOD - 1.0, now + 0.001 * (j + 1)) == "stamp_too_old"
    assert w.counts["stamp_reanchored"] == 0 and w.counts["stamp_too_old"] == 290 * 8


def test_tracked_a_repeated_stamp_through_a_stall_never_reanchors():
    """A loaded machine stalls the graph for more than reanchor_quiet_s while a stranger goes on
    repeating the last message it copied (one stamp, 1 s old, hundreds of times): a repeated
    stamp is no time base to follow, and the graph's own messages after the stall are still
    accepted (seen in tests/test_strangers.py at load 22-27: the relay's window was taken over
    and every good command after the stall rejected as from the future)."""
    w = StampWindow(0.05, "tracked", reanchor_after=5)
    _stream(w, 10.0, 100.0, 10)  # last accepted: 10.045 s at 100.18 s
    for j in range(600):  # 1.5 s of the stranger alone
        assert w.check(9.045, 100.2 + 0.0025 * j) == "stamp_too_old", j
    assert w.counts["stamp_reanchored"] == 0
    assert w.check(10.05, 101.8) == ""  # the graph's next message after the stall


def test_tracked_stamps_faster_than_clock_within_window_between_messages():
    """Lockstep faster than real time: each message advances 5 ms of stamps in 3 ms."""
    w = StampWindow(0.02, "tracked")
    res = _stream(w, 0.0, 0.0, 200, now_step=0.003)
    assert set(res[4:]) == {""}


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="window_s"):
        StampWindow(0.0)
    with pytest.raises(ValueError, match="reference"):
        StampWindow(0.1, "wall")
    with pytest.raises(ValueError, match="reanchor_quiet_s"):
        StampWindow(0.1, "tracked", reanchor_quiet_s=-1.0)


class _T:
    def __init__(self, sec, nanosec):
        self.sec, self.nanosec = sec, nanosec


def test_stamp_s_and_time_boot_ms_never_wraps():
    assert stamp_s(_T(3, 500_000_000)) == pytest.approx(3.5)
    assert time_boot_ms(12.3456) == 12346
    assert time_boot_ms(0.0) == 0
    assert time_boot_ms(4294967.295) == 0xFFFFFFFF
    for bad in (2e9, -0.01, 4294967.296, math.nan, math.inf):
        with pytest.raises(ValueError, match="time_boot_ms|finite"):
            time_boot_ms(bad)


def test_newest_accepted_judges_the_whole_queue_and_keeps_the_last_good_one():
    w = StampWindow(0.05)
    # the graph's own at 10.00 and 10.01, a stranger's 1 s late after them, one from the future
    assert newest_accepted(w, [10.00, 10.01, 9.01, 10.5], 10.02) == 1
    assert (w.counts["stamp_too_old"], w.counts["stamp_from_future"], w.accepted) == (1, 1, 2)
    assert newest_accepted(w, [9.0, 11.0], 10.02) is None
    assert newest_accepted(w, [], 10.02) is None
    assert w.rejected == 4


def test_time_msg_is_stamp_s_inverse_to_the_nanosecond():
    from fpr_common.stamp_window import time_msg

    for t in (0.0, 1.5, 1.9999999996, 12.345678901, 1_766_000_000.123456):
        m = time_msg(t)
        assert 0 <= m.nanosec < 1_000_000_000
        assert m.sec * 1_000_000_000 + m.nanosec == round(t * 1e9)
    m = time_msg(1.9999999996)  # rounds up into the next second, never nanosec 1e9
    assert (m.sec, m.nanosec) == (2, 0)
    assert stamp_s(time_msg(12.345678901)) == 12.345678901
