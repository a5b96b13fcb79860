"""PX4 SITL instance numbers for the tests, claimed atomically across concurrent test runs on one
machine: one lock file per instance (flock, held until released or the claiming process exits),
and the instance's ports checked free as well (a PX4 run by hand, or by a run without these
locks). Checking the ports alone raced: two sessions found the same instance free and the
second PX4 failed to start ("ports in use: 14580, 18570").

PX4's instance I uses the simulator link TCP 4560 + I and UDP 14540 + I, 14580 + I, 18570 + I,
14280 + I;
its start-up script sends the onboard link of every instance above 9 to the same port, so
instances are 0..9.
"""

from __future__ import annotations

import fcntl
import os
import socket
import tempfile
from pathlib import Path

LAST_INSTANCE = 9


def _lock_dir() -> Path:
    d = Path(tempfile.gettempdir()) / "fpr_px4_instances"
    d.mkdir(exist_ok=True)
    return d


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def ports_free(instance: int) -> bool:
    """Every port of PX4 instance `instance` can be bound on loopback now."""
    udp = (14540 + instance, 14580 + instance, 18570 + instance, 14280 + instance)
    return _port_free(4560 + instance, socket.SOCK_STREAM) and all(
        _port_free(p, socket.SOCK_DGRAM) for p in udp
    )


class Claim:
    """Instances base .. base + n - 1, ours until release() (or this process exits)."""

    def __init__(self, base: int, fds: list[int]) -> None:
        self.base = base
        self.instances = list(range(base, base + len(fds)))
        self._fds = fds

    def release(self) -> None:
        for fd in self._fds:
            os.close(fd)  # closing the descriptor drops its flock
        self._fds = []

    def __enter__(self) -> Claim:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _lock(instance: int) -> int | None:
    fd = os.open(_lock_dir() / f"{instance}.lock", os.O_CREAT | os.O_RDWR, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def claim(n: int, first: int = 0, last: int = LAST_INSTANCE) -> Claim | None:
    """The lowest base b in [first, last - n + 1] whose n instances b .. b + n - 1 are neither
    claimed by another process nor on ports in use, claimed for us; None when there is none."""
    if n < 1 or first < 0 or last > LAST_INSTANCE:
        raise ValueError(f"claim({n}, {first}, {last}): n >= 1 and 0 <= first, last <= 9")
    for b in range(first, last - n + 2):
        fds: list[int] = []
        for i in range(b, b + n):
            fd = _lock(i)
            if fd is None or not ports_free(i):
                if fd is not None:
                    os.close(fd)
                break
            fds.append(fd)
        if len(fds) == n:
            return Claim(b, fds)
        for fd in fds:
            os.close(fd)
    return None
