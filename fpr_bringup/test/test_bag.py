"""BagWriter writes rosbag2 MCAP bags that an independent reader (mcap + mcap-ros2-support)
decodes from the embedded schemas alone; BagReader reads them back in time order (issue 8)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message

from fpr_bringup.bag import (
    BagError,
    BagReader,
    BagWriter,
    TopicQos,
    UnknownMessageTypeError,
    make_typestore,
)
from tests.helpers.msg_samples import samples


def _msgtype(msg: object) -> str:
    return f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}"


def _write_samples(path: Path) -> dict[str, object]:
    msgs = samples()
    with BagWriter(path) as w:
        for i, (topic, m) in enumerate(msgs.items()):
            w.add_topic(topic, _msgtype(m), TopicQos("best_effort", depth=7))
            w.write(topic, 1_000_000_000 + i * 1000, serialize_message(m))
            w.write(topic, 2_000_000_000 + i * 1000, serialize_message(m))
        assert w.message_counts == {t: 2 for t in msgs}
    return msgs


def test_mcap_reader_decodes_fpr_msgs_from_embedded_schemas(tmp_path, fields_equal):
    bag = tmp_path / "bag"
    msgs = _write_samples(bag)
    files = list(bag.glob("*.mcap"))
    assert len(files) == 1 and (bag / "metadata.yaml").is_file()
    decoded: dict[str, list] = {}
    with files[0].open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        for schema, channel, message, obj in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            decoded.setdefault(channel.topic, []).append((message.log_time, obj))
    assert set(decoded) == set(msgs)
    for topic, m in msgs.items():
        assert len(decoded[topic]) == 2
        assert (
            schemas[_msgtype(m)]
            .data.decode()
            .startswith(next(line for line in schemas[_msgtype(m)].data.decode().splitlines()))
        )
        for _t, obj in decoded[topic]:
            fields_equal(m, obj, topic)
    # spot checks that the comparison is not vacuous
    diag = decoded["/fpr_test/controller_diagnostics"][0][1]
    assert list(diag.thrust_n) == [10.0, 11.0, 18.0]
    assert diag.message == "drone3 thrust clamped to 18 N"
    assert decoded["/fpr_test/drone_command"][1][0] == 2_000_000_000 + 3 * 1000


def test_schema_is_the_msg_definition_and_type_hash_matches_rosidl(tmp_path):
    bag = tmp_path / "bag"
    _write_samples(bag)
    share = Path(get_package_share_directory("fpr_msgs")) / "msg"
    with next(bag.glob("*.mcap")).open("rb") as f:
        schemas = {s.name: s.data.decode() for s in make_reader(f).get_summary().schemas.values()}
    state = schemas["fpr_msgs/msg/State"]
    # the fields of State.msg, then its dependencies in the ros2msg concatenated format
    assert "float64[] joint_positions" in state and "bool stale" in state
    assert "MSG: geometry_msgs/Twist" in state and "MSG: std_msgs/Header" in state
    meta = (bag / "metadata.yaml").read_text()
    for name in ("State", "Configuration", "ControllerDiagnostics"):
        rosidl = json.loads((share / f"{name}.json").read_text())["type_hashes"][0]
        assert rosidl["type_name"] == f"fpr_msgs/msg/{name}"
        # `ros2 bag play` on Jazzy compares this hash with the installed type's
        assert rosidl["hash_string"] in meta


def test_bag_reader_time_order_decode_and_qos(tmp_path, fields_equal):
    bag = tmp_path / "bag"
    msgs = _write_samples(bag)
    with BagReader(bag) as r:
        assert r.topics == {t: _msgtype(m) for t, m in msgs.items()}
        assert r.message_counts == {t: 2 for t in msgs}
        stamps = [m.timestamp_ns for m in r.messages()]
        assert stamps == sorted(stamps) and len(stamps) == 2 * len(msgs)
        assert r.start_time_ns == 1_000_000_000
        got = list(r.messages(["/fpr_test/state"], start_ns=1_500_000_000))
        assert len(got) == 1 and got[0].timestamp_ns == 2_000_000_000 + 1000
        fields_equal(msgs["/fpr_test/state"], r.decode(got[0]))
        qos = r.offered_qos("/fpr_test/state")
        assert len(qos) == 1 and qos[0].depth == 7 and qos[0].reliability.name == "BEST_EFFORT"
        with pytest.raises(BagError, match="not in bag"):
            list(r.messages(["/nope"]))


def test_out_of_order_writes_are_read_in_time_order(tmp_path):
    from std_msgs.msg import String

    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/a", "std_msgs/msg/String")
        for t in (50, 10, 40, 20, 30):
            w.write("/a", t, serialize_message(String(data=str(t))))
    with BagReader(tmp_path / "b") as r:
        assert [(m.timestamp_ns, r.decode(m).data) for m in r.messages()] == [
            (t, str(t)) for t in (10, 20, 30, 40, 50)
        ]


def test_writer_errors_name_the_problem(tmp_path):
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "exists")
    with pytest.raises(BagError, match="parent directory"):
        BagWriter(tmp_path / "no" / "such" / "bag")
    w = BagWriter(tmp_path / "b", typestore=make_typestore())
    with pytest.raises(UnknownMessageTypeError, match="nopkg/msg/Nothing"):
        w.add_topic("/x", "nopkg/msg/Nothing")
    with pytest.raises(UnknownMessageTypeError, match="not a message type"):
        w.add_topic("/x", "geometry_msgs/PoseStamped")
    with pytest.raises(BagError, match="add_topic first"):
        w.write("/y", 1, b"\x00\x01\x00\x00")
    w.add_topic("/s", "fpr_msgs/msg/State")
    with pytest.raises(BagError, match="already recorded as"):
        w.add_topic("/s", "fpr_msgs/msg/Configuration")
    w.close()
    w.close()  # idempotent
    with pytest.raises(BagError, match="closed"):
        w.write("/s", 1, b"")


def test_unclosed_bag_is_reported(tmp_path):
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "half.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(BagError, match="no metadata.yaml"):
        BagReader(tmp_path / "half")


def test_messages_with_empty_sequences_are_decoded(tmp_path, fields_equal):
    # rclpy's serialized buffer is sized with Fast-CDR's estimate, which counts alignment for
    # empty sequences: a few trailing bytes that rosbags alone would reject
    from fpr_msgs.msg import Reference, State

    msgs = [Reference(trajectory_time_s=1.5), Reference(joint_accelerations=[2.0])]
    st = State(joint_positions=[0.5, 0.25, 0.125], measurement_age_s=0.75, stale=True)
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/r", "fpr_msgs/msg/Reference")
        w.add_topic("/s", "fpr_msgs/msg/State")
        for i, m in enumerate(msgs):
            w.write("/r", i, serialize_message(m))
        w.write("/s", 5, serialize_message(st))
        assert len(serialize_message(st)) > len(
            w.serialize(_decoded_state(w, st), "fpr_msgs/msg/State")
        )
    with BagReader(tmp_path / "b") as r:
        got = [r.decode(m) for m in r.messages()]
    assert got[0].trajectory_time_s == 1.5 and len(got[0].joint_accelerations) == 0
    assert list(got[1].joint_accelerations) == [2.0]
    fields_equal(st, got[2])
    # truncated data still fails
    from rosbags.serde import SerdeError

    from fpr_bringup.bag import deserialize_cdr

    with pytest.raises(SerdeError):
        deserialize_cdr(make_typestore(), serialize_message(st)[:40], "fpr_msgs/msg/State")


def _decoded_state(w: BagWriter, st: object) -> object:
    from fpr_bringup.bag import deserialize_cdr

    return deserialize_cdr(w.typestore, serialize_message(st), "fpr_msgs/msg/State")


def test_bag_chunks_are_zstd_compressed(tmp_path):
    """Issue 26, finding 11: chunks were uncompressed (104.6 MB for 94 s of flight); Jazzy's
    writer uses zstd. Every chunk is zstd now and the bag reads back."""
    from mcap.reader import make_reader

    from fpr_bringup.bag import BagReader, BagWriter, make_typestore

    ts = make_typestore()
    with BagWriter(tmp_path / "bag", typestore=ts) as w:
        w.add_topic("/x", "std_msgs/msg/String")
        data = ts.serialize_cdr(
            ts.types["std_msgs/msg/String"](data="fpr " * 50), "std_msgs/msg/String"
        )
        for i in range(2000):
            w.write("/x", i * 1000, data)
    f = next((tmp_path / "bag").glob("*.mcap"))
    with f.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert sum(c.compressed_size for c in summary.chunk_indexes) < 0.2 * sum(
        c.uncompressed_size for c in summary.chunk_indexes
    )
    r = BagReader(tmp_path / "bag")
    assert sum(1 for _ in r.messages(["/x"])) == 2000


def test_every_channel_has_its_topic_type_hash(tmp_path):
    """Issue 26, finding 11: the channels had no `topic_type_hash` (Jazzy's rosbag2_storage_mcap
    writes one beside offered_qos_profiles). Now each has the RIHS01 hash of its type: for
    fpr_msgs the one rosidl generated, for the others the one of Jazzy's definitions."""
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / "bag"
    _write_samples(bag)
    share = Path(get_package_share_directory("fpr_msgs")) / "msg"
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    with next(bag.glob("*.mcap")).open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.channels
    for ch in summary.channels.values():
        msgtype = summary.schemas[ch.schema_id].name
        assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}, ch.metadata
        got = ch.metadata["topic_type_hash"]
        assert got.startswith("RIHS01_") and len(got) == 7 + 64, got
        pkg, _, name = msgtype.split("/")
        if pkg == "fpr_msgs":
            rosidl = json.loads((share / f"{name}.json").read_text())["type_hashes"][0]
            assert got == rosidl["hash_string"], msgtype
        else:
            assert got == jazzy.hash_rihs01(msgtype), msgtype
