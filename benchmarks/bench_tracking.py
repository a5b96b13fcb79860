"""Headless closed loop of the flight graph (no ROS): fpr_sim + MOCAP solver + Kalman filter +
cascade (or baseline) controller, lockstep at 200 Hz, Table 3 errors of the ground truth.

The loop mirrors config/graph/flight.yaml: the robot starts on the stand with its drones facing
along the legs, the controller holds the trajectory's first sample (idle_output hold) until
`settle_s` after the release, then flies the trajectory. Every control period t_k: the MOCAP
samples delivered by t_k (noise, 5 ms latency, drops of the profile) -> ConfigurationSolver and
SampleGate (fpr_mocap) -> FprKalmanFilter.update at the exposure stamp, predicted to t_k
(fpr_estimator, the graph's parameters) -> controller step -> commands applied for the period
[t_k, t_k + 5 ms) (the lockstep 'mocap' gate). `--estimator truth` feeds the true state instead.

Errors as fpr_bringup.report: ground truth minus reference, orientation as roll/pitch/yaw of
h_ref^-1 o h [deg], joints [deg], mean |e| over the trajectory (start to end, as the report's
span of /fpr/reference; sampled every 5 ms where the bag has 100 Hz).

    python benchmarks/bench_tracking.py [--profile paper] [--trajectory default] [--seed 1]
        [--robot 3dsr] [--controller cascade|baseline] [--off gusts,mocap,...]
        [--param kp_joints=20] [--joint-overrides "leg2_rev: kp=21"] [--kp 7] [--kd 5]
        [--ki 1.75] [--integral-limit 2] [--lead 0.15] [--estimator kalman|cv|truth]
        [--disturbance-compensation 1 1 1 0 0 0 0 0 0] [--json out.json]

The controller's parameters are the flight graph's (config/params/controller.yaml, then
config/graph/flight.yaml's overrides), resolved for the robot per coordinate group
(fpr_controller.gains); `--param NAME=V[,V...]` replaces one group parameter, `--kp` etc.
(1 or n_q values) replace the resolved vector.

`--off` switches realism effects off one at a time (names: mocap_noise, mocap_latency,
mocap_drops, mass, com, gusts, prop_wash, ground_effect, motor, thrust_limit).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

from fpr_controller import gains
from fpr_controller.config import ConfigurationError, ControllerConfig, make_gains, setting_vector
from fpr_controller.laws.baseline import BaselineController, make_baseline_config
from fpr_controller.laws.cascade import CascadeController
from fpr_estimator.bodies import BodyMap, BodyPose, ConfigurationSolver, check_pose
from fpr_estimator.kalman import (
    FilterConfig,
    FprKalmanFilter,
    drone_forces_from_commands,
    filter_config_from_parameters,
)
from fpr_estimator.mocap_core import MocapCore
from fpr_estimator.sample_filter import SampleGate
from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_model.manoeuvre import robot_trajectory
from fpr_model.model import FprModel
from fpr_sim.core import Simulator, along_leg_attitudes, load_sim_config
from fpr_sim.realism import load_realism

#: Table 3 of Six et al. 2021, mean |e|: x y z [cm], roll pitch yaw [deg], legs [deg] (3-DSR)
PAPER = [2.10, 2.27, 3.90, 7.25, 5.08, 7.99, 4.79, 4.04, 4.04]
POSE_NAMES = ["x", "y", "z", "roll", "pitch", "yaw"]


def error_names(model: FprModel) -> list[str]:
    """Column names of the errors: the platform pose, then the description's joint names."""
    return [*POSE_NAMES, *model.joint_names]


def graph_controller_parameters() -> dict:
    """The flight graph's controller parameters: controller.yaml, then the graph's overrides."""
    from fpr_bringup.graph import load_graph

    return load_graph("flight").node("fpr_controller").effective_parameters()


def controller_vectors(model: FprModel, args: argparse.Namespace) -> dict[str, np.ndarray]:
    """The per-coordinate vectors the node would resolve for this robot, with --param and the
    flat --kp ... options on top."""
    params = graph_controller_parameters()
    values = {k: params[k] for k in gains.parameter_names() if k in params}
    for item in args.param:
        key, _, raw = item.partition("=")
        values[key] = [float(x) for x in raw.split(",")]
    overrides = (
        params.get("joint_overrides", "") if args.joint_overrides is None else args.joint_overrides
    )
    per = gains.resolve(
        model.joint_names, values, overrides, model.description.controller_joint_overrides
    )
    for key in gains.PER_COORDINATE:
        flat = getattr(args, key)
        if flat is not None:
            per[key] = setting_vector(key, flat, model.n_q)
    return per


