"""Run ROS 2 nodes or scripts as separate processes from tests, with the test's environment."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def child_env(**extra: str) -> dict[str, str]:
    """Environment for a child process: this process's (same ROS_DOMAIN_ID), plus `extra`."""
    env = dict(os.environ)
    env.update(extra)
    return env


def ros_args(exe: str | Path, *params: str) -> list[str]:
    """The command line of a node's executable with `params` ("name:=value") as -p arguments."""
    return [str(exe), "--ros-args", *(a for p in params for a in ("-p", p))]


def spawn_python(code_or_args: list[str], **extra: str) -> subprocess.Popen:
    """Start `python <args>` with the test's environment; stdout/stderr captured as text."""
    return subprocess.Popen(
        [sys.executable, *code_or_args],
        env=child_env(**extra),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO_ROOT,
    )
