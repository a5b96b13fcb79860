"""Issue 26, findings 1 and 2: messages with far-off stamps injected into a flying graph (the
fault matrix's `fault_hover` flight, tests/test_faults.py) are rejected, counted and reported in
/diagnostics by the node that reads them, and never flown: the robot keeps tracking, lockstep
keeps waiting for the graph's own answers, no set-point carries the bad stamp.

Injected once each, 2 s (wall) after the trajectory started, by a node of the test process:
a copy of a real /mocap/frame stamped 1000 s ahead (finding 1: it used to fly the robot away),
then copies of a real /fpr/mocap/configuration (+1000 s), /fpr/state (+1e6 s) and
/fpr/drone1/command (stamp 2e9 s, and one stamped -5 s that would wrap to ~4.29e9 ms)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from tests.helpers.intruder import Intruder
from tests.helpers.stamps import diagnostics, shifted
from tests.test_faults import Bag, _stamp, assert_clean_exits, run_flight, write_graph

pytestmark = pytest.mark.slow


def inject_bad_stamps(run) -> None:
    """Action for run_flight: one copy of each real message with a far-off stamp."""
    topics = ("/mocap/frame", "/fpr/mocap/configuration", "/fpr/state", "/fpr/drone1/command")
    with Intruder("fpr_stamp_intruder", topics) as it:
        it.wait_heard(20.0)
        it.wait_matched(10.0)  # matched with every reader before publishing
        got = it.newest
        it.publish("/mocap/frame", shifted(got["/mocap/frame"], 1000.0))
        run.test_events.append("frame +1000 s")
        time.sleep(1.0)
        it.publish("/fpr/mocap/configuration", shifted(got["/fpr/mocap/configuration"], 1000.0))
        it.publish("/fpr/state", shifted(got["/fpr/state"], 1e6))
        it.publish("/fpr/drone1/command", shifted(got["/fpr/drone1/command"], sec=2_000_000_000))
        time.sleep(0.2)
        it.publish("/fpr/drone1/command", shifted(got["/fpr/drone1/command"], sec=-5))
        run.test_events.append("configuration, state, commands")
        time.sleep(2.5)  # seen as a second publisher meanwhile (1 Hz polls)


@pytest.fixture(scope="module")
def injected(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stamps")
    g = write_graph(tmp)
    return run_flight(
        g, tmp / "out", slot=5, events=[("trajectory started", 2.0, inject_bad_stamps)]
    )


def _diag_values(bag: Bag, name_part: str) -> dict[str, str]:
    """The last /diagnostics status whose name contains name_part, as a dict."""
    found = diagnostics(bag, name_part)
    assert found, f"no /diagnostics status named *{name_part}*"
    return found[-1]


def test_far_off_stamps_are_rejected_counted_and_never_flown(injected):
    res = injected
    out = res["director"]
    assert res["events"] == ["frame +1000 s", "configuration, state, commands"], res["events"]
    assert res["director_rc"] == 0, out[-3000:]  # no abort: the flight ended normally
    assert_clean_exits(res)
    bag = Bag(res["out"] / "bag")
    # tracked all along: the ground truth follows the reference (mm nominally; the flight that
    # flew away ended 10 m off with 179 deg roll)
    ref = bag("/fpr/reference")
    gt = bag("/fpr/ground_truth/state")
    t_gt = np.array([_stamp(m.header.stamp) for m in gt])
    p_gt = np.array(
        [[m.platform.position.x, m.platform.position.y, m.platform.position.z] for m in gt]
    )
    errs, idx = [], []
    for r in ref:
        t = _stamp(r.header.stamp)
        if t > 1e5 or not 0.0 < r.trajectory_time_s < 9.9:  # fault_hover: 10 s, then landing
            continue
        i = min(int(np.searchsorted(t_gt, t)), len(t_gt) - 1)
        p = r.platform.position
        errs.append(np.linalg.norm(p_gt[i] - [p.x, p.y, p.z]))
        idx.append(i)
    assert len(errs) > 100 and max(errs) < 0.1, max(errs)
    q = np.array([[gt[i].platform.orientation.x, gt[i].platform.orientation.y] for i in idx])
    assert np.max(np.abs(q)) < np.sin(np.radians(5.0) / 2), "platform tilted > 5 deg"
    # nothing downstream carries a bad stamp: the graph's own messages (the bag also holds the
    # intruder's copies: exactly those are off)
    for topic, injected_n in (
        ("/fpr/state", 1),
        ("/fpr/mocap/configuration", 1),
        ("/fpr/drone1/command", 2),
        ("/fpr/drone2/command", 0),
        ("/fpr/reference", 0),
        ("/fpr/controller/diagnostics", 0),
    ):
        stamps = np.array([_stamp(m.header.stamp) for m in bag(topic)])
        off = int(np.sum((stamps > 1000.0) | (stamps < 0.0)))
        # at most the intruder's own copies (the recorder may miss them, never adds any)
        assert len(stamps) > 100 and off <= injected_n, (topic, off)
    # every set-point relay1 sent carried a stamp of the flight (its trace: stamp per datagram)
    sent = json.loads((res["out"] / "trace" / "relay1.json").read_text())["stamp_s"]
    assert sent and max(sent) < 1000.0 and min(sent) >= 0.0, (min(sent), max(sent))
    # rejected and counted by the node that read each one
    mocap = _diag_values(bag, "fpr_mocap")
    assert int(mocap.get("count_stamp_from_future", 0)) >= 1, mocap
    # the copies on keep-last-1 topics (/fpr/state, the commands) may be overwritten by the
    # graph's next message before the reader takes them (seen under load): at least one of the
    # readers counted one (each reader's count is tested alone in fpr_common and the nodes)
    est = _diag_values(bag, "fpr_estimator")
    ctl = _diag_values(bag, "controller")
    relay = _diag_values(bag, "drone1 relay")
    counted = [
        int(d.get(f"count_stamp_{why}", 0))
        for d in (est, ctl, relay)
        for why in ("from_future", "too_old")
    ]
    assert sum(counted) >= 2, (est, ctl, relay)
    # finding 3: the intruder is seen as a second publisher on the command and state topics
    relay_msgs = [
        st.message for a in bag("/diagnostics") for st in a.status if "drone1 relay" in st.name
    ]
    assert any("2 publishers on /fpr/drone1/command" in m for m in relay_msgs), relay_msgs[-5:]
    assert max(s.command_publisher_count for s in bag("/fpr/drone1/status")) >= 2
    assert all(s.command_publisher_count <= 1 for s in bag("/fpr/drone2/status"))
    ctl_pubs = [
        kv.value
        for a in bag("/diagnostics")
        for st in a.status
        if "controller" in st.name
        for kv in st.values
        if kv.key == "state_publishers"
    ]
    assert any("fpr_stamp_intruder" in v for v in ctl_pubs), ctl_pubs[-5:]


def test_diagnostics_have_one_time_base(injected):
    """Finding 11: /diagnostics mixed simulated and wall-clock stamps (187 backward steps in a
    flight). Every node stamps its array with the wall clock now."""
    bag = Bag(injected["out"] / "bag")
    stamps = [_stamp(a.header.stamp) for a in bag("/diagnostics")]
    names = {st.name.split(":")[0] for a in bag("/diagnostics") for st in a.status}
    assert {"fpr_mocap", "fpr_estimator", "fpr_controller"} <= names, names
    assert len(stamps) > 20 and min(stamps) > 1.7e9, (min(stamps), len(stamps))
