"""A serial line for the relay's tests: a pseudo-terminal whose far end is bridged to a UDP
autopilot (fpr_mavlink_bridge.fake_px4.FakePx4), like a telemetry radio or mavlink-router.

The relay opens `path`, a symlink to the pty's slave (as udev's /dev/serial/by-id names point at
/dev/ttyUSB<n>). unplug() closes the pty and removes the symlink, as pulling a USB adapter does;
plug() makes a new pty behind the same name. Bytes from the relay are cut into whole MAVLink
frames (one datagram each, as FakePx4 expects); datagrams from FakePx4 are written as they are.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import tty
from pathlib import Path

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402


class PtySerialBridge:
    def __init__(self, autopilot_address: str, path: Path) -> None:
        host, port = autopilot_address.rsplit(":", 1)
        self.target = (host, int(port))
        self.path = Path(path)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self._parser = mavutil.mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pty_bridge", daemon=True)
        self.frames_from_relay = 0

    def __enter__(self) -> PtySerialBridge:
        self.plug()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.unplug()
        self.sock.close()

    @property
    def connection(self) -> str:
        """The relay's `connection` parameter for this line."""
        return f"{self.path}:921600"

    def plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: a byte pipe like a UART
        with self._lock:
            self._master, self._slave = master, slave
            self._parser = mavutil.mavlink.MAVLink(None)
            self._parser.robust_parsing = True
        tmp = self.path.with_name(self.path.name + ".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(slave))
        tmp.replace(self.path)

    def unplug(self) -> None:
        self.path.unlink(missing_ok=True)
        with self._lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    os.close(fd)
            self._master = self._slave = None

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                master = self._master
            fds = [self.sock] + ([master] if master is not None else [])
            try:
                ready, _, _ = select.select(fds, [], [], 0.005)
            except (OSError, ValueError):  # unplugged while waiting
                continue
            with self._lock:
                if master != self._master:
                    continue
                if self.sock in ready:
                    data = self.sock.recv(65535)
                    if master is not None:
                        try:
                            os.write(master, data)
                        except OSError:
                            pass
                if master is not None and master in ready:
                    try:
                        data = os.read(master, 4096)
                    except OSError:
                        continue
                    for m in self._parser.parse_buffer(data) or []:
                        if m.get_type() != "BAD_DATA":
                            self.frames_from_relay += 1
                            self.sock.sendto(m.get_msgbuf(), self.target)
