"""Real PX4 software-in-the-loop instances for the `px4_sitl` tests.

PX4 is found from $FPR_PX4_SITL (a directory holding bin/px4 and etc/, or a px4-sitl tarball),
else from ../shared/px4-sitl/px4-sitl.tar.xz beside the repository. Each instance runs in its own
working directory on its own instance number I (MAVLink: onboard link PX4 udp 14580 + I -> 14540
+ I, GCS link udp 18570 + I, system id 1 + I) and is stopped by its PID. The numbers are claimed
with a lock file each (tests/helpers/px4_instances.py) among those whose ports are free, so two
test runs on one machine do not meet.
"""

from __future__ import annotations

import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from fpr_mavlink_bridge import px4_process
from fpr_mavlink_bridge.px4_process import unpack  # noqa: F401  (conftest takes it from here)
from tests.helpers import px4_instances

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_TARBALL = REPO_ROOT.parent / "shared" / "px4-sitl" / "px4-sitl.tar.xz"
ENV_VAR = "FPR_PX4_SITL"
READY_TEXT = "Ready for takeoff!"


def find_px4() -> tuple[Path | None, str]:
    """(a directory with bin/px4 or a tarball, or None; where it came from / why absent)."""
    given = os.environ.get(ENV_VAR, "")
    if given:
        p = Path(given)
        if (p / "bin" / "px4").is_file() or p.is_file():
            return p, f"${ENV_VAR}={p}"
        return None, f"${ENV_VAR}={p} holds neither bin/px4 nor a tarball"
    if DEFAULT_TARBALL.is_file():
        return DEFAULT_TARBALL, str(DEFAULT_TARBALL)
    return None, f"no ${ENV_VAR} and no {DEFAULT_TARBALL}"


@dataclass
class Px4Instance:
    """One running PX4: instance number, working dir, process; MAVLink addresses."""

    root: Path
    instance: int
    workdir: Path
    proc: subprocess.Popen | None = None

    @property
    def system_id(self) -> int:
        return 1 + self.instance

    @property
    def onboard_listen(self) -> str:
        """Where the relay listens (PX4 sends its onboard link to 14540 + I)."""
        return f"udpin:127.0.0.1:{14540 + self.instance}"

    @property
    def gcs_address(self) -> str:
        """PX4's GCS link; it answers whoever sends to it."""
        return f"udpout:127.0.0.1:{18570 + self.instance}"

    @property
    def log_path(self) -> Path:
        return self.workdir / "px4.log"

    def start(self, model: str = "sihsim_quadx") -> None:
        env = dict(os.environ, PX4_SIM_MODEL=model)
        self.proc = px4_process.start(self.root, self.instance, self.workdir, self.log_path, env)

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def wait_ready(self, timeout_s: float = 40.0, text: str = READY_TEXT) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log():
                return
            if self.proc is not None and self.proc.poll() is not None:
                break
            time.sleep(0.1)
        tail = self.log()[-2000:]
        raise RuntimeError(f"PX4 instance {self.instance} not ready in {timeout_s} s:\n{tail}")

    def param_set(self, name: str, value: float | int) -> None:
        """Set a parameter with PX4's own px4-param client (while it runs)."""
        px4_process.run_command(
            self.root, self.instance, ["param", "set", name, str(value)], self.workdir
        )

    def stop(self) -> None:
        px4_process.stop(self.proc)


class Px4Launcher:
    """Starts instances for one test and stops every one of them at the end (by PID)."""

    def __init__(self, root: Path, base_dir: Path) -> None:
        self.root = root
        self.base_dir = base_dir
        self.instances: list[Px4Instance] = []
        self._claims: list[px4_instances.Claim] = []

    def _free_instance(self, wait_s: float = 120.0) -> int:
        # 1..9: PX4's start-up script sends the onboard link of every instance above 9 to the
        # same port 14549; 0 is left to PX4 run by hand. Other runs may hold all for a while.
        deadline = time.monotonic() + wait_s
        while (c := px4_instances.claim(1, first=1)) is None:
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"no PX4 instance number free in 1..9 for {wait_s:.0f} s (claimed by other "
                    "runs, or ports 4560+I, 14540+I, 14580+I, 18570+I in use)"
                )
            time.sleep(1.0)
        self._claims.append(c)
        return c.base

    def start(self, count: int = 1, params: dict[str, float] | None = None) -> list[Px4Instance]:
        """Start `count` instances at once; wait until each is ready, then set `params`."""
        new = []
        for _ in range(count):
            n = self._free_instance()
            inst = Px4Instance(self.root, n, self.base_dir / f"px4_{n}")
            self.instances.append(inst)
            inst.start()
            new.append(inst)
        for inst in new:
            inst.wait_ready()
            for name, value in (params or {}).items():
                inst.param_set(name, value)
        return new

    def restart(self, inst: Px4Instance) -> None:
        """Stop and start again in the same working dir (parameters kept): for parameters PX4
        reads at start only (EKF2's sensor selection). Ready when the start-up script ends (no
        'Ready for takeoff!' without an aiding source yet)."""
        px4_process.run_command(self.root, inst.instance, ["param", "save"], inst.workdir)
        inst.stop()
        inst.start()
        inst.wait_ready(text="Startup script returned successfully")

    def stop_all(self) -> None:
        for inst in self.instances:
            inst.stop()
        for c in self._claims:
            c.release()
        self._claims = []
