"""Issue 26, finding 3: a second publisher on the keep-last-1 topics (/fpr/state, the commands)
displaced the graph's own messages before their readers took them: the simulator "gave up
waiting", every relay logged its failsafe ERROR mid-flight.

A stranger (a node of the test process) republishes, at ~400 Hz each, copies of the newest
/fpr/state and /fpr/drone1/command it hears, stamped 1 s earlier (valid content: a replay of the
flight a second late), during the whole trajectory of a lockstep flight (the flight graph's
lockstep: one estimate per MOCAP sample, a 1 s give-up; fault_hover, 10 s). The readers
keep more than one message (fpr_common.qos.STATE_READER_QOS, COMMAND_READER_QOS), judge each and
use the newest they accept: every copy is rejected on its stamp, every message of the graph is
flown, the flight ends normally, and the stranger is reported as a second publisher."""

from __future__ import annotations

import re
import threading
import time

import pytest

from tests.helpers.intruder import Intruder
from tests.helpers.stamps import diagnostics, shifted
from tests.test_faults import Bag, _stamp, assert_clean_exits, log_text, run_flight, write_graph

pytestmark = pytest.mark.slow

#: the stranger's rate on each topic [Hz] and the age of its copies [s]
STRANGER_RATE_HZ = 400.0
STRANGER_AGE_S = 1.0
TOPICS = ("/fpr/state", "/fpr/drone1/command")


class Stranger:
    """Publishes copies of the newest message heard on TOPICS, STRANGER_AGE_S older, at
    STRANGER_RATE_HZ each, in its own thread and ROS context, until stop()."""

    def __init__(self) -> None:
        self.sent = dict.fromkeys(TOPICS, 0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.error: BaseException | None = None

    def start(self, run) -> None:
        run.test_events.append("stranger started")
        self._thread.start()

    def stop(self, run) -> None:
        self._stop.set()
        self._thread.join(timeout=30.0)
        run.test_events.append("stranger stopped")

    def _run(self) -> None:
        try:
            with Intruder("fpr_stranger", TOPICS) as it:
                period = 1.0 / STRANGER_RATE_HZ
                next_t = time.monotonic()
                while not self._stop.is_set():
                    it.spin_once(0.0)
                    # the graph's messages are the newest it heard (not its own copies)
                    for name, m in list(it.newest.items()):
                        it.publish(name, shifted(m, -STRANGER_AGE_S))
                        self.sent[name] += 1
                    next_t += period
                    time.sleep(max(0.0, next_t - time.monotonic()))
        except BaseException as exc:  # reported by the test, not lost in the thread
            self.error = exc


@pytest.fixture(scope="module")
def stranger_flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("strangers")
    # the flight graph's lockstep (1 s give-up, one estimate per MOCAP sample); fault_hover (10 s)
    # rather than ci_segment (20 s): the stranger slows the whole graph, and CI's time is short
    g = write_graph(tmp, sim={"lockstep_max_wait_s": 1.0}, estimator={"rate_hz": 0.0})
    s = Stranger()
    res = run_flight(
        g,
        tmp / "out",
        slot=6,
        events=[("trajectory started", 0.0, s.start), ("trajectory finished", 0.0, s.stop)],
    )
    if s._thread.is_alive():
        s._stop.set()
        s._thread.join(timeout=30.0)
    res["stranger"] = s
    return res


def test_a_strangers_messages_do_not_displace_the_graphs_own(stranger_flight):
    res = stranger_flight
    s = res["stranger"]
    out = res["director"]
    assert s.error is None, repr(s.error)
    assert res["events"] == ["stranger started", "stranger stopped"], res["events"]
    assert min(s.sent.values()) > 1000, s.sent  # it flooded both topics all along
    assert res["director_rc"] == 0, out[-3000:]  # no abort: the flight ended normally
    assert_clean_exits(res)
    bag = Bag(res["out"] / "bag")
    # the trajectory's end in simulated time: the last reference sample before its end
    refs = bag("/fpr/reference")
    t_end = max(_stamp(r.header.stamp) for r in refs if 0.0 < r.trajectory_time_s < 9.9)
    # lockstep found the graph's answer to every frame of the trajectory (the normal end's
    # give-up, when the relays stop streaming for the landing, comes after t_end)
    sim_log = log_text(res, "fpr_sim")
    gave_up = [
        float(t) for t in re.findall(r"gave up waiting after .* at t = ([0-9.]+) s", sim_log)
    ]
    assert all(t > t_end for t in gave_up), (gave_up, t_end)
    # no relay lost its commands: no watchdog trip handed a drone to its failsafe
    for k in (1, 2, 3):
        assert "offboard-loss failsafe takes over" not in log_text(res, f"relay{k}"), k
    # every copy was judged and rejected on its stamp, by the relay and the controller
    relay_diag = diagnostics(bag, "drone1 relay")
    assert int(relay_diag[-1].get("count_stamp_too_old", 0)) > 1000, relay_diag[-1]
    assert int(relay_diag[-1].get("count_stamp_reanchored", 0)) == 0, relay_diag[-1]
    ctl_diag = diagnostics(bag, "controller")
    assert int(ctl_diag[-1].get("count_stamp_too_old", 0)) > 1000, ctl_diag[-1]
    # the stranger is reported as a second publisher on both topics
    assert max(st.command_publisher_count for st in bag("/fpr/drone1/status")) >= 2
    assert all(st.command_publisher_count <= 1 for st in bag("/fpr/drone2/status"))
    assert any("fpr_stranger" in d.get("state_publishers", "") for d in ctl_diag), ctl_diag[-1]
