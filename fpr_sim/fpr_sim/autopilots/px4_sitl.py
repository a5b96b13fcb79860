"""Real PX4 SITL behind the autopilot interface: one PX4 process per drone, in lockstep with MuJoCo
through PX4's `simulator_mavlink` module (no rclpy).

Protocol, as PX4's src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp implements it
(PX4-Autopilot main, read for this module; the bundle's build is v1.17.0-alpha1):

- With airframe 10016 `none_iris` (PX4_SIM_MODEL=none_iris) the start-up script runs
  `simulator_mavlink start -c 4560+I` (etc/init.d-posix/px4-rc.mavlinksim): PX4 *connects* over
  TCP to the simulator, which listens on 127.0.0.1:4560 + I (instance I). PX4 retries every
  0.5 ms until the simulator accepts, and ignores SIGTERM meanwhile (we then SIGKILL it).
- HIL_SENSOR with id 0 sets PX4's clock (`px4_clock_settime(CLOCK_MONOTONIC, time_usec)`) and
  advances its lockstep scheduler by one step: PX4's time is the simulator's. Its
  `fields_updated` bits select what is taken (SimulatorMavlink.hpp, enum SensorSource): accel
  0b111, gyro 0b111000, mag 0b111000000, baro 0b1101000000000 (abs_pressure, pressure_alt,
  temperature; all three bits must be set). Units: m/s^2 (specific force), rad/s, gauss, hPa, m,
  degC, body FRD axes.
- PX4 answers each step, once its modules (EKF2, logger) have finished it
  (`px4_lockstep_wait_for_components`), with HIL_ACTUATOR_CONTROLS stamped with its clock:
  `controls[i]` = actuator_outputs_sim output i, motors scaled to [0, 1] by pwm_out_sim (PWMSim.cpp:
  (pwm - PWM_MIN) / (PWM_MAX - PWM_MIN)), all 0 while disarmed; `mode` has bit 128 when armed.
  It sends nothing before its first actuator output, so the simulator waits for an answer only
  once one has come (as Gazebo Classic's mavlink plugin does).
- IMU_INTEG_RATE is 250 Hz in SITL (px4-rc.simulator): the simulator sends HIL_SENSOR at 250 Hz,
  which is fpr_sim's inner-loop rate. HIL_GPS is not sent: EKF2 takes position, height and yaw
  from the external vision the relay forwards (config/params/px4_sitl.yaml: EKF2_GPS_CTRL 0,
  SYS_HAS_GPS 0).

Motor model: PX4 output u_j of motor j (PWM_MAIN_FUNCj = Motor j, CA_ROTORj placed on our rotor
j) gives thrust (max_thrust_n / 4) rel(u_j), rel the shared thrust curve (thrust_curve.yaml, the
one the relay converts newtons with); the MuJoCo rotor actuators add the motor lag and the
ctrlrange limit (mjcf.py).

Sensors (sensor_values): the drone body's CoM; accelerometer = specific force R^T (dv/dt - g)
with dv/dt the CoM velocity differenced over the HIL period (what an IMU's integrated sample
gives), gyroscope = body rates, magnetometer = a fixed Earth field (world north = ENU +y) in body
axes, barometer = the ISA pressure at the CoM's height; each with the realism profile's `imu`
noise (1 sigma per sample) and constant biases drawn per drone from the seed.
"""

from __future__ import annotations

import math
import os
import select
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import yaml

from fpr_mavlink_bridge import px4_process
from fpr_model.description import resolve_config_path
from fpr_sim.autopilot import ConfigError

if TYPE_CHECKING:
    from fpr_sim.core import Simulator

#: environment variable naming a PX4 SITL build (a directory with bin/px4 and etc/, or a tarball)
ENV_VAR = "FPR_PX4_SITL"
#: SimulatorMavlink.hpp, enum SensorSource
FIELDS_ACCEL = 0b111
FIELDS_GYRO = 0b111000
FIELDS_MAG = 0b111000000
FIELDS_BARO = 0b1101000000000
FIELDS_ALL = FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO
#: HIL_ACTUATOR_CONTROLS.mode bit PX4 sets when armed (SimulatorMavlink.cpp, mode_flag_armed)
MODE_FLAG_ARMED = 128
#: Earth field [gauss] in NED (a mid-latitude field, inclination ~64 deg; declination 0 so that
#: the magnetometer's north is the world's +y, the north of the vision the relay forwards)
EARTH_FIELD_NED_GAUSS = (0.21, 0.0, 0.43)
SEA_LEVEL_HPA = 1013.25
TEMPERATURE_C = 20.0


