"""MAVLink 2 signing keys of a flight (no rclpy).

The graph's nodes name their key file in a parameter (KEY_PARAMETERS); "{k}" in it stands for
the drone's number (1-based), so that each drone has its own key. Before a graph starts,
prepare_signing_keys() makes every missing key file that lies inside the flight's output folder:
32 random bytes, mode 0600, a fresh key per drone and flight. A key file elsewhere (one a user
made and set on the PX4, kept outside the repository) must exist, be 32 raw bytes or 64 hex
digits, and be readable by its owner only.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

#: parameters holding a MAVLink 2 signing key file: the relay's and the simulator's
KEY_PARAMETERS = ("signing_key_file", "mavlink_signing_key_file")
KEY_BYTES = 32


class SigningKeyError(ValueError):
    """A signing key file cannot be used; the message names it."""


def key_file_for(pattern: str, drone_number: int) -> str:
    """Drone `drone_number`'s (1-based) key file of a parameter value ("{k}": its number)."""
    return pattern.replace("{k}", str(drone_number))


def key_files(graph) -> list[Path]:
    """Every key file the graph's nodes read, each once, in order."""
    n = sum(1 for node in graph.nodes if node.drone_index is not None)
    out: list[Path] = []
    for node in graph.nodes:
        for name in KEY_PARAMETERS:
            pattern = str(node.parameters.get(name) or "")
            if not pattern:
                continue
            if node.drone_index is not None:
                numbers = [node.drone_index + 1]
            else:  # the simulator: one emulated PX4 per drone
                numbers = list(range(1, max(n, 1) + 1)) if "{k}" in pattern else [1]
            for k in numbers:
                p = Path(key_file_for(pattern, k))
                if p not in out:
                    out.append(p)
    return out


def write_new_key(path: Path) -> None:
    """32 random bytes to `path`, created with mode 0600 (never over an existing file)."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(secrets.token_bytes(KEY_BYTES))


def check_key_file(path: Path) -> None:
    """A user's key file: present, its owner's only (no group/other bits)."""
    try:
        st = path.stat()
    except OSError as exc:
        raise SigningKeyError(
            f"MAVLink signing key {path}: cannot read it ({exc.strerror})"
        ) from exc
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningKeyError(
            f"MAVLink signing key {path}: readable by others (mode {st.st_mode & 0o777:o}); "
            f"chmod 600 {path}"
        )


def prepare_signing_keys(graph) -> list[Path]:
    """Make the missing key files inside the graph's output folder, check the others; the key
    files made."""
    output = Path(str(graph.variables.get("output", "out/flight"))).resolve()
    made = []
    for path in key_files(graph):
        inside = output == path.resolve() or output in path.resolve().parents
        if inside and not path.exists():
            write_new_key(path)
            made.append(path)
        else:
            check_key_file(path)
    return made
