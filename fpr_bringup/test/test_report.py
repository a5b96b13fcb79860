"""fpr_report on a synthesized flight bag: Table 3 numbers equal an independent recomputation from
the bag (mcap reader, own interpolation and rotation maths) and the known injected errors; the
figures exist and are not empty (issue 8)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_prefix
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from fpr_bringup.bag import BagWriter
from fpr_bringup.report import (
    PAPER_TABLE3,
    ReportError,
    build_report,
    continuity,
    main,
    write_figures,
)
from fpr_model.quaternion import hamilton, rpy_to_quat
from fpr_msgs.msg import ControllerDiagnostics, Reference, State
from tests.helpers.procs import REPO_ROOT, child_env

T0_NS = 5_000 * 1_000_000_000
X_ERR_M, Y_EST_ERR_M, YAW_ERR_DEG, Q3_ERR_DEG = 0.01, 0.03, 2.0, 0.5
JOINTS = ["leg1_rev", "leg2_rev", "leg3_rev"]


def _ref(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = np.array([0.3 * math.sin(0.5 * t), 0.2 * math.cos(0.4 * t), 1.0 + 0.1 * t])
    h = rpy_to_quat(0.1 * math.sin(t), 0.05 * math.cos(t), 0.5 * math.sin(0.2 * t))
    q = np.array([-0.95 + 0.1 * math.sin(0.3 * t + i) for i in range(3)])
    return pos, h, q


def _fill(msg, t: float, pos, h, q) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(T0_NS + round(t * 1e9), 1_000_000_000)
    msg.header.frame_id = "world"
    p = msg.platform
    p.position.x, p.position.y, p.position.z = (float(v) for v in pos)
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(v) for v in h)
    msg.joint_positions = [float(v) for v in q]


def _write_flight(
    path: Path,
    with_ground_truth: bool = True,
    lost: tuple[float, float] | None = None,
    noise_bytes: int = 0,
) -> None:
    """10 s: reference at 100 Hz; ground truth at 200 Hz from -0.5 s to 10.5 s on stamps off the
    reference grid, with x + 1 cm, yaw +2 deg (about the platform axis), joint 1 + sin(t) deg,
    joint 3 + 0.5 deg; estimate at 100 Hz with y + 3 cm; thrusts at 50 Hz. `lost`: a window
    [s] whose ground truth is not written (a recorder that could not keep up)."""
    msgs = []
    for i in range(1001):
        t = i * 0.01
        r = Reference(trajectory_time_s=t)
        _fill(r, t, *_ref(t))
        msgs.append(("/fpr/reference", t, r))
    dyaw = rpy_to_quat(0.0, 0.0, math.radians(YAW_ERR_DEG))
    for i in range(2200):
        t = -0.5 + i * 0.005 + 0.0025
        pos, h, q = _ref(t)
        q = q + np.radians([math.sin(t), 0.0, Q3_ERR_DEG])
        s = State()
        _fill(s, t, pos + [X_ERR_M, 0.0, 0.0], hamilton(h, dyaw), q)
        msgs.append(("/fpr/ground_truth/state", t, s))
    for i in range(1000):
        t = i * 0.01 + 0.004
        pos, h, q = _ref(t)
        s = State()
        _fill(s, t, pos + [0.0, Y_EST_ERR_M, 0.0], h, q)
        msgs.append(("/fpr/state", t, s))
    for i in range(500):
        t = i * 0.02
        d = ControllerDiagnostics(thrust_n=[10.0 + 2.0 * math.sin(t), 11.0, min(18.0, 15 + t)])
        d.header.stamp.sec, d.header.stamp.nanosec = divmod(T0_NS + round(t * 1e9), 10**9)
        msgs.append(("/fpr/controller/diagnostics", t, d))
    rng = np.random.default_rng(3)
    for i in range(1000 if noise_bytes else 0):  # incompressible: a bag of many chunks
        t = i * 0.01 + 0.001
        msgs.append(("/noise", t, String(data=rng.bytes(noise_bytes).hex())))
    msgs.sort(key=lambda m: m[1])
    with BagWriter(path) as w:
        for topic, t, m in msgs:
            if topic == "/fpr/ground_truth/state" and not with_ground_truth:
                continue
            if topic == "/fpr/ground_truth/state" and lost and lost[0] < t < lost[1]:
                continue
            pkg = type(m).__module__.split(".")[0]
            w.add_topic(topic, f"{pkg}/msg/{type(m).__name__}")
            w.write(topic, T0_NS + round(max(t, 0.0) * 1e9), serialize_message(m))


# ---- independent recomputation: mcap decoding, numpy interpolation, hand-written rotations ----


def _read(bag: Path, topic: str) -> list:
    with next(bag.glob("*.mcap")).open("rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        return [obj for _s, _c, _m, obj in r.iter_decoded_messages(topics=[topic])]


def _series(msgs: list) -> tuple[np.ndarray, ...]:
    t = np.array(
        [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec - T0_NS) / 1e9 for m in msgs]
    )
    p = np.array(
        [[m.platform.position.x, m.platform.position.y, m.platform.position.z] for m in msgs]
    )
    o = msgs[0].platform.orientation
    h = np.array(
        [
            [
                m.platform.orientation.x,
                m.platform.orientation.y,
                m.platform.orientation.z,
                m.platform.orientation.w,
            ]
            for m in msgs
        ]
    )
    del o
    q = np.array([list(m.joint_positions) for m in msgs])
    return t, p, h, q


def _matrix(h: np.ndarray) -> np.ndarray:
    x, y, z, w = h / np.linalg.norm(h)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rpy(r: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return np.array(
        [
            math.atan2(r[2, 1], r[2, 2]),
            math.atan2(-r[2, 0], math.hypot(r[2, 1], r[2, 2])),
            math.atan2(r[1, 0], r[0, 0]),
        ]
    )


def _recompute(bag: Path, tracked_topic: str) -> dict[str, tuple[float, float]]:
    tr, pr, hr, qr = _series(_read(bag, "/fpr/reference"))
    tt, pt, ht, qt = _series(_read(bag, tracked_topic))
    keep = (tt >= tr[0]) & (tt <= tr[-1])
    tt, pt, ht, qt = tt[keep], pt[keep], ht[keep], qt[keep]
    errs: dict[str, list[float]] = {k: [] for k in ["x", "y", "z", "roll", "pitch", "yaw", *JOINTS]}
    for k, t in enumerate(tt):
        i = min(int(np.searchsorted(tr, t, side="right")) - 1, len(tr) - 2)
        s = (t - tr[i]) / (tr[i + 1] - tr[i])
        h0, h1 = hr[i], hr[i + 1] * (1.0 if hr[i] @ hr[i + 1] >= 0 else -1.0)
        h_ref = (1 - s) * h0 + s * h1  # nlerp: within 1e-9 rad of slerp over 10 ms
        p_ref = (1 - s) * pr[i] + s * pr[i + 1]
        q_ref = (1 - s) * qr[i] + s * qr[i + 1]
        e_rpy = np.degrees(_rpy(_matrix(h_ref).T @ _matrix(ht[k])))
        for name, v in zip(["x", "y", "z"], pt[k] - p_ref, strict=True):
            errs[name].append(v)
        for name, v in zip(["roll", "pitch", "yaw"], e_rpy, strict=True):
            errs[name].append(v)
        for name, v in zip(JOINTS, np.degrees(qt[k] - q_ref), strict=True):
            errs[name].append(v)
    return {k: (float(np.mean(np.abs(v))), float(np.max(np.abs(v)))) for k, v in errs.items()}


@pytest.fixture(scope="module")
def flight_bag(tmp_path_factory) -> Path:
    bag = tmp_path_factory.mktemp("flight") / "bag"
    _write_flight(bag)
    return bag


def test_report_executable_matches_recomputation_and_injected_errors(flight_bag, tmp_path):
    exe = Path(get_package_prefix("fpr_bringup")) / "lib" / "fpr_bringup" / "fpr_report"
    out = tmp_path / "report"
    proc = subprocess.run(
        [str(exe), str(flight_bag), "--out", str(out)],
        env=child_env(),
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| coordinate | unit | mean abs error" in proc.stdout
    table = json.loads((out / "table3.json").read_text())
    assert table["tracked_topic"] == "/fpr/ground_truth/state"
    rows = {r["coordinate"]: r for r in table["table3"]}
    assert list(rows) == ["x", "y", "z", "roll", "pitch", "yaw", *JOINTS]
    # the tracked samples inside the reference's span only: 10 s at 200 Hz
    assert table["samples"] == 2000
    expected = _recompute(flight_bag, "/fpr/ground_truth/state")
    for name, (mean, mx) in expected.items():
        tol = 1e-7 if rows[name]["unit"] == "m" else 1e-5
        assert rows[name]["mean_abs_error"] == pytest.approx(mean, abs=tol), name
        assert rows[name]["max_abs_error"] == pytest.approx(mx, abs=tol), name
    # and the injected errors (the reference is interpolated, so up to ~1e-5 m / 1e-3 deg)
    assert rows["x"]["mean_abs_error"] == pytest.approx(X_ERR_M, abs=1e-5)
    assert rows["x"]["max_abs_error"] == pytest.approx(X_ERR_M, abs=1e-5)
    assert rows["y"]["max_abs_error"] < 1e-5 and rows["z"]["max_abs_error"] < 1e-5
    assert rows["yaw"]["mean_abs_error"] == pytest.approx(YAW_ERR_DEG, abs=1e-3)
    assert rows["roll"]["max_abs_error"] < 1e-3 and rows["pitch"]["max_abs_error"] < 1e-3
    assert rows["leg1_rev"]["max_abs_error"] == pytest.approx(1.0, abs=1e-3)  # max |sin t| deg
    assert rows["leg1_rev"]["mean_abs_error"] == pytest.approx(2 / math.pi, abs=0.05)
    assert rows["leg2_rev"]["max_abs_error"] < 1e-3
    assert rows["leg3_rev"]["mean_abs_error"] == pytest.approx(Q3_ERR_DEG, abs=1e-3)
    # the paper's Table 3 beside ours
    assert rows["x"]["paper_mean_abs_error"] == PAPER_TABLE3["x"][0] == 0.021
    assert rows["leg3_rev"]["paper_max_abs_error"] == PAPER_TABLE3["q3"][1] == 15.77
    md = (out / "table3.md").read_text()
    # a complete bag: no gap, no warning
    assert table["warnings"] == [] and "Warning" not in md and "warning" not in proc.stderr
    gt = table["continuity"]["/fpr/ground_truth/state"]
    assert gt["gaps"] == 0 and gt["median_interval_s"] == pytest.approx(0.005, abs=1e-6)
    assert table["continuity"]["/fpr/reference"]["longest_interval_s"] == pytest.approx(0.01)
    assert "| x | m | 0.0100 | 0.0100 | 0.0210 | 0.1700 |" in md
    assert "| yaw | deg | 2.00 | 2.00 | 7.99 | 60.54 |" in md
    assert "h_ref^-1 o h" in md
    # thrusts: the commanded maxima and the limit from the description (3-DSR: 18 N)
    thr = table["thrust"]
    assert thr["max_thrust_limit_n"] == [18.0, 18.0, 18.0]
    assert thr["max_commanded_n"] == pytest.approx([12.0, 11.0, 18.0], abs=1e-3)
    assert thr["fraction_at_limit"][2] == pytest.approx(0.7, abs=0.01)  # t >= 3 s of 10 s
    for name in ("fig8_tracking.png", "fig9_errors.png", "fig10_thrusts.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 30_000, (name, len(data))


def test_report_on_estimate_and_without_ground_truth(flight_bag, tmp_path):
    rep = build_report(flight_bag, "3dsr", "estimate")
    rows = {r["coordinate"]: r for r in rep.table3()}
    assert rep.tracked_topic == "/fpr/state"
    assert rows["y"]["mean_abs_error"] == pytest.approx(Y_EST_ERR_M, abs=1e-5)
    assert rows["x"]["max_abs_error"] < 1e-5 and rows["yaw"]["max_abs_error"] < 1e-3
    expected = _recompute(flight_bag, "/fpr/state")
    for name, (mean, mx) in expected.items():
        assert rows[name]["mean_abs_error"] == pytest.approx(mean, abs=1e-5), name
        assert rows[name]["max_abs_error"] == pytest.approx(mx, abs=1e-5), name
    real = tmp_path / "real"
    _write_flight(real, with_ground_truth=False)
    assert build_report(real).tracked_topic == "/fpr/state"  # auto: estimate when no truth
    with pytest.raises(ReportError, match="no /fpr/ground_truth/state"):
        build_report(real, "3dsr", "ground_truth")


def test_samples_missing_from_the_bag_are_reported(tmp_path, capsys):
    """0.3 s of ground truth missing (4.0-4.3 s): counted and named in the JSON, the Markdown and
    on stderr; the complete reference has no gap."""
    bag = tmp_path / "lossy"
    _write_flight(bag, lost=(4.0, 4.3))
    assert main([str(bag), "--out", str(tmp_path / "o")]) == 0
    table = json.loads((tmp_path / "o" / "table3.json").read_text())
    gt = table["continuity"]["/fpr/ground_truth/state"]
    assert gt["gaps"] == 1 and gt["longest_interval_s"] == pytest.approx(0.305, abs=1e-6)
    assert gt["gap_time_s"] == pytest.approx(0.305, abs=1e-6)
    assert table["continuity"]["/fpr/reference"]["gaps"] == 0
    assert len(table["warnings"]) == 1 and "/fpr/ground_truth/state: 1 gap" in table["warnings"][0]
    assert (
        "**Warning**: /fpr/ground_truth/state: 1 gap" in (tmp_path / "o" / "table3.md").read_text()
    )
    assert "fpr_report: warning: /fpr/ground_truth/state" in capsys.readouterr().err
    with pytest.raises(ValueError, match="at least 2"):
        continuity(np.array([1.0]))
    # repeated stamps count once; the median is taken over distinct intervals
    c = continuity(np.array([0.0, 0.0, 0.01, 0.01, 0.02, 0.05]))
    assert c["gaps"] == 1 and c["median_interval_s"] == pytest.approx(0.01) and c["samples"] == 4


def test_report_errors_name_the_problem(flight_bag, tmp_path, capsys):
    with pytest.raises(ReportError, match="joint coordinates"):
        build_report(flight_bag, "4dsr")  # 4 legs: the bag's 3 joints do not fit
    empty = tmp_path / "empty"
    with BagWriter(empty) as w:
        w.add_topic("/fpr/state", "fpr_msgs/msg/State")
    assert main([str(empty), "--out", str(tmp_path / "o")]) == 2
    assert "no /fpr/reference" in capsys.readouterr().err
    assert main([str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 2
    assert "metadata.yaml" in capsys.readouterr().err
    assert sys.modules["fpr_bringup.report"].main is main


def test_the_landing_after_the_trajectory_is_not_measured(tmp_path):
    """The reference holds its final sample (trajectory time 10 s) for 1 s after the end while the
    ground truth drops 30 cm (the landing): Table 3 covers the trajectory only."""
    path = tmp_path / "land"
    msgs = []
    for i in range(1101):
        t = i * 0.01
        r = Reference(trajectory_time_s=min(t, 10.0))
        _fill(r, t, *_ref(min(t, 10.0)))
        msgs.append(("/fpr/reference", t, r))
    for i in range(2200):
        t = i * 0.005 + 0.0025
        pos, h, q = _ref(min(t, 10.0))
        s = State()
        _fill(s, t, pos + [X_ERR_M, 0.0, -0.3 if t > 10.0 else 0.0], h, q)
        msgs.append(("/fpr/ground_truth/state", t, s))
    msgs.sort(key=lambda m: m[1])
    with BagWriter(path) as w:
        for topic, t, m in msgs:
            w.add_topic(topic, f"fpr_msgs/msg/{type(m).__name__}")
            w.write(topic, T0_NS + round(t * 1e9), serialize_message(m))
    rows = {r["coordinate"]: r for r in build_report(path).table3()}
    assert rows["z"]["max_abs_error"] < 1e-6, rows["z"]
    assert rows["x"]["mean_abs_error"] == pytest.approx(X_ERR_M, rel=1e-4)  # interpolation


def test_thrust_block_covers_the_trajectory_and_angles_are_unwrapped(tmp_path):
    """Thrusts at the limit during the bring-up (t < 0) and after the end (the landing) stay out
    of the thrust block; a yaw turn through 180 deg is drawn without a jump."""
    path = tmp_path / "turn"
    msgs = []

    def ref(t):  # yaw 170 -> 190 deg over 10 s, everything else still
        return (
            np.array([0.0, 0.0, 1.0]),
            rpy_to_quat(0.0, 0.0, math.radians(170 + 2 * t)),
            (np.full(3, -0.95)),
        )

    for i in range(1001):
        t = i * 0.01
        r = Reference(trajectory_time_s=t)
        _fill(r, t, *ref(t))
        msgs.append(("/fpr/reference", t, r))
    for i in range(2000):
        t = i * 0.005 + 0.0025
        s = State()
        _fill(s, t, *ref(t))
        msgs.append(("/fpr/ground_truth/state", t, s))
    for i in range(-100, 600):  # -2 s .. 12 s at 50 Hz: 18 N outside [0, 10] s, 13 N inside
        t = i * 0.02
        d = ControllerDiagnostics(thrust_n=[13.0 if 0.0 <= t <= 10.0 else 18.0] * 3)
        d.header.stamp.sec, d.header.stamp.nanosec = divmod(T0_NS + round(t * 1e9), 10**9)
        msgs.append(("/fpr/controller/diagnostics", t, d))
    msgs.sort(key=lambda m: m[1])
    with BagWriter(path) as w:
        for topic, t, m in msgs:
            w.add_topic(topic, f"fpr_msgs/msg/{type(m).__name__}")
            w.write(topic, T0_NS + round(max(t, 0.0) * 1e9), serialize_message(m))
    rep = build_report(path)
    thr = rep.to_json()["thrust"]
    assert thr["window_s"] == pytest.approx([0.0, 10.0])
    assert thr["max_commanded_n"] == pytest.approx([13.0] * 3)
    assert thr["fraction_at_limit"] == [0.0, 0.0, 0.0]
    assert thr["bring_up_max_commanded_n"] == thr["landing_max_commanded_n"] == [18.0] * 3
    yaw = [c.name for c in rep.coordinates].index("yaw")
    for series in (rep.reference[:, yaw], rep.tracked[:, yaw]):
        assert np.max(np.abs(np.diff(series))) < 0.1  # no 360 deg jump at 180
        assert series[-1] == pytest.approx(190.0, abs=0.05)
    assert np.max(np.abs(rep.error[:, yaw])) < 1e-6
    out = tmp_path / "report"
    out.mkdir()
    assert (out / "fig10_thrusts.png") in write_figures(rep, out)


def test_paper_columns_only_for_the_papers_robot(flight_bag):
    from fpr_bringup.report import _coordinates
    from fpr_model.description import load_description

    assert [c.paper_key for c in _coordinates(load_description("3dsr"))][-3:] == ["q1", "q2", "q3"]
    four = _coordinates(load_description("4dsr"))
    assert [c.name for c in four][6:] == ["leg1_rev", "leg2_rev", "leg3_rev", "leg4_rev"]
    assert all(c.paper_key is None for c in four)


def test_a_bag_whose_recorder_was_killed_is_recovered_and_reported(tmp_path, capsys):
    """Issue 26, finding 7: a SIGKILLed recorder leaves no metadata.yaml and no MCAP footer, and
    fpr_report refused it. Its file cut at 60 % (the tail of a killed writer): the whole records
    before the cut are recovered into a closed bag, the report is made from them and says the
    bag was not closed and where its data ends."""
    from fpr_bringup.bag import BagReader, recover_bag

    flight_bag = tmp_path / "bag"
    _write_flight(flight_bag, noise_bytes=2000)
    full = next(flight_bag.glob("*.mcap"))
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    data = full.read_bytes()
    (crashed / full.name).write_bytes(data[: int(0.6 * len(data))])
    out = tmp_path / "report"
    assert main([str(crashed), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "the bag was not closed" in err and "the data ends at" in err, err
    assert "Incomplete bag" in (out / "table3.md").read_text()
    table = json.loads((out / "table3.json").read_text())
    assert table["warnings"][0].startswith("recovered: the bag was not closed")
    # what was recovered is the bag's beginning, message for message
    rec = recover_bag(crashed, tmp_path / "again")
    whole, part = BagReader(flight_bag), BagReader(rec.path)
    n = sum(rec.message_counts.values())
    assert 0 < n < sum(whole.message_counts.values())
    assert rec.end_ns < whole.end_time_ns and rec.problem, rec
    a = [(m.topic, m.timestamp_ns, bytes(m.data)) for m in part.messages()]
    b = [(m.topic, m.timestamp_ns, bytes(m.data)) for m in whole.messages()]
    assert sorted(a) == sorted(x for x in b if x[1] <= rec.end_ns)
    assert f"the data ends at {rec.end_ns / 1e9:.3f} s" in err


def test_the_report_names_its_autopilot(flight_bag, tmp_path, capsys):
    """tools/fly passes the graph's `autopilot`: the Markdown and the JSON name it; an unknown
    one is refused; a bag alone names none."""
    from fpr_bringup.fly import report_command

    out = tmp_path / "px4"
    assert main([str(flight_bag), "--out", str(out), "--autopilot", "px4_sitl"]) == 0
    assert json.loads((out / "table3.json").read_text())["autopilot"] == "px4_sitl"
    assert "Autopilot: `px4_sitl` (real PX4 firmware" in (out / "table3.md").read_text()
    assert main([str(flight_bag), "--out", str(tmp_path / "bare")]) == 0
    assert json.loads((tmp_path / "bare" / "table3.json").read_text())["autopilot"] is None
    assert "Autopilot" not in (tmp_path / "bare" / "table3.md").read_text()
    with pytest.raises(SystemExit):
        main([str(flight_bag), "--out", str(tmp_path / "x"), "--autopilot", "ardupilot"])
    assert "invalid choice: 'ardupilot'" in capsys.readouterr().err
    cmd = report_command(tmp_path, "3dsr", False, "emulated")
    assert cmd[cmd.index("--autopilot") + 1] == "emulated"
    assert "--autopilot" not in report_command(tmp_path, "3dsr", False)
