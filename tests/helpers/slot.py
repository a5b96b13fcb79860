"""Per-run slots on a shared machine: a test run claims a free slot (a lock file held for the
life of the pytest process), and derives its ROS_DOMAIN_ID and ports from it.

A slot derived from the process id alone collided between parallel runs (two runs of one
machine shared a domain and one director landed the other's drones); a held lock cannot.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

SLOTS = 200  # ROS_DOMAIN_ID 10..209: FastDDS takes 0..232; 0 (everybody's) and 1..9 stay free
DOMAIN_BASE = 10
_held: list[int] = []  # open lock files: a slot is ours while its descriptor lives


def _lock_dir() -> Path:
    d = Path(tempfile.gettempdir()) / "fpr_test_slots"
    d.mkdir(exist_ok=True)
    return d


def claim_slot(start: int) -> int:
    """The first free slot from `start` on (mod SLOTS), held until this process exits."""
    d = _lock_dir()
    for i in range(SLOTS):
        slot = (start + i) % SLOTS
        fd = os.open(d / f"{slot}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held.append(fd)
        return slot
    raise RuntimeError(f"all {SLOTS} test slots in {d} are held by other runs")


def run_slot() -> int:
    """This run's slot (conftest.py claims it; FPR_TEST_SLOT carries it to child processes)."""
    return int(os.environ.get("FPR_TEST_SLOT", os.getpid() % SLOTS))


def extra_domain_id() -> int:
    """Another ROS_DOMAIN_ID for this run (two graphs kept apart), claimed like the first."""
    return DOMAIN_BASE + claim_slot(run_slot() + SLOTS // 2)
