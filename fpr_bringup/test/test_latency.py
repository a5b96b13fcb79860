"""fpr_bringup.latency: the stamp traces joined hop by hop (synthetic traces, known times)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fpr_bringup import latency
from fpr_model.stamp_trace import StampTrace, write_trace

MS = 1_000_000  # ns


def _write(d, node, rows):
    write_trace(
        d / f"{node}.json",
        node,
        [r[0] for r in rows],
        [r[1] for r in rows],
        [r[2] for r in rows],
    )


def test_stamp_trace_records_monotonic_times_and_writes_its_layout(tmp_path):
    tr = StampTrace("fpr_x", tmp_path / "t" / "fpr_x.json")
    tr.record(1.005)
    tr.record(1.010, answers_s=1.0)
    tr.write()
    doc = json.loads((tmp_path / "t" / "fpr_x.json").read_text())
    assert doc["node"] == "fpr_x" and doc["clock"] == "CLOCK_MONOTONIC"
    assert doc["stamp_s"] == [1.005, 1.010]
    assert doc["answers_s"] == [1.005, 1.0]  # no input: a row answers its own stamp
    assert doc["wall_ns"][0] <= doc["wall_ns"][1]


def test_hops_walk_back_from_the_relay_through_the_exposure_stamp(tmp_path):
    d = tmp_path / "trace"
    # frame k: exposure e = 1.000 + 0.005 k, delivered (and so stamped downstream) at t = e + 0.005
    sim, moc, est, ctl, r1, r2 = [], [], [], [], [], []
    for k in range(10):
        e, t = 1.0 + 0.005 * k, 1.005 + 0.005 * k
        w0 = 100 * MS * k
        sim.append((e, e, w0))
        moc.append((e, e, w0 + 1 * MS))  # mocap hop 1 ms
        est.append((t, e, w0 + 3 * MS))  # estimator hop 2 ms
        ctl.append((t, t, w0 + 4 * MS))  # controller hop 1 ms
        r1.append((t, t, w0 + 4 * MS + MS // 2))  # relay1 0.5 ms
        r1.append((t, t, w0 + 50 * MS))  # the tick's re-send of the same stamp: not counted
        if k != 3:  # relay2 never sent frame 3's set-point
            r2.append((t, t, w0 + 5 * MS))
    r2.append((9.0, 9.0, 0))  # a stamp nothing upstream published: dropped
    for node, rows in (
        ("fpr_sim", sim),
        ("fpr_mocap", moc),
        ("fpr_estimator", est),
        ("fpr_controller", ctl),
        ("relay1", r1),
        ("relay2", r2),
    ):
        _write(d, node, rows)
    res = latency.flight_latency(tmp_path)
    s1, s2, pooled = res["per_relay"]["relay1"], res["per_relay"]["relay2"], res["pooled"]
    assert s1["mocap"]["median_ms"] == pytest.approx(1.0)
    assert s1["estimator"]["median_ms"] == pytest.approx(2.0)
    assert s1["controller"]["median_ms"] == pytest.approx(1.0)
    assert s1["relay"]["median_ms"] == pytest.approx(0.5)
    assert s1["total"]["median_ms"] == pytest.approx(4.5)
    assert s1["total"]["count"] == 10
    assert s2["total"]["count"] == 9 and s2["relay"]["median_ms"] == pytest.approx(1.0)
    assert pooled["total"]["count"] == 19
    assert pooled["total"]["median_ms"] == pytest.approx(np.median([4.5] * 10 + [5.0] * 9))
    table = latency.format_table(res)
    assert "| relay1 | 1.000 (1.00) | 2.000 (2.00) | 1.000 (1.00) | 0.500 (0.50) | 4.500" in table


def test_main_names_a_missing_trace(tmp_path, capsys):
    assert latency.main([str(tmp_path)]) == 1
    assert "no trace" in capsys.readouterr().err


def test_period_split_adds_graph_and_simulator_parts_over_consecutive_answered_frames(tmp_path):
    d = tmp_path / "trace"
    # frame k published at 10 k ms; relay1 sends 3 ms later, relay2 4 ms later (not frame 3):
    # graph 4 ms, simulator 10 - 4 = 6 ms, period 10 ms, over the pairs without frame 3
    sim, est, r1, r2 = [], [], [], []
    for k in range(10):
        e, t = 1.0 + 0.005 * k, 1.005 + 0.005 * k
        w0 = 10 * MS * k
        sim.append((e, e, w0))
        est.append((t, e, w0 + 2 * MS))
        r1.append((t, t, w0 + 3 * MS))
        r1.append((t, t, w0 + 9 * MS))  # the tick's re-send: not counted
        if k != 3:
            r2.append((t, t, w0 + 4 * MS))
    for node, rows in (("fpr_sim", sim), ("fpr_estimator", est), ("relay1", r1), ("relay2", r2)):
        _write(d, node, rows)
    split = latency.period_split(tmp_path)
    assert split["graph"]["count"] == 7  # pairs (0,1) (1,2) (4,5) .. (8,9)
    assert split["graph"]["median_ms"] == pytest.approx(4.0)
    assert split["simulator"]["median_ms"] == pytest.approx(6.0)
    assert split["period"]["median_ms"] == pytest.approx(10.0)
    assert "| 4.00 (4.00) | 6.00 (6.00) | 10.00 (10.00) |" in latency.format_period_split(split)