#: PX4 shell commands run once each instance's start-up script has finished ({onboard}: its
#: onboard UDP port). HEARTBEAT at 10 Hz of PX4's (simulated) time: the relay's link monitor
#: runs on the wall clock (DEGRADED after 1.5 s without one) and a lockstep flight on these
#: cores runs slower than real time; 1 Hz would leave the link DEGRADED below 0.67x.
AFTER_START_COMMANDS = ("mavlink stream -u {onboard} -s HEARTBEAT -r 10",)
START_DONE_TEXT = "Startup script returned"


class Px4SitlError(RuntimeError):
    """PX4 SITL could not be found, started or kept in lockstep; the message says why."""


# --------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class ImuNoise:
    """The realism profile's `imu` block: per-sample noise (1 sigma) and the spread (1 sigma) of
    each drone's constant bias. Units m/s^2, rad/s, gauss, m of barometric height."""

    accel_noise_m_s2: float = 0.0
    accel_bias_m_s2: float = 0.0
    gyro_noise_rad_s: float = 0.0
    gyro_bias_rad_s: float = 0.0
    mag_noise_gauss: float = 0.0
    baro_noise_m: float = 0.0


@dataclass(frozen=True)
class Px4SitlConfig:
    """Where PX4 is and how each instance is run."""

    root: Path  # the px4-sitl directory: bin/px4, etc/
    output_dir: Path  # the flight's output: px4/wd_<k>/ working dirs, logs/px4_<k>.log
    airframe: str = "none_iris"
    parameters: dict[str, float] = field(default_factory=dict)
    instance_base: int = 0  # drone k (1-based) runs PX4 instance instance_base + k - 1
    connect_timeout_s: float = 60.0
    reply_timeout_s: float = 10.0


def load_px4_parameters(path: str | Path = "px4_sitl.yaml") -> tuple[str, dict[str, float]]:
    """(airframe, {PX4 parameter: value}) from config/params/px4_sitl.yaml (or a path). Every
    parameter there must carry its reason (`why`)."""
    p = resolve_config_path(path, "params")
    data = yaml.safe_load(p.read_text()) or {}
    block = data.get("px4_sitl")
    if not isinstance(block, dict) or set(block) - {"airframe", "parameters"}:
        raise ConfigError(f"{p}: expected px4_sitl: {{airframe: ..., parameters: ...}} only")
    out: dict[str, float] = {}
    for name, entry in (block.get("parameters") or {}).items():
        if not (isinstance(entry, dict) and set(entry) == {"value", "why"}):
            raise ConfigError(f"{p}: px4_sitl.parameters.{name}: expected {{value: ..., why: ...}}")
        v = entry["value"]
        if not (isinstance(v, int | float) and math.isfinite(v)):
            raise ConfigError(f"{p}: px4_sitl.parameters.{name}: value {v!r} is not a number")
        out[str(name)] = v
    return str(block.get("airframe", "none_iris")), out


def find_px4(given: str = "") -> tuple[Path | None, str]:
    """(a directory with bin/px4 or a tarball, or None; where it came from or why absent): the
    given path, else $FPR_PX4_SITL."""
    src, where = (given, "px4_sitl_root") if given else (os.environ.get(ENV_VAR, ""), ENV_VAR)
    if not src:
        return None, f"neither the parameter px4_sitl_root nor ${ENV_VAR} names a PX4 SITL build"
    p = Path(src).expanduser()
    if (p / "bin" / "px4").is_file() or (p.is_file() and ".tar" in p.name):
        return p, f"{where}={p}"
    return None, f"{where}={p} holds neither bin/px4 nor a px4-sitl tarball"


def unpack(source: Path, into: Path) -> Path:
    """The px4-sitl directory: `source` itself, or the tarball unpacked under `into`."""
    try:
        return px4_process.unpack(source, into)
    except FileNotFoundError as exc:
        raise Px4SitlError(str(exc)) from None


def instance_ports(instance: int) -> dict[str, int]:
    """Ports PX4 instance I uses (etc/init.d-posix/px4-rc.mavlink, px4-rc.mavlinksim)."""
    return {
        "simulator TCP": 4560 + instance,
        "onboard UDP (PX4)": 14580 + instance,
        "onboard UDP (companion)": 14540 + instance,
        "GCS UDP": 18570 + instance,
    }


