"""The PX4 process helpers (px4_process.py) without PX4: a tarball is unpacked to its bin/px4,
one without it is refused by name, a command goes to its client, and stop() ends a process that
ignores SIGTERM (as PX4 does while it waits for a simulator)."""

from __future__ import annotations

import subprocess
import sys
import tarfile
import time

import pytest

from fpr_mavlink_bridge import px4_process


def _tarball(tmp_path, members):
    src = tmp_path / "src"
    for m in members:
        (src / m).parent.mkdir(parents=True, exist_ok=True)
        (src / m).write_text("#!/bin/sh\n")
    tar_path = tmp_path / "px4-sitl.tar.xz"
    with tarfile.open(tar_path, "w:xz") as tar:
        tar.add(src, arcname="px4-sitl")
    return tar_path


def test_unpack_finds_bin_px4_and_refuses_a_tarball_without_it(tmp_path):
    root = px4_process.unpack(
        _tarball(tmp_path, ["bin/px4", "etc/init.d-posix/rcS"]), tmp_path / "a"
    )
    assert (root / "bin" / "px4").is_file() and (root / "etc").is_dir()
    assert px4_process.unpack(root, tmp_path / "b") == root  # a directory is taken as it is
    bad = tmp_path / "bad"
    bad.mkdir()
    with pytest.raises(FileNotFoundError, match="no bin/px4 inside"):
        px4_process.unpack(_tarball(bad, ["etc/x"]), bad / "out")


def test_command_goes_to_its_client_for_the_instance(tmp_path):
    argv = px4_process.command_line(tmp_path, 3, ["param", "set", "MPC_XY_P", "0.9"])
    assert argv == [
        str(tmp_path / "bin" / "px4-param"),
        "--instance",
        "3",
        "set",
        "MPC_XY_P",
        "0.9",
    ]


def test_stop_kills_a_process_that_ignores_sigterm():
    code = (
        "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
        "print(1, flush=True); time.sleep(60)"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "1"  # SIGTERM is ignored from here on
    t0 = time.monotonic()
    px4_process.stop(p)
    assert p.poll() is not None and p.returncode < 0
    assert time.monotonic() - t0 < 20.0
    px4_process.stop(p)  # an ended process: nothing
    px4_process.stop(None)
