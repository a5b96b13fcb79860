"""PX4 SITL instance numbers claimed atomically by concurrent test runs
(tests/helpers/px4_instances.py): a lock file per instance, and its ports free. No PX4 needed."""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
from pathlib import Path

from tests.helpers import px4_instances

REPO = Path(__file__).resolve().parents[1]


def _claim_in_another_process(first: int, last: int, n: int) -> str:
    """What another test run gets for claim(n, first, last): its base, or None."""
    code = textwrap.dedent(f"""
        from tests.helpers import px4_instances
        c = px4_instances.claim({n}, first={first}, last={last})
        print(None if c is None else c.base)
    """)
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_claimed_instances_are_nobody_elses_until_released():
    a = px4_instances.claim(3)
    assert a is not None, "no three free instances on this machine"
    try:
        b = px4_instances.claim(3)  # a second flight of the same run: other instances
        try:
            assert b is None or not set(a.instances) & set(b.instances), (a.base, b.base)
        finally:
            if b is not None:
                b.release()
        # another run (another process) cannot have them: it waits, it does not race
        assert _claim_in_another_process(a.base, a.base + 2, 3) == "None"
    finally:
        a.release()
    assert _claim_in_another_process(a.base, a.base + 2, 3) == str(a.base)


def test_an_instance_whose_port_is_taken_is_not_claimed():
    c = px4_instances.claim(1, first=1)
    assert c is not None
    i = c.base
    c.release()
    # a PX4 started without the locks (by hand, or by an older checkout) holds its GCS port
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 18570 + i))
        assert px4_instances.claim(1, first=i, last=i) is None
    again = px4_instances.claim(1, first=i, last=i)
    assert again is not None and again.base == i
    again.release()


def test_bad_ranges_are_refused():
    for args in ((0,), (3, -1), (3, 0, 10)):
        try:
            px4_instances.claim(*args)
        except ValueError as exc:
            assert "claim(" in str(exc)
        else:
            raise AssertionError(f"claim{args} accepted")
