"""PX4 SITL processes: unpack a px4-sitl build, start an instance, run its shell commands, stop
it by its PID. Shared by the simulator's PX4 backend (fpr_sim.autopilots.px4_sitl) and the
relay's tests against real PX4 (fpr_mavlink_bridge/test/px4_sitl.py), which must run on the
relay's own install (no fpr_sim). Standard library only, no rclpy.

Instance I runs `bin/px4 -d -i I -w <workdir> etc/` (PX4's posix start-up script, its ports
offset by I) in its own session; its console goes to a log file.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import tarfile
from pathlib import Path


def unpack(source: Path, into: Path) -> Path:
    """The px4-sitl directory (bin/px4, etc/): `source` itself, or the tarball unpacked under
    `into`. FileNotFoundError when the tarball holds no bin/px4."""
    if source.is_dir():
        return source.resolve()
    into.mkdir(parents=True, exist_ok=True)
    with tarfile.open(source) as tar:
        tar.extractall(into, filter="tar")
    found = sorted(p.parents[1] for p in into.rglob("bin/px4"))
    if not found:
        raise FileNotFoundError(f"{source}: no bin/px4 inside")
    return found[0].resolve()


def port_free(port: int, kind: int = socket.SOCK_DGRAM) -> bool:
    """Nothing is bound to 127.0.0.1:port (UDP, or TCP with kind SOCK_STREAM)."""
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def start(root: Path, instance: int, workdir: Path, log_path: Path, env: dict) -> subprocess.Popen:
    """PX4 instance `instance` of the build at `root`, working in `workdir` (made), its console
    in `log_path`, with environment `env` (PX4_SIM_MODEL, PX4_PARAM_*), in a session of its own."""
    workdir.mkdir(parents=True, exist_ok=True)
    with open(log_path, "wb") as log:
        return subprocess.Popen(
            [
                str(root / "bin" / "px4"),
                "-d",
                "-i",
                str(instance),
                "-w",
                str(workdir.resolve()),
                str(root / "etc"),
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )


def command_line(root: Path, instance: int, words: list[str]) -> list[str]:
    """A PX4 shell command (e.g. ["param", "set", "MPC_XY_P", "1.0"]) as the argv of its
    client, bin/px4-<command>, addressed to instance `instance`."""
    return [str(root / "bin" / f"px4-{words[0]}"), "--instance", str(instance)] + words[1:]


def run_command(root: Path, instance: int, words: list[str], cwd: Path) -> None:
    """Run a PX4 shell command on the running instance and wait for it (10 s at most);
    RuntimeError with its output when it fails."""
    out = subprocess.run(
        command_line(root, instance, words),
        capture_output=True,
        text=True,
        timeout=10,
        cwd=cwd,
    )
    if out.returncode != 0:
        raise RuntimeError(f"px4-{' '.join(words)}: {out.stdout}{out.stderr}")


def stop(proc: subprocess.Popen | None) -> None:
    """Stop a PX4 process by its PID: SIGTERM, then SIGKILL after 5 s (PX4 ignores SIGTERM while
    it waits for a simulator). Nothing when it has ended already."""
    if proc is None or proc.poll() is not None:
        return
    os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5.0)
