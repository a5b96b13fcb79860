"""Real PX4 software-in-the-loop instances for the `px4_sitl` tests.

PX4 is found from $FPR_PX4_SITL (a directory holding bin/px4 and etc/, or a px4-sitl tarball),
else from ../shared/px4-sitl/px4-sitl.tar.xz beside the repository. Each instance runs in its own
working directory on its own instance number I (MAVLink: onboard link PX4 udp 14580 + I -> 14540
+ I, GCS link udp 18570 + I, system id 1 + I) and is stopped by its PID. The numbers are picked
among those whose ports are free, so two test runs on one machine do not meet.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import tarfile
import time
from dataclasses import dataclass
from pathlib import Path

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


def unpack(source: Path, into: Path) -> Path:
    """The px4-sitl directory (bin/px4, etc/): `source` itself, or the tarball unpacked."""
    if source.is_dir():
        return source.resolve()
    with tarfile.open(source) as tar:
        tar.extractall(into, filter="tar")
    found = [p.parents[1] for p in into.rglob("bin/px4")]
    if not found:
        raise FileNotFoundError(f"{source}: no bin/px4 inside")
    return found[0].resolve()


def _ports(instance: int) -> tuple[int, ...]:
    return (14540 + instance, 14580 + instance, 18570 + instance, 14280 + instance)


def _port_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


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
        self.workdir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, PX4_SIM_MODEL=model)
        log = open(self.log_path, "wb")  # noqa: SIM115 - owned by the process
        self.proc = subprocess.Popen(
            [
                str(self.root / "bin" / "px4"),
                "-d",
                "-i",
                str(self.instance),
                "-w",
                str(self.workdir),
                str(self.root / "etc"),
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
        log.close()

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
        out = subprocess.run(
            [str(self.root / "bin" / "px4-param"), "--instance", str(self.instance), "set"]
            + [name, str(value)],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=self.workdir,
        )
        if out.returncode != 0:
            raise RuntimeError(f"px4-param set {name} {value}: {out.stdout}{out.stderr}")

    def stop(self) -> None:
        p = self.proc
        if p is None or p.poll() is not None:
            return
        os.kill(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            os.kill(p.pid, signal.SIGKILL)  # PX4 ignores SIGTERM while it waits for a simulator
            p.wait(timeout=5.0)


class Px4Launcher:
    """Starts instances for one test and stops every one of them at the end (by PID)."""

    def __init__(self, root: Path, base_dir: Path) -> None:
        self.root = root
        self.base_dir = base_dir
        self.instances: list[Px4Instance] = []

    def _free_instance(self) -> int:
        used = {i.instance for i in self.instances}
        # 1..9: PX4's start-up script sends the onboard link of every instance above 9 to the
        # same port 14549; 0 is left to PX4 run by hand
        for n in range(1, 10):
            if n not in used and all(_port_free(p) for p in _ports(n)):
                return n
        raise RuntimeError("no free PX4 instance number (ports 14540+I, 14580+I, 18570+I)")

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
        out = subprocess.run(
            [str(self.root / "bin" / "px4-param"), "--instance", str(inst.instance), "save"],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=inst.workdir,
        )
        if out.returncode != 0:
            raise RuntimeError(f"px4-param save: {out.stdout}{out.stderr}")
        inst.stop()
        inst.start()
        inst.wait_ready(text="Startup script returned successfully")

    def stop_all(self) -> None:
        for inst in self.instances:
            inst.stop()