# -------------------------------------------------------------------------------- sensors
def isa_pressure_hpa(height_m: float) -> float:
    """International Standard Atmosphere pressure [hPa] at `height_m` above sea level."""
    return SEA_LEVEL_HPA * (1.0 - 2.25577e-5 * height_m) ** 5.25588


def sensor_values(
    r_body_to_world: np.ndarray,
    accel_world_m_s2: np.ndarray,
    omega_world_rad_s: np.ndarray,
    height_m: float,
    gravity_world_m_s2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Noise-free HIL_SENSOR values of a drone: specific force [m/s^2], body rates [rad/s] and
    Earth field [gauss], all body FRD, and barometric height [m]. World ENU, body FLU in."""
    rt = r_body_to_world.T
    f_flu = rt @ (accel_world_m_s2 - gravity_world_m_s2)
    w_flu = rt @ omega_world_rad_s
    n, e, dn = EARTH_FIELD_NED_GAUSS
    b_flu = rt @ np.array([e, n, -dn])  # ENU = (east, north, up)
    flip = np.array([1.0, -1.0, -1.0])  # FLU -> FRD
    return f_flu * flip, w_flu * flip, b_flu * flip, float(height_m)


# ------------------------------------------------------------------------------- processes
class Px4Process:
    """One PX4 SITL instance: its own working directory, console log, PID."""

    def __init__(self, cfg: Px4SitlConfig, k: int) -> None:
        self.cfg = cfg
        self.k = k  # drone number, 1-based
        self.instance = cfg.instance_base + k - 1
        self.workdir = cfg.output_dir / "px4" / f"wd_{k}"
        self.log_path = cfg.output_dir / "logs" / f"px4_{k}.log"
        self.proc: subprocess.Popen | None = None
        self.started = False  # its start-up script has finished
        self._pending = list(AFTER_START_COMMANDS)
        self._cmd: subprocess.Popen | None = None
        self._log_read = 0

    def poll_start(self) -> None:
        """Once the start-up script is done, run AFTER_START_COMMANDS one after the other (in
        the background: a PX4 command needs PX4's time to advance, i.e. the simulator's)."""
        if not self.started:
            try:
                with open(self.log_path, "rb") as f:
                    f.seek(max(0, self._log_read - len(START_DONE_TEXT)))
                    chunk = f.read()
                    self._log_read = f.tell()
            except OSError:
                return
            self.started = START_DONE_TEXT.encode() in chunk
            if not self.started:
                return
        if self._cmd is not None:
            if self._cmd.poll() is None:
                return
            if self._cmd.returncode != 0:
                raise Px4SitlError(
                    f"PX4 of drone {self.k}: {' '.join(self._cmd.args[3:])} failed "
                    f"({self._cmd.returncode}): {self._cmd.stdout.read()}"
                )
            self._cmd = None
        if self._pending:
            words = self._pending.pop(0).format(onboard=14580 + self.instance).split()
            self._cmd = subprocess.Popen(
                px4_process.command_line(self.cfg.root, self.instance, words),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                text=True,
                cwd=self.workdir,
            )

    @property
    def configured(self) -> bool:
        return self.started and not self._pending and self._cmd is None

    def start(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        for old in self.workdir.glob("parameters*.bson"):
            old.unlink()  # factory defaults, then ours (PX4_PARAM_*)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, PX4_SIM_MODEL=self.cfg.airframe)
        env.pop("PX4_SIM_HOSTNAME", None)
        env.pop("PX4_SIM_HOST_ADDR", None)
        # etc/init.d-posix/rcS: "export PX4_PARAM_{name}={value}" is `param set` at start, after
        # the airframe's defaults are chosen and before any module reads them
        for name, value in self.cfg.parameters.items():
            env[f"PX4_PARAM_{name}"] = repr(value) if isinstance(value, float) else str(value)
        self.proc = px4_process.start(
            self.cfg.root, self.instance, self.workdir, self.log_path, env
        )

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_tail(self, n: int = 1500) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-n:]
        except OSError:
            return ""

    def stop(self) -> None:
        if self._cmd is not None and self._cmd.poll() is None:
            self._cmd.kill()
            self._cmd.wait(timeout=5.0)
        px4_process.stop(self.proc)


class HilLink:
    """The simulator's end of one PX4's simulator_mavlink TCP link (MAVLink 2)."""

    def __init__(self, port: int) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.port = port
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind(("127.0.0.1", port))
        except OSError as exc:
            self.server.close()
            raise Px4SitlError(
                f"TCP port {port} (PX4 simulator link) is in use: another simulator? ({exc})"
            ) from None
        self.server.listen(1)
        self.conn: socket.socket | None = None
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
        self.mav.robust_parsing = True
        #: the newest HIL_ACTUATOR_CONTROLS: PX4 time [us], controls, mode
        self.reply_time_us = -1
        self.controls: tuple[float, ...] = (0.0,) * 16
        self.mode = 0
        self.replies = 0

    def accept(self, timeout_s: float) -> bool:
        self.server.settimeout(timeout_s)
        try:
            conn, _ = self.server.accept()
        except TimeoutError:
            return False
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.conn = conn
        return True

    def send_sensor(self, time_us: int, acc, gyro, mag, baro_height_m: float) -> None:
        msg = self.mav.hil_sensor_encode(
            time_us,
            float(acc[0]),
            float(acc[1]),
            float(acc[2]),
            float(gyro[0]),
            float(gyro[1]),
            float(gyro[2]),
            float(mag[0]),
            float(mag[1]),
            float(mag[2]),
            isa_pressure_hpa(baro_height_m),
            0.0,
            float(baro_height_m),
            TEMPERATURE_C,
            FIELDS_ALL,
            0,
        )
        self.conn.sendall(msg.pack(self.mav))

    def read(self) -> None:
        """Take whatever PX4 has sent (non-blocking)."""
        while True:
            try:
                data = self.conn.recv(65536)
            except BlockingIOError:
                return
            if not data:
                raise Px4SitlError(f"PX4 closed the simulator link on TCP port {self.port}")
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                    self.reply_time_us = int(m.time_usec)
                    self.controls = tuple(m.controls)
                    self.mode = int(m.mode)
                    self.replies += 1

    def close(self) -> None:
        for s in (self.conn, self.server):
            if s is not None:
                s.close()


# --------------------------------------------------------------------------------- backend
class Px4SitlBackend:
    """Drone k flies on PX4 SITL instance instance_base + k - 1 (system id = instance + 1)."""

    name = "px4_sitl"

    def __init__(
        self, cfg: Px4SitlConfig, n_drones: int, imu: ImuNoise | None = None, seed: int = 0
    ) -> None:
        self.cfg = cfg
        self.n = n_drones
        self.imu = imu or ImuNoise()
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1A3]))
        b = self.imu
        self.accel_bias = self.rng.normal(0.0, 1.0, (n_drones, 3)) * b.accel_bias_m_s2
        self.gyro_bias = self.rng.normal(0.0, 1.0, (n_drones, 3)) * b.gyro_bias_rad_s
        self.procs = [Px4Process(cfg, k + 1) for k in range(n_drones)]
        self.links: list[HilLink] = []
        self._v_prev: list[np.ndarray | None] = [None] * n_drones
        self._t_prev = -math.inf
        self.missed_replies = [0] * n_drones
        self.sent = 0
        self._sim: Simulator | None = None

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        """Start every PX4 and wait until each has connected to its simulator link."""
        for p in self.procs:
            busy = [
                f"{what} {port}"
                for what, port in instance_ports(p.instance).items()
                if what != "simulator TCP" and what != "onboard UDP (companion)"
                if not px4_process.port_free(port)
            ]
            if busy:
                raise Px4SitlError(
                    f"PX4 instance {p.instance} (drone {p.k}): ports in use: {', '.join(busy)}"
                )
        try:
            for p in self.procs:
                self.links.append(HilLink(4560 + p.instance))
            for p in self.procs:
                p.start()
            deadline = time.monotonic() + self.cfg.connect_timeout_s
            for p, link in zip(self.procs, self.links, strict=True):
                while not link.accept(0.2):
                    if not p.alive():
                        raise Px4SitlError(
                            f"PX4 of drone {p.k} exited before connecting:\n{p.log_tail()}"
                        )
                    if time.monotonic() > deadline:
                        raise Px4SitlError(
                            f"PX4 of drone {p.k} did not connect to TCP port {link.port} in "
                            f"{self.cfg.connect_timeout_s} s:\n{p.log_tail()}"
                        )
        except BaseException:
            self.close()
            raise

    def boot(self, sim: Simulator, timeout_s: float = 120.0) -> float:
        """Step `sim` (on its stand) until every PX4's start-up script has finished and its
        AFTER_START_COMMANDS have run: PX4 boots on the simulator's clock, and a relay that
        reads its parameters before then finds none. Returns the simulated time it took [s]."""
        t0, deadline = sim.time_s, time.monotonic() + timeout_s
        while not all(p.configured for p in self.procs):
            if time.monotonic() > deadline:
                late = [p.k for p in self.procs if not p.configured]
                raise Px4SitlError(
                    f"PX4 of drone(s) {late} not booted after {timeout_s} s:\n"
                    + self.procs[late[0] - 1].log_tail()
                )
            sim.step_control_period()
        return sim.time_s - t0

    def close(self) -> None:
        for p in self.procs:
            p.stop()
        for link in self.links:
            link.close()
        self.links = []

    # -- interface --------------------------------------------------------------------------
    def reset(self, sim: Simulator) -> None:
        self._sim = sim
        self._v_prev = [None] * self.n
        self._t_prev = -math.inf
        self.motor_max_n = [d.max_thrust_n / 4.0 for d in sim.desc.drones]
        c = sim.cfg.thrust_curve
        self._rel = (c.mdl_fac, 1.0 - c.mdl_fac)

    def _exchange(self, sim: Simulator, apply: bool) -> None:
        if not self.links:
            raise Px4SitlError("Px4SitlBackend.start() was not called")
        t_us = round(sim.time_s * 1e6)
        if t_us <= 0:
            return  # PX4 takes a zero timestamp for "never"
        m, d, lay = sim.model, sim.data, sim.layout
        dt = sim.time_s - self._t_prev
        g = np.asarray(m.opt.gravity)
        res = np.zeros(6)
        imu = self.imu
        for i, link in enumerate(self.links):
            b = lay.drone_bodies[i]
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, res, 0)
            v = res[3:6].copy()
            vp = self._v_prev[i]
            acc = np.zeros(3) if vp is None or not dt > 0 else (v - vp) / dt
            self._v_prev[i] = v
            f, w, mag, h = sensor_values(
                d.xmat[b].reshape(3, 3), acc, res[0:3].copy(), float(d.xipos[b, 2]), g
            )
            if imu.accel_noise_m_s2 or imu.accel_bias_m_s2:
                f = f + self.accel_bias[i] + self.rng.normal(0.0, imu.accel_noise_m_s2, 3)
            if imu.gyro_noise_rad_s or imu.gyro_bias_rad_s:
                w = w + self.gyro_bias[i] + self.rng.normal(0.0, imu.gyro_noise_rad_s, 3)
            if imu.mag_noise_gauss:
                mag = mag + self.rng.normal(0.0, imu.mag_noise_gauss, 3)
            if imu.baro_noise_m:
                h = h + float(self.rng.normal(0.0, imu.baro_noise_m))
            link.send_sensor(t_us, f, w, mag, h)
        self._t_prev = sim.time_s
        self.sent += 1
        if self.sent % 25 == 0:
            for p in self.procs:
                if not p.configured:
                    p.poll_start()
        self._await(t_us)
        if not apply:
            return
        fa, fb = self._rel
        ctrl = d.ctrl
        for i, link in enumerate(self.links):
            acts = lay.motor_actuators[i]
            if not link.mode & MODE_FLAG_ARMED:
                for a in acts:
                    ctrl[a] = 0.0
                continue
            fmax = self.motor_max_n[i]
            for j, a in enumerate(acts):
                u = link.controls[j]
                u = 0.0 if not u > 0.0 else (1.0 if u > 1.0 else u)  # NaN -> 0
                ctrl[a] = fmax * (fa * u * u + fb * u)

    def _await(self, t_us: int) -> None:
        """Until every PX4 that answers at all has answered the step at t_us (lockstep)."""
        deadline = time.monotonic() + self.cfg.reply_timeout_s
        pending = list(range(self.n))
        while pending:
            for i in list(pending):
                link = self.links[i]
                link.read()
                # a PX4 that never answered yet is still booting: not waited for
                if link.reply_time_us >= t_us or link.replies == 0:
                    pending.remove(i)
            if not pending:
                return
            left = deadline - time.monotonic()
            if left <= 0:
                for i in pending:
                    self.missed_replies[i] += 1
                    if not self.procs[i].alive():
                        raise Px4SitlError(
                            f"PX4 of drone {i + 1} exited:\n{self.procs[i].log_tail()}"
                        )
                return
            select.select([self.links[i].conn for i in pending], [], [], min(left, 0.05))

    def inner_tick(self, sim: Simulator) -> None:
        self._exchange(sim, apply=True)

    def stand_tick(self, sim: Simulator) -> None:
        self._exchange(sim, apply=False)

    def armed(self, i: int) -> bool:
        return bool(self.links and self.links[i].mode & MODE_FLAG_ARMED)

    def flying(self, i: int) -> bool:
        # the simulator link carries no mode: armed is what PX4 tells it
        return self.armed(i)

    def mode_name(self, i: int) -> str:
        return "PX4 SITL armed" if self.armed(i) else "PX4 SITL disarmed"

    def status(self) -> dict[str, Any]:
        return {
            "steps": self.sent,
            "replies": [link.replies for link in self.links],
            "missed_replies": list(self.missed_replies),
        }


def imu_noise(profile) -> ImuNoise:
    """The realism profile's `imu` block (fpr_sim.realism.RealismProfile imu_* fields)."""
    return ImuNoise(
        accel_noise_m_s2=profile.imu_accel_noise_m_s2,
        accel_bias_m_s2=profile.imu_accel_bias_m_s2,
        gyro_noise_rad_s=profile.imu_gyro_noise_rad_s,
        gyro_bias_rad_s=profile.imu_gyro_bias_rad_s,
        mag_noise_gauss=profile.imu_mag_noise_gauss,
        baro_noise_m=profile.imu_baro_noise_m,
    )


def free_instance_base(n: int, first: int = 0, last: int = 9) -> int | None:
    """The lowest base b in [first, last - n + 1] whose instances b .. b + n - 1 have every port
    free (None: none). PX4 sends every instance above 9 to the same companion port, hence 9."""
    for b in range(first, last - n + 2):
        ports = [p for i in range(b, b + n) for p in instance_ports(i).values()]
        tcp = [4560 + i for i in range(b, b + n)]
        udp_ok = all(px4_process.port_free(p) for p in ports if p not in tcp)
        if udp_ok and all(px4_process.port_free(p, socket.SOCK_STREAM) for p in tcp):
            return b
    return None


def fly_set_args(base: int, px4_root: str | Path) -> list[str]:
    """The `fpr_fly --set` arguments of a flight on PX4 SITL instances base .. base + 2 (from
    free_instance_base): each drone's MAVLink port and system id follow its instance, as PX4's
    do, and the events come from the build at `px4_root`."""
    root = Path(px4_root)
    pairs = {
        "autopilot": "px4_sitl",
        "px4_instance_base": base,
        "mavlink_base_port": 14540 + base,
        "autopilot_system_base": base + 1,
        "px4_events_file": root / "etc" / "extras" / "all_events.json.xz",
    }
    return [a for k, v in pairs.items() for a in ("--set", f"{k}={v}")]


def start_on_stand(sim, params: dict[str, Any], profile, log_info) -> Px4SitlBackend:
    """One PX4 SITL per drone of `sim` (fpr_sim.core.Simulator), connected and in lockstep
    before the first step, from the sim node's px4_* parameters; ConfigError when PX4 is not
    found or does not start or boot. `log_info(text)` reports the progress."""
    src, where = find_px4(str(params["px4_sitl_root"]))
    if src is None:
        raise ConfigError(f"autopilot px4_sitl: {where} (docs/px4.md)")
    out = Path(str(params["px4_output_dir"])).resolve()
    root = unpack(src, out / "px4" / "bin")
    airframe, px4_params = load_px4_parameters(str(params["px4_params_file"]))
    cfg = Px4SitlConfig(
        root=root,
        output_dir=out,
        airframe=airframe,
        parameters=px4_params,
        instance_base=int(params["px4_instance_base"]),
    )
    n = sim.desc.n_drones
    backend = Px4SitlBackend(cfg, n, imu_noise(profile), seed=int(params["seed"]))
    log_info(f"PX4 SITL from {where}: starting {n} instances")
    try:
        backend.start()
    except Px4SitlError as exc:
        raise ConfigError(f"autopilot px4_sitl: {exc}") from None
    sim.attach_autopilot(backend)
    try:
        booted_s = backend.boot(sim)
    except Px4SitlError as exc:
        backend.close()
        raise ConfigError(f"autopilot px4_sitl: {exc}") from None
    sim.pop_mocap()  # the frames of the boot: nobody was there to take them
    log_info(f"PX4 SITL booted on the stand in {booted_s:.2f} s of simulated time")
    return backend