#: --off names -> RealismProfile fields set to their "off" value
EFFECTS = {
    "mocap_noise": {"mocap_position_noise_m": 0.0, "mocap_rotation_noise_deg": 0.0},
    "mocap_latency": {"mocap_latency_s": 0.0},
    "mocap_drops": {"mocap_drop_fraction": 0.0},
    "mass": {"mass_error_fraction": 0.0},
    "com": {"drone_com_offset_m": None},
    "gusts": {"gust_std_n": 0.0},
    "prop_wash": {"prop_wash": False, "prop_wash_fraction": 0.0},
    "ground_effect": {"ground_effect": False},
    "motor": {"motor_time_constant_s": 0.0},
    "thrust_limit": {"thrust_limit_n": None},
}


def kf_overrides(items: list[str]) -> dict:
    """`--kf FIELD=VALUE` options -> FilterConfig fields, typed as the field's default."""
    fields = {f.name: f for f in dataclasses.fields(FilterConfig)}
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in fields:
            raise SystemExit(
                f"--kf {item!r}: expected FIELD=VALUE with FIELD one of {sorted(fields)}"
            )
        kind = type(getattr(FilterConfig(), name))
        out[name] = value.lower() in ("1", "true") if kind is bool else kind(value)
    return out


#: the estimator node's own parameters, none of the filter's
_ESTIMATOR_NODE_PARAMS = (
    "robot",
    "rate_hz",
    "publish_on_measurement",
    "diagnostics_period_s",
    "trace_file",
    "stamp_window_s",
    "stamp_reference",
    "use_sim_time",
)


def graph_filter_config() -> FilterConfig:
    """The flight graph's estimator as fpr_estimator builds it: config/params/estimator.yaml,
    then config/graph/flight.yaml's overrides (NodeSpec.effective_parameters), through the
    node's own mapping (filter_config_from_parameters: an unknown parameter is an error)."""
    from fpr_bringup.graph import load_graph

    node = next(n for n in load_graph("flight").nodes if n.name == "fpr_estimator")
    return filter_config_from_parameters(node.effective_parameters(), ignore=_ESTIMATOR_NODE_PARAMS)


