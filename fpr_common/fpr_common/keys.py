"""Unknown keys are refused, never ignored: one check for every YAML file and option the project
reads (graph, params files, trajectories, realism profiles, `--set` variables), naming the
file, the key's path and the closest valid key. Pure: no rclpy."""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path


class UnknownKeyError(ValueError):
    """A key that nothing reads; the message names the file, the key's path and a suggestion."""


def closest(key: str, valid: Iterable[str]) -> str | None:
    """The valid key most like `key` (difflib ratio >= 0.6), or None."""
    m = difflib.get_close_matches(str(key), [str(v) for v in valid], n=1, cutoff=0.6)
    return m[0] if m else None


def unknown_key_message(key: str, valid: Iterable[str], where: str = "", file=None) -> str:
    valid = sorted(str(v) for v in valid)
    path = f"{where}.{key}" if where else str(key)
    near = closest(key, valid)
    hint = f"did you mean {near!r}?" if near else f"valid keys: {', '.join(valid)}"
    return f"{str(file) + ': ' if file else ''}{path}: unknown key ({hint})"


def check_keys(mapping, valid: Iterable[str], where: str = "", file: str | Path | None = None):
    """Raise UnknownKeyError for the first key of mapping not in valid."""
    valid = set(valid)
    for key in mapping:
        if key not in valid:
            raise UnknownKeyError(unknown_key_message(key, valid, where, file))
