"""Issue 26: the director's abort before any drone was armed, with no part of the graph there at
all. Before, it sent AUTO.LAND and a disarm to each relay that was never armed, and its shutdown
took about 2 minutes (each call waited out its timeout: 20 s per relay's state, 5 s per
AUTO.LAND, 10 s per disarm). Now it asks no relay to land or disarm, and leaves in seconds."""

from __future__ import annotations

import os
import subprocess
import time

import pytest

from fpr_bringup.runner import executable_path

GRAPH = os.path.join(os.path.dirname(__file__), "..", "..", "config", "graph", "flight.yaml")

pytestmark = pytest.mark.slow


def test_an_abort_before_arming_lands_and_disarms_no_one_and_ends_in_seconds():
    cmd = [str(executable_path("fpr_bringup", "fpr_director")), "--ros-args"]
    cmd += ["-p", f"graph:={os.path.abspath(GRAPH)}", "-p", "step_timeout_s:=3.0"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, aborted_at = [], None
    try:
        for line in p.stdout:
            lines.append(line)
            if "FLIGHT ABORTED" in line and aborted_at is None:
                aborted_at = time.monotonic()
        p.wait(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    shutdown_s = time.monotonic() - aborted_at if aborted_at is not None else None
    print(f"shutdown after the abort: {shutdown_s} s")
    out = "".join(lines)
    assert aborted_at is not None and p.returncode == 1, (p.returncode, out)
    assert "landing: no drone armed" in out, out
    assert "AUTO.LAND" not in out and "disarm" not in out, out
    # what remains: each managed node's get_state asked once (2 s when it is not there)
    assert shutdown_s < 30.0, (shutdown_s, out)
