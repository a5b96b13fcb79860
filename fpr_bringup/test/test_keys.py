"""MAVLink 2 signing keys of a flight (issue 26, "Senders"): one fresh key per drone and flight in
the output folder, mode 0600; a user's key file checked, never made."""

from __future__ import annotations

import stat

import pytest

from fpr_bringup.graph import load_graph
from fpr_bringup.keys import SigningKeyError, key_files, prepare_signing_keys


def test_the_flight_graph_signs_every_link_with_a_fresh_key_per_drone(tmp_path):
    graph = load_graph("flight", {"output": str(tmp_path / "out")})
    files = key_files(graph)
    assert files == [tmp_path / "out" / "keys" / f"drone{k}.key" for k in (1, 2, 3)]
    made = prepare_signing_keys(graph)
    assert made == files
    keys = [f.read_bytes() for f in files]
    assert all(len(k) == 32 for k in keys) and len(set(keys)) == 3
    assert all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in files)
    # each relay and the simulator name the same file for drone k
    relays = {
        n.name: n.parameters["signing_key_file"] for n in graph.nodes if n.drone_index is not None
    }
    sim = next(n for n in graph.nodes if n.name == "fpr_sim")
    assert sim.parameters["mavlink_signing_key_file"] == str(tmp_path / "out/keys/drone{k}.key")
    assert set(relays.values()) == {str(tmp_path / "out/keys/drone{k}.key")}
    # a second start of the same flight (a restarted node) keeps the keys
    assert prepare_signing_keys(graph) == []
    assert [f.read_bytes() for f in files] == keys
    # a second flight gets new ones
    other = load_graph("flight", {"output": str(tmp_path / "out2")})
    prepare_signing_keys(other)
    assert not set(keys) & {f.read_bytes() for f in key_files(other)}


def test_signing_off_and_a_users_key_file(tmp_path):
    off = load_graph("flight", {"output": str(tmp_path / "out"), "mavlink_signing_key": ""})
    assert key_files(off) == [] and prepare_signing_keys(off) == []
    mine = tmp_path / "etc" / "drone{k}.key"
    graph = load_graph(
        "flight", {"output": str(tmp_path / "out"), "mavlink_signing_key": str(mine)}
    )
    with pytest.raises(SigningKeyError, match=r"drone1\.key: cannot read it"):
        prepare_signing_keys(graph)  # never made outside the output folder
    mine.parent.mkdir()
    for k in (1, 2, 3):
        (mine.parent / f"drone{k}.key").write_bytes(bytes(32))
        (mine.parent / f"drone{k}.key").chmod(0o644)
    with pytest.raises(SigningKeyError, match="readable by others .*chmod 600"):
        prepare_signing_keys(graph)
    for k in (1, 2, 3):
        (mine.parent / f"drone{k}.key").chmod(0o600)
    assert prepare_signing_keys(graph) == []


def test_signing_off_reaches_the_nodes_as_an_empty_key_file(tmp_path):
    """`--set mavlink_signing_key=` gave `-p signing_key_file:=`, which rcl refuses to parse (every
    relay died at its start); the empty string is passed as ''."""
    import rclpy
    from rclpy.node import Node

    off = load_graph("flight", {"output": str(tmp_path / "out"), "mavlink_signing_key": ""})
    relay = next(n for n in off.nodes if n.drone_index == 0)
    args = relay.ros_args()
    assert "signing_key_file:=''" in args
    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", "-p", "signing_key_file:=''"], context=ctx)
    try:
        node = Node("keys_probe", context=ctx)
        assert node.declare_parameter("signing_key_file", "x").value == ""
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