def fly(args: argparse.Namespace) -> dict:
    desc = load_description(args.robot)
    model = FprModel(desc)
    traj = robot_trajectory(args.trajectory, desc)
    prof = load_realism(args.profile)
    for name in filter(None, args.off.split(",")):
        prof = dataclasses.replace(prof, **EFFECTS[name])
    sim = Simulator(desc, load_sim_config(), profile=prof, seed=args.seed)
    q0 = traj.sample(traj.start_s).q
    sim.reset(q0, along_leg_attitudes(model, q0), on_stand=True)

    n_q = model.n_q
    per = controller_vectors(model, args)
    graph = graph_controller_parameters()
    cfg = ControllerConfig(
        gains=make_gains(n_q, per["kp"], per["kd"], per["ki"]),
        integral_limit=per["integral_limit"],
        ground_z_m=0.1,
        idle_output="hold",
        attitude_lead_s=float(graph["attitude_lead_s"] if args.lead is None else args.lead),
        attitude_lead_filter_s=float(
            graph["attitude_lead_filter_s"] if args.lead_filter is None else args.lead_filter
        ),
        disturbance_compensation=per["disturbance_compensation"],
    )
    cfg.validate(n_q)
    if args.controller == "baseline":
        ctrl = BaselineController(model, traj, cfg, make_baseline_config())
    else:
        ctrl = CascadeController(model, traj, cfg)

    solver = ConfigurationSolver(
        model, BodyMap.from_description(desc), fit_platform_and_drones=args.mocap_fit == "on"
    )
    mocap = MocapCore(solver, SampleGate())
    kf = FprKalmanFilter(
        model,
        dataclasses.replace(
            graph_filter_config(),
            **(
                {}
                if args.disturbance_density is None
                else {"disturbance_density": args.disturbance_density}
            ),
            **({} if args.kf_lag_s is None else {"input_lag_s": args.kf_lag_s}),
            **(
                {}
                if args.force_scale_density is None
                else {"force_scale_density": args.force_scale_density}
            ),
            model_based=args.estimator == "kalman",
            **kf_overrides(args.kf),
        ),
    )

    t_release = None
    pending: list = []
    started = False
    rows_t, rows_e, thrusts, est_err = [], [], [], []
    frames: dict[float, dict[str, BodyPose]] = {}
    t_wall = time.perf_counter()
    t_end_traj = None
    while True:
        t = sim.time_s
        # MOCAP -> configuration (one frame per exposure stamp; dropped bodies come as NaN)
        for s in sim.pop_mocap(dropped_as_nan=True):
            pose, _ = check_pose(s.position_m, s.quat_xyzw)
            fr = frames.setdefault(s.stamp_s, {})
            if pose is not None:
                fr[s.body] = pose
            else:
                fr.setdefault("__missing__", None)
        fresh = False
        for stamp in sorted(frames):
            poses = {k: v for k, v in frames.pop(stamp).items() if k != "__missing__"}
            out = mocap.process(stamp, poses, arrival_s=t)
            if out is None:
                continue
            if args.estimator == "truth":
                fresh = True
                continue
            kf.update(out.stamp_s, out.q, out.covariance)
            fresh = kf.initialized
        if args.estimator == "truth":
            ctrl.set_state(t, sim.configuration(), sim.velocity(), stamp_s=t)
        elif fresh:
            kf.predict_to(max(t, kf.t))
            e = kf.estimate()
            ctrl.set_state(t, e.q, e.v, stamp_s=e.t_s, stale=e.stale, disturbance=e.disturbance)
            if started:  # estimate error (cm | deg) and velocity error against the truth now
                qt, vt = sim.configuration(), sim.velocity()
                rel = quat.hamilton(quat.conjugate(qt[3:7]), e.q[3:7])
                est_err.append(
                    np.concatenate(
                        [
                            (e.q[0:3] - qt[0:3]) * 100.0,
                            np.degrees(quat.log_map(rel)),
                            np.degrees(e.q[7:] - qt[7:]),
                            e.v - vt,
                        ]
                    )
                )
        if not sim.on_stand and t_release is None:
            t_release = t
        if t_release is not None and not started and t >= t_release + args.settle_s - 1e-9:
            ctrl.start(t)
            started = True
            t_end_traj = t + traj.duration_s
        o = ctrl.step(t)
        # the pipelined lockstep (fpr_sim lockstep_command_delay_periods): the set-points that
        # answer this period's state act `command_delay_periods` periods later
        pending.append(o)
        applied = pending.pop(0) if len(pending) > args.command_delay_periods else None
        if applied is not None:
            for i in range(model.n):
                sim.set_command(i, float(applied.thrust_n[i]), applied.attitude_xyzw[i])
        t_in = t + args.kf_input_delay_s
        if args.estimator != "truth" and args.kf_input == "command":
            kf.set_input(t_in, drone_forces_from_commands(o.thrust_n, o.attitude_xyzw))
        elif args.estimator != "truth" and args.kf_input == "alpha" and o.alpha_f.size:
            kf.set_input(t, o.alpha_f)  # experiment: the force before the attitude lead
        elif args.estimator != "truth" and args.kf_input == "alpha":
            kf.set_input(t, drone_forces_from_commands(o.thrust_n, o.attitude_xyzw))
        elif args.estimator != "truth":  # experiment: the drones' true thrust vectors
            ds = sim.drone_states()
            f = np.concatenate([d.thrust_n * quat.to_matrix(d.quat_xyzw)[:, 2] for d in ds])
            kf.set_input(t, f)
        sim.step_control_period()
        if started:
            # error of the truth at the end of the period against the reference sampled there
            tn = sim.time_s
            ref = traj.sample(
                traj.start_s + min(tn - (t_end_traj - traj.duration_s), traj.duration_s)
            )
            q = sim.configuration()
            rel = quat.hamilton(quat.conjugate(ref.q[3:7]), q[3:7])
            e = np.concatenate(
                [
                    (q[0:3] - ref.q[0:3]) * 100.0,
                    np.degrees(quat.quat_to_rpy(rel)),
                    np.degrees(q[7:] - ref.q[7:]),
                ]
            )
            rows_t.append(tn - t_release - args.settle_s)
            rows_e.append(e)
            thrusts.append(o.thrust_n.copy())
            if tn >= t_end_traj + args.tail_s:
                break
        if t > 600.0:
            raise RuntimeError("never released from the stand")
    err = np.abs(np.array(rows_e))
    mean = err.mean(axis=0)
    names = error_names(model)
    thrust = np.array(thrusts)
    res = {
        "args": vars(args),
        "robot": desc.name,
        "mean_abs": dict(zip(names, mean.round(3).tolist(), strict=True)),
        "max_abs": dict(zip(names, err.max(axis=0).round(3).tolist(), strict=True)),
        # the paper's Table 3 is the 3-DSR's: compared only for it, joint by joint in order
        "ratio_to_paper": dict(zip(names, (mean / np.array(PAPER)).round(3).tolist(), strict=True))
        if desc.name == "3dsr" and len(names) == len(PAPER)
        else {},
        "max_thrust_n": float(np.max(thrust)),
        # smallest distance of any commanded thrust to its drone's limit over the trajectory [N]
        "min_margin_n": float(np.min(model.max_thrust_n[None, :] - thrust)),
        "min_low_margin_n": float(np.min(thrust - model.min_thrust_n[None, :])),
        "wall_s": time.perf_counter() - t_wall,
        "kf_counts": dict(kf.stats.counts),
        # estimate - truth: mean |.| of q (cm | deg) and rms of v_q (m/s | rad/s)
        "estimate_mean_abs": np.abs(np.array(est_err)[:, :n_q]).mean(axis=0).round(3).tolist()
        if est_err
        else [],
        "estimate_v_rms": np.sqrt((np.array(est_err)[:, n_q:] ** 2).mean(axis=0)).round(3).tolist()
        if est_err
        else [],
        "mocap_counts": dict(mocap.counts),
    }
    if args.series:
        np.savez(args.series, t=np.array(rows_t), e=np.array(rows_e), thrust=np.array(thrusts))
    return res


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="3dsr")
    ap.add_argument("--profile", default="paper")
    ap.add_argument(
        "--trajectory", default="default", help="default: the robot's (table2 for 3dsr)"
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--controller", default="cascade", choices=("cascade", "baseline"))
    ap.add_argument("--off", default="", help="comma-separated realism effects to switch off")
    ap.add_argument(
        "--mocap-fit",
        choices=("on", "off"),
        default="on",
        help="fpr_mocap's fit_platform_and_drones: fit q to the platform and the drones (on, the "
        "default) or take it from the platform and leg bodies alone (off)",
    )
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=V[,V...]",
        help="a per-group controller parameter over the graph's, e.g. kp_joints=20",
    )
    ap.add_argument("--joint-overrides", help="the controller's joint_overrides (default: graph's)")
    ap.add_argument("--kp", type=float, nargs="+", help="1 or n_q values over the resolved ones")
    ap.add_argument("--kd", type=float, nargs="+")
    ap.add_argument("--ki", type=float, nargs="+")
    ap.add_argument("--integral-limit", type=float, nargs="+")
    ap.add_argument("--lead", type=float, help="attitude_lead_s [s] (default: the graph's)")
    ap.add_argument("--lead-filter", type=float, help="attitude_lead_filter_s [s] (graph's)")
    ap.add_argument(
        "--estimator",
        choices=("kalman", "cv", "truth"),
        help="default: kalman for the cascade, cv (constant velocity) for the baseline, as the "
        "flight graph's `implies`",
    )
    ap.add_argument("--kf-input", default="command", choices=("command", "true", "alpha"))
    ap.add_argument("--kf-lag-s", type=float, help="the filter's input_lag_s (default: its own)")
    ap.add_argument("--disturbance-density", type=float, help="default: the graph's")
    ap.add_argument(
        "--force-scale-density", type=float, help="the filter's kappa random walk (default: off)"
    )
    ap.add_argument(
        "--disturbance-compensation",
        type=float,
        nargs="+",
        help="controller's disturbance_compensation (1 or n_q weights; 0: off; default: the "
        "graph's per group)",
    )
    ap.add_argument(
        "--kf",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="any FilterConfig field of the estimator, e.g. accel_density_angular=0.3",
    )
    ap.add_argument(
        "--command-delay-periods",
        type=int,
        default=0,
        help="set-points act this many control periods late (fpr_sim's pipelined lockstep)",
    )
    ap.add_argument(
        "--kf-input-delay-s",
        type=float,
        default=0.0,
        help="the filter takes each command's force from this long after its state's time",
    )
    ap.add_argument("--settle-s", type=float, default=2.0)
    ap.add_argument("--tail-s", type=float, default=0.0)
    ap.add_argument("--json", help="write the result here")
    ap.add_argument("--series", help="write t, errors, thrusts (npz) here")
    args = ap.parse_args(argv)
    if args.estimator is None:
        args.estimator = "cv" if args.controller == "baseline" else "kalman"
    return args


def main(argv: list[str] | None = None) -> int:
    from fpr_model.description import DescriptionError
    from fpr_model.trajectory import TrajectoryError

    args = parse_args(argv)
    try:
        res = fly(args)
    except (DescriptionError, TrajectoryError, gains.GainError, ConfigurationError) as exc:
        print(f"bench_tracking: {exc}", file=sys.stderr)  # names file and field: one line
        return 2
    line = " ".join(f"{k} {v:.2f}" for k, v in res["mean_abs"].items())
    print(f"{args.controller} {args.profile} off=[{args.off}] seed {args.seed}: {line}")
    print(f"  max thrust {res['max_thrust_n']:.2f} N, wall {res['wall_s']:.1f} s")
    if res["estimate_mean_abs"]:
        print(f"  estimate mean |q err| {res['estimate_mean_abs']}, v rms {res['estimate_v_rms']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
