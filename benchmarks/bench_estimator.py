"""Benchmark: the dynamic-model Kalman filter against a constant-velocity Kalman filter on the
same data, over the paper's Table 2 flight (80 s).

Plant (default `--plant model`): fpr_model's forward dynamics (eq. 23) with every mass 10 % above
the filters' model (`--mass-scale`), flown closed-loop along fpr_model.trajectory's Table 2
reference by a computed-torque PD law (eq. 27-29, K_p 7, K_d 5) on the true state
(fpr_estimator.model_plant; no drone attitude dynamics: the commanded forces are applied).
`--plant sim`: fpr_sim (MuJoCo, emulated autopilots) with a realism profile (`--realism paper`:
gusts, per-body mass errors, drone CoM offsets, motor lag, prop wash), flown by fpr_controller's
cascade controller on the true state. MOCAP (both): 200 Hz, 1 mm / 0.5 deg, 5 ms latency, 1 %
drops, emulated on the true configuration.

Both filters are tuned on the same data (tuning flights of a fresh plant with the same seed: the
plant and its MOCAP noise do not depend on the filters): the CV filter's acceleration density
per group (linear, angular, joint; one group varied at a time, the others at CV_BASE), the model
filter's white-acceleration density (one value for all groups) x its disturbance density, for
each of the disturbance's two shapes (isotropic, force-shaped; every noise field set, none left
to FilterConfig's defaults), then kappa x disturbance density at the chosen acceleration and
shape. The model filter's pick is the lowest worst-group velocity RMSE ratio over the CV
filter's best, among the settings with no more position lag than the CV filter's (+ 0.1 ms: "at
no more latency"). A grid whose best is at an edge is widened and the new values flown, up to
MAX_WIDENINGS times; still at an edge, a WARNING goes to stderr and "AT AN EDGE" into the
results. The comparison flight flies the tuned filters, the flight graph's own settings
(`model`: config/params/estimator.yaml with config/graph/flight.yaml's overrides, with the plant's
input lag: 0 on the model plant, which applies the commanded forces at once) and the reference
implementation, and times the filter step (predict + update, one measurement: wall time, and the
thread's CPU time that leaves out the waits for a CPU on a shared machine) median and p99, in
the loop and with the flight's calls replayed into a fresh filter back to back (the filter's own
cost, warm caches); "model_reference" is fpr_estimator/test/kalman_reference.py (the filter as
first written: filterpy predict/update, evaluate() per step, eager prediction, no kappa) with the
same noise parameters as the defaults.

    python benchmarks/bench_estimator.py [--duration 80] [--plant model|sim] [--seed 7]
        [--mass-scale 1.1] [--realism paper] [--tag NAME]
writes benchmarks/results/bench_estimator[_NAME].{json,md}.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from fpr_estimator import model_plant as mp
from fpr_estimator.kalman import FilterConfig, FprKalmanFilter, drone_forces_from_commands
from fpr_model.description import load_description
from fpr_model.model import FprModel
from fpr_model.trajectory import load_trajectory

RESULTS = Path(__file__).resolve().parent / "results"
REFERENCE = Path(__file__).resolve().parents[1] / "fpr_estimator" / "test" / "kalman_reference.py"


def load_reference():
    """The filter as first written, kept as the tests' oracle."""
    spec = importlib.util.spec_from_file_location("fpr_estimator_kalman_reference", REFERENCE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def lag_ms(tr: mp.Trace, v_true: np.ndarray) -> float:
    """Position lag [ms]: the time shift that best explains the position error along the
    velocity, -sum(e . v) / sum(|v|^2)."""
    e = tr.q_err[:, 0:3]
    return float(-np.sum(e * v_true) / np.sum(v_true * v_true) * 1e3)


#: CV acceleration densities tried per group [m/s^2/sqrt(Hz) | rad/s^2/sqrt(Hz)]: factor ~1.7
#: apart; the other groups stay at the middle value while one group is varied (the groups are
#: decoupled in the CV filter but for the shared innovation gate)
CV_GRID = [0.01, 0.02, 0.035, 0.06, 0.1, 0.17, 0.3, 0.5]
CV_BASE = 0.06
#: model filter: white acceleration density (all groups) x the disturbance random walk, in each
#: of its two shapes (FilterConfig): isotropic (disturbance_density, disturbance_force_density
#: 0) and force-shaped (disturbance_force_density [N/s/sqrt(Hz)], disturbance_density 0). Both
#: are set explicitly: a field left out takes FilterConfig's default, and the force-shaped
#: default (0.5 since 2ddabc8) had silently joined every "tuned" isotropic filter
MODEL_ACCEL_GRID = [0.001, 0.004, 0.016, 0.064]
MODEL_DIST_GRID = [0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0]
MODEL_FORCE_GRID = [0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0]
#: second tuning flight: the force effectiveness kappa's random walk x the disturbance density
#: (of the shape the first flight chose), at the first flight's white acceleration
KAPPA_GRID = [0.0003, 0.001, 0.003, 0.01, 0.03, 0.1]
#: a grid whose best value is at an edge is extended by one value beyond it (the grid's own
#: step) and the new values flown, up to this many times; still at an edge: a WARNING on stderr
#: and "AT AN EDGE" in the results
MAX_WIDENINGS = 4
#: the model filter's position lag may exceed the tuned CV filter's by this much [ms] (the
#: flight-2 check "latency_met" uses the same slack)
LAG_SLACK_MS = 0.1
GROUPS = {
    "linear": "linear_velocity_m_s",
    "angular": "angular_velocity_rad_s",
    "joint": "joint_velocity_rad_s",
}


class SimPlant:
    """fpr_sim behind ModelPlant's interface for model_plant.fly: the cascade controller
    (fpr_controller, paper gains) on the true state, MOCAP emulated like ModelPlant.measure on the
    sim's true configuration; the sim's realism effects are the unmodelled forces."""

    def __init__(self, desc, model: FprModel, traj, realism: str, seed: int):
        from fpr_controller.config import default_config
        from fpr_controller.laws.cascade import CascadeController
        from fpr_sim.core import Simulator, hover_commands
        from fpr_sim.realism import load_realism

        self.sim = Simulator(desc, profile=load_realism(realism), seed=seed)
        self.pm = model
        q0 = traj.sample(traj.start_s).q
        self.sim.reset(q0, [a for _, a in hover_commands(model, q0)], on_stand=False)
        self.ctrl = CascadeController(model, traj, default_config(model.n_q))
        self.rng = np.random.default_rng(seed + 1000)
        self._t0 = self.sim.time_s
        self.ctrl.set_state(0.0, q0, np.zeros(model.n_q))
        self.ctrl.start(0.0)
        self._sync()

    def _sync(self) -> None:
        self.t = self.sim.time_s - self._t0
        self.q = self.sim.configuration()
        self.v = self.sim.velocity()

    def control(self) -> np.ndarray:
        self.ctrl.set_state(self.t, self.q, self.v, stamp_s=self.t)
        out = self.ctrl.step(self.t)
        for i in range(len(out.thrust_n)):
            self.sim.set_command(i, float(out.thrust_n[i]), out.attitude_xyzw[i])
        return drone_forces_from_commands(out.thrust_n, out.attitude_xyzw)

    def advance(self, dt: float) -> None:
        if abs(dt - self.sim.cfg.control_period_s) > 1e-9:
            raise ValueError(f"SimPlant steps one control period, not {dt} s")
        self.sim.step_control_period()
        self._sync()

    measure = mp.ModelPlant.measure


#: FilterConfig's input_lag_s models the drones' attitude loop behind a command; the model plant
#: applies the commanded forces at once (set in main(): 0 for --plant model, the graph's for sim)
INPUT_LAG_S = FilterConfig().input_lag_s


@functools.cache
def graph_config() -> FilterConfig:
    """The flight graph's estimator settings: config/params/estimator.yaml with
    config/graph/flight.yaml's overrides, as the node builds them (bench_tracking's mapping)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    try:
        import bench_tracking
    finally:
        sys.path.pop(0)
    return bench_tracking.graph_filter_config()


def base_config(**kw) -> FilterConfig:
    """The flight graph's settings for this run's plant (its input lag), with kw."""
    return dataclasses.replace(graph_config(), input_lag_s=INPUT_LAG_S, **kw)


def cv_config(lin: float, ang: float, joint: float) -> FilterConfig:
    return base_config(
        model_based=False,
        cv_accel_density_linear=lin,
        cv_accel_density_angular=ang,
        cv_accel_density_joint=joint,
    )


def model_config(accel: float, dist: float, kappa: float = 0.0, shape: str = "iso") -> FilterConfig:
    """The model filter with one white acceleration density for all groups and the disturbance
    random walk `dist` in `shape` "iso" (disturbance_density) or "force"
    (disturbance_force_density); the other shape's density is 0."""
    if shape not in ("iso", "force"):
        raise ValueError(f"disturbance shape: 'iso' or 'force', got {shape!r}")
    return base_config(
        accel_density_linear=accel,
        accel_density_angular=accel,
        accel_density_joint=accel,
        disturbance_density=dist if shape == "iso" else 0.0,
        disturbance_force_density=dist if shape == "force" else 0.0,
        force_scale_density=kappa,
    )


def flight(args, desc, model, traj, filters: dict) -> tuple[dict, np.ndarray, float]:
    """One closed-loop flight of a fresh plant (same seed: same data) with these filters."""
    if args.plant == "sim":
        plant = SimPlant(desc, model, traj, args.realism, args.seed)
    else:
        plant_model = FprModel(mp.perturbed_description(desc, args.mass_scale))
        plant = mp.ModelPlant(plant_model, model, lambda t: traj.sample(t).q, seed=args.seed)
    v_true: list[np.ndarray] = []
    orig_advance = plant.advance

    def advance(dt: float) -> None:
        v_true.append(plant.v[0:3].copy())
        orig_advance(dt)

    plant.advance = advance
    t0 = time.perf_counter()
    traces = mp.fly(plant, filters, mp.PAPER_LIKE, args.duration)
    return traces, np.array(v_true), time.perf_counter() - t0


class CallLog:
    """Records the calls model_plant.fly makes on one filter (inputs, predictions, updates,
    reads), so that they can be replayed into a fresh filter with nothing else in between."""

    def __init__(self, kf: FprKalmanFilter) -> None:
        self.calls: list[tuple] = []
        for name in ("set_input", "predict_to", "update", "estimate"):
            orig = getattr(kf, name)

            def rec(*a, _name=name, _orig=orig):
                # by reference: fly() hands every call fresh arrays (and must stay cheap: the
                # in-loop timing includes this wrapper)
                self.calls.append((_name, *a))
                return _orig(*a)

            setattr(kf, name, rec)


def isolated_step_times(
    model: FprModel,
    cfg: FilterConfig,
    log: CallLog,
    repeats: int,
    flown: FprKalmanFilter,
    cold: bool = False,
) -> dict:
    """The filter step (predict_to + update, one measurement: what fly() times) when the recorded
    calls are replayed back to back into a fresh filter, `repeats` times: the filter's own cost,
    without the plant and controller that run between its calls in the closed loop (which leave
    it cold caches: the in-loop numbers). Wall and thread CPU time [us]. `cold`: a 32 MB array is
    read before each step, so that every step starts with cold caches, as in a node process
    that shares the CPUs with the rest of the graph."""
    wall, cpu = [], []
    # read before each step when cold: larger than this machine's last-level cache
    flush = np.ones(4_000_000) if cold else None  # 32 MB
    for _ in range(repeats):
        kf = FprKalmanFilter(model, cfg)
        calls = log.calls
        i = 0
        while i < len(calls):
            c = calls[i]
            if c[0] == "predict_to" and i + 1 < len(calls) and calls[i + 1][0] == "update":
                u = calls[i + 1]
                if cold:
                    flush.sum()
                c0 = time.thread_time()
                t0 = time.perf_counter()
                kf.predict_to(c[1])
                kf.update(*u[1:])
                wall.append((time.perf_counter() - t0) * 1e6)
                cpu.append((time.thread_time() - c0) * 1e6)
                i += 2
                continue
            getattr(kf, c[0])(*c[1:])
            i += 1
        # the same work as in the flight: the replayed filter ends where the flown one did
        if not (np.array_equal(kf.q, flown.q) and np.array_equal(kf.P, flown.P)):
            raise RuntimeError("the replayed filter diverged from the flown one")
    w, c = np.array(wall), np.array(cpu)
    return {
        "repeats": repeats,
        "steps": int(w.size),
        "step_us_median": float(np.median(w)),
        "step_us_p99": float(np.percentile(w, 99)),
        "step_cpu_us_median": float(np.median(c)),
        "step_cpu_us_p99": float(np.percentile(c, 99)),
    }


def rms_rows(traces: dict, filters: dict, vt: np.ndarray) -> dict:
    rows = {}
    for name, tr in traces.items():
        r = tr.rms(t0=1.0)
        r["lag_ms"] = lag_ms(tr, vt[-len(tr.t) :])
        r["step_us_median"] = float(np.median(tr.step_us))
        r["step_us_p99"] = float(np.percentile(tr.step_us, 99))
        r["step_cpu_us_median"] = float(np.median(tr.step_cpu_us))
        r["step_cpu_us_p99"] = float(np.percentile(tr.step_cpu_us, 99))
        r["outliers_rejected"] = int(filters[name].stats.counts["outlier"])
        r["reinitialized"] = int(filters[name].stats.counts["reinitialized"])
        rows[name] = r
    return rows


def widened(grid: list[float], k: int) -> list[float] | None:
    """The grid extended by one value beyond its edge when its best (index k) is at that edge,
    with the grid's own ratio at that end; None when the best is bracketed."""
    if 0 < k < len(grid) - 1 or len(grid) < 2:
        return None
    if k == 0:
        return [grid[0] * grid[0] / grid[1], *grid]
    return [*grid, grid[-1] * grid[-1] / grid[-2]]


class Tuner:
    """Rows of filters flown on the tuning data: every flight of a fresh plant with the same seed
    gives the same data (the plant and its MOCAP noise do not depend on the filters), so the
    values a widened grid adds are flown on their own and compared with the earlier ones."""

    def __init__(self, args, desc, model, traj) -> None:
        self.args, self.desc, self.model, self.traj = args, desc, model, traj
        self.rows: dict[str, dict] = {}
        self.wall_s = 0.0
        self.flights = 0
        self.edge_warnings: list[str] = []

    def rows_for(self, configs: dict[str, FilterConfig]) -> dict[str, dict]:
        new = {k: FprKalmanFilter(self.model, c) for k, c in configs.items() if k not in self.rows}
        if new:
            traces, vt, wall = flight(self.args, self.desc, self.model, self.traj, new)
            self.rows |= rms_rows(traces, new, vt)
            self.wall_s += wall
            self.flights += 1
        return {k: self.rows[k] for k in configs}

    def edge(self, what: str, value: float, grid: list[float]) -> bool:
        """True (bracketed) or False, with a WARNING on stderr, for a best still at an edge."""
        k = grid.index(value)
        if 0 < k < len(grid) - 1:
            return True
        msg = (
            f"WARNING: bench_estimator: {what} best {value:g} is AT AN EDGE of its grid "
            f"{[float(f'{g:.3g}') for g in grid]} after {MAX_WIDENINGS} widenings"
        )
        print(msg, file=sys.stderr)
        self.edge_warnings.append(msg)
        return False


def cv_key(d: dict) -> str:
    return "cv_" + "_".join(f"{d[k]:.4g}" for k in GROUPS)


def tune_cv(tuner: Tuner) -> tuple[dict, dict]:
    """The CV acceleration density per group (one group varied at a time, the others at
    CV_BASE), each grid widened while its best is at an edge."""
    cv, summary = {}, {}
    for g, metric in GROUPS.items():
        grid = list(CV_GRID)
        for i in range(MAX_WIDENINGS + 1):
            cfgs = {}
            for s in grid:
                d = dict.fromkeys(GROUPS, CV_BASE) | {g: s}
                cfgs[cv_key(d)] = cv_config(*d.values())
            rows = tuner.rows_for(cfgs)
            vals = [r[metric] for r in rows.values()]
            k = int(np.argmin(vals))
            nxt = widened(grid, k)
            if nxt is None or i == MAX_WIDENINGS:
                break
            grid = nxt
        cv[g] = grid[k]
        summary[g] = {
            "density": grid[k],
            "grid": grid,
            "bracketed": tuner.edge(f"CV {g} acceleration density", grid[k], grid),
            "rmse_per_grid_value": dict(zip((f"{x:.4g}" for x in grid), vals, strict=True)),
        }
    return cv, summary


def worst_ratio(row: dict, cv_best: dict) -> float:
    """The model filter's worst group: max over the groups of its velocity RMSE over the CV
    filter's best on that group (the target, <= 0.5, holds per group)."""
    return max(row[metric] / cv_best[g] for g, metric in GROUPS.items())


def tune_2d(
    tuner: Tuner,
    name: str,
    grid_a: list[float],
    grid_b: list[float],
    config,
    cv_best: dict,
    lag_max_ms: float,
) -> dict:
    """The pair (a, b) of the lowest worst-group ratio among those with lag <= lag_max_ms
    (unconstrained when none is), both grids widened while the pick is at an edge."""
    ga, gb = list(grid_a), list(grid_b)

    def row(xy):
        return tuner.rows[f"{name}_{xy[0]:.4g}_{xy[1]:.4g}"]

    for i in range(MAX_WIDENINGS + 1):
        pairs = [(x, y) for x in ga for y in gb]
        tuner.rows_for({f"{name}_{x:.4g}_{y:.4g}": config(x, y) for x, y in pairs})
        allowed = [xy for xy in pairs if row(xy)["lag_ms"] <= lag_max_ms]
        best = min(allowed or pairs, key=lambda xy: worst_ratio(row(xy), cv_best))
        na = widened(ga, ga.index(best[0]))
        nb = widened(gb, gb.index(best[1]))
        if (na is None and nb is None) or i == MAX_WIDENINGS:
            break
        ga, gb = na or ga, nb or gb
    r = row(best)
    return {
        "best": best,
        "grids": [ga, gb],
        "bracketed": [
            tuner.edge(f"{name} first density", best[0], ga),
            tuner.edge(f"{name} second density", best[1], gb),
        ],
        "constrained_by_lag": bool(allowed),
        "worst_group_ratio": worst_ratio(r, cv_best),
        "lag_ms": r["lag_ms"],
        "worst_group_ratio_grid": {
            f"{x:.4g}_{y:.4g}": worst_ratio(row((x, y)), cv_best) for x, y in pairs
        },
        "lag_ms_grid": {f"{x:.4g}_{y:.4g}": row((x, y))["lag_ms"] for x, y in pairs},
    }


def tune(args, desc, model, traj) -> tuple[dict, dict, dict, dict]:
    """The tuning flights (the same data as the comparison): the CV densities per group, then
    the model filter's (white acceleration, disturbance) for each disturbance shape, the better
    shape kept, then kappa x disturbance at that acceleration and shape. The model filter's pick
    is the lowest worst-group velocity RMSE ratio over the CV filter's best, among the pairs whose
    position lag is no more than the CV filter's + LAG_SLACK_MS ("at no more latency")."""
    tuner = Tuner(args, desc, model, traj)
    cv, cv_summary = tune_cv(tuner)
    cv_best = {g: cv_summary[g]["rmse_per_grid_value"][f"{cv[g]:.4g}"] for g in GROUPS}
    cv_lin = dict.fromkeys(GROUPS, CV_BASE) | {"linear": cv["linear"]}
    cv_lag = tuner.rows[cv_key(cv_lin)]["lag_ms"]
    lag_max = cv_lag + LAG_SLACK_MS
    shapes = {
        shape: tune_2d(
            tuner,
            f"model_{shape}",
            MODEL_ACCEL_GRID,
            MODEL_DIST_GRID if shape == "iso" else MODEL_FORCE_GRID,
            lambda a, b, _s=shape: model_config(a, b, shape=_s),
            cv_best,
            lag_max,
        )
        for shape in ("iso", "force")
    }
    shape = min(shapes, key=lambda s: shapes[s]["worst_group_ratio"])
    accel, dist = shapes[shape]["best"]
    mb = {"accel": accel, "dist": dist, "shape": shape}
    kd_grid = [dist / 10.0, dist / 3.0, dist, dist * 3.0]
    k = tune_2d(
        tuner,
        f"kappa_{shape}",
        KAPPA_GRID,
        kd_grid,
        lambda kap, b: model_config(accel, b, kap, shape=shape),
        cv_best,
        lag_max,
    )
    mk = {"accel": accel, "dist": k["best"][1], "kappa": k["best"][0], "shape": shape}
    summary = {
        "selection": "lowest worst-group velocity RMSE / the CV filter's best, among lag <= "
        f"the CV filter's + {LAG_SLACK_MS} ms ({cv_lag:.3f} ms)",
        "cv": cv_summary,
        "cv_best_rmse": cv_best,
        "cv_lag_ms": cv_lag,
        "model": shapes,
        "model_shape": shape,
        "force_scale": k,
        "tuning_flights": tuner.flights,
        "wall_s": tuner.wall_s,
        "edge_warnings": tuner.edge_warnings,
    }
    return cv, mb, mk, summary


def reference_config(ref, cfg: FilterConfig):
    """The reference filter with the same parameters (the fields it has)."""
    names = {f.name for f in dataclasses.fields(ref.FilterConfig)}
    return ref.FilterConfig(**{k: v for k, v in dataclasses.asdict(cfg).items() if k in names})


def parse_config(spec: str) -> tuple[str, dict]:
    """`NAME:FIELD=VALUE,...` -> (NAME, fields typed as FilterConfig's defaults); an unknown
    field or a name taken by the benchmark's own filters is an error."""
    name, sep, body = spec.partition(":")
    if not sep or not name or name.startswith(("model", "cv_")):
        raise SystemExit(f"--config {spec!r}: NAME:FIELD=VALUE,... (NAME not model*/cv_*)")
    fields = {f.name: f for f in dataclasses.fields(FilterConfig)}
    kw = {}
    for item in filter(None, body.split(",")):
        k, sep, v = item.partition("=")
        if not sep or k not in fields:
            raise SystemExit(f"--config {spec!r}: {item!r} is not FIELD=VALUE of FilterConfig")
        d = getattr(FilterConfig(), k)
        kw[k] = (v.lower() in ("1", "true")) if isinstance(d, bool) else type(d)(v)
    return name, kw


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=80.0)
    ap.add_argument("--plant", choices=("model", "sim"), default="model")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--mass-scale", type=float, default=1.1)
    ap.add_argument("--realism", default="paper")
    ap.add_argument("--tag", default="", help="results file suffix (default: none)")
    ap.add_argument(
        "--config",
        action="append",
        default=[],
        metavar="NAME:FIELD=VALUE,...",
        help="one more filter in the comparison flight: the flight graph's settings with these "
        "FilterConfig fields (repeatable), e.g. df_0.1:disturbance_force_density=0.1",
    )
    args = ap.parse_args()
    global INPUT_LAG_S
    INPUT_LAG_S = 0.0 if args.plant == "model" else graph_config().input_lag_s
    desc = load_description("3dsr")
    model = FprModel(desc)
    traj = load_trajectory("table2", joint_names=desc.joint_names)
    load0 = list(os.getloadavg())
    cv, mb, mk, tuning = tune(args, desc, model, traj)
    ref = load_reference()
    defaults = base_config()
    tuned_cfg = model_config(mb["accel"], mb["dist"], shape=mb["shape"])
    tuned_k_cfg = model_config(mk["accel"], mk["dist"], mk["kappa"], shape=mk["shape"])
    filters = {
        "model": FprKalmanFilter(model, defaults),
        "model_tuned": FprKalmanFilter(model, tuned_cfg),
        "model_tuned_kappa": FprKalmanFilter(model, tuned_k_cfg),
        "model_reference": ref.FprKalmanFilter(model, reference_config(ref, defaults)),
        "model_numerical_F": FprKalmanFilter(
            model, dataclasses.replace(defaults, transition="numerical")
        ),
        "cv_tuned": FprKalmanFilter(model, cv_config(cv["linear"], cv["angular"], cv["joint"])),
    }
    extra = {name: base_config(**kw) for name, kw in map(parse_config, args.config)}
    filters |= {name: FprKalmanFilter(model, c) for name, c in extra.items()}
    log = CallLog(filters["model"])
    log_k = CallLog(filters["model_tuned_kappa"])
    traces, vt, wall = flight(args, desc, model, traj, filters)
    rows = rms_rows(traces, filters, vt)
    c = rows["cv_tuned"]
    isolated = isolated_step_times(model, defaults, log, repeats=3, flown=filters["model"])
    isolated_cold = isolated_step_times(
        model, defaults, log, repeats=1, flown=filters["model"], cold=True
    )
    isolated_k = isolated_step_times(
        model,
        tuned_k_cfg,
        log_k,
        repeats=3,
        flown=filters["model_tuned_kappa"],
    )

    def vel_ratios(m: dict) -> dict:
        return {
            f"{g}_velocity_rmse_over_cv": m[metric] / c[metric] for g, metric in GROUPS.items()
        } | {"position_rmse_over_cv": m["position_m"] / c["position_m"]}

    m, mt, r = rows["model"], rows["model_tuned"], rows["model_reference"]
    mtk = rows["model_tuned_kappa"]
    ratios = {
        "model_tuned_over_cv_tuned": vel_ratios(mt),
        "model_tuned_kappa_over_cv_tuned": vel_ratios(mtk),
        "model_defaults_over_cv_tuned": vel_ratios(m),
        **{f"{name}_over_cv_tuned": vel_ratios(rows[name]) for name in extra},
        "step_cpu_median_reference_over_model": r["step_cpu_us_median"] / m["step_cpu_us_median"],
        "step_median_reference_over_model": r["step_us_median"] / m["step_us_median"],
    }
    if args.plant == "sim":
        flight_txt = f"Table 2 reference, {args.duration:.0f} s, fpr_sim realism {args.realism!r}"
    else:
        flight_txt = (
            f"Table 2 reference, {args.duration:.0f} s, model plant with masses "
            f"x{args.mass_scale:g}"
        )
    out = {
        "benchmark": "bench_estimator",
        "command": "python benchmarks/bench_estimator.py " + " ".join(sys.argv[1:]),
        "flight": f"{flight_txt}, seed {args.seed}",
        "mocap": "200 Hz, 1 mm / 0.5 deg, 5 ms latency, 1 % drops",
        "tuning": tuning,
        "cv_tuned_densities": cv,
        "model_tuned_densities": mb,
        "model_tuned_kappa_densities": mk,
        "model_tuned_kappa_final_force_scale": float(filters["model_tuned_kappa"].force_scale),
        "defaults": {
            k: getattr(defaults, k)
            for k in (
                "accel_density_linear",
                "accel_density_angular",
                "accel_density_joint",
                "disturbance_density",
                "disturbance_force_density",
                "force_scale_density",
                "input_lag_s",
            )
        },
        "edge_warnings": tuning["edge_warnings"],
        "extra_configs": dict(map(parse_config, args.config)),
        "results": rows,
        "ratios": ratios,
        "targets": {
            "velocity_rmse_ratio_max": 0.5,
            "step_p99_us_max": 200.0,
            # per velocity group (linear, angular, joint) and all of them together
            "velocity_ratio_met_tuned": {
                g: ratios["model_tuned_over_cv_tuned"][f"{g}_velocity_rmse_over_cv"] <= 0.5
                for g in GROUPS
            },
            "velocity_ratio_met_defaults": {
                g: ratios["model_defaults_over_cv_tuned"][f"{g}_velocity_rmse_over_cv"] <= 0.5
                for g in GROUPS
            },
            "velocity_ratio_met_tuned_all_groups": all(
                ratios["model_tuned_over_cv_tuned"][f"{g}_velocity_rmse_over_cv"] <= 0.5
                for g in GROUPS
            ),
            "velocity_ratio_met_tuned_kappa": {
                g: ratios["model_tuned_kappa_over_cv_tuned"][f"{g}_velocity_rmse_over_cv"] <= 0.5
                for g in GROUPS
            },
            "latency_met": mt["lag_ms"] <= c["lag_ms"] + LAG_SLACK_MS,
            "latency_met_kappa": mtk["lag_ms"] <= c["lag_ms"] + LAG_SLACK_MS,
            "step_p99_met_wall": m["step_us_p99"] <= 200.0,
            "step_p99_met_cpu": m["step_cpu_us_p99"] <= 200.0,
            "step_p99_met_isolated_wall": isolated["step_us_p99"] <= 200.0,
            "step_p99_met_isolated_cpu": isolated["step_cpu_us_p99"] <= 200.0,
            "step_p99_met_isolated_kappa_wall": isolated_k["step_us_p99"] <= 200.0,
        },
        "model_step_isolated": isolated,
        "model_step_isolated_cold_caches": isolated_cold,
        "model_tuned_kappa_step_isolated": isolated_k,
        "wall_s": {
            "tuning_flights": tuning["wall_s"],
            "comparison_flight": wall,
        },
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_1_5_15_at_start": load0,
        "load_average_1_5_15_at_end": list(os.getloadavg()),
    }
    RESULTS.mkdir(exist_ok=True)
    stem = "bench_estimator" + (f"_{args.tag}" if args.tag else "")
    (RESULTS / f"{stem}.json").write_text(json.dumps(out, indent=2))

    def pick(t: dict) -> str:
        (a, b), (ba, bb) = t["best"], t["bracketed"]
        return (
            f"{a:.4g} ({'bracketed' if ba else 'AT AN EDGE'}) x {b:.4g} "
            f"({'bracketed' if bb else 'AT AN EDGE'}), worst group {t['worst_group_ratio']:.3f}, "
            f"lag {t['lag_ms']:.2f} ms"
        )

    cv_txt = ", ".join(
        f"{g} {v['density']:.4g} ({'bracketed' if v['bracketed'] else 'AT AN EDGE'})"
        for g, v in tuning["cv"].items()
    )
    tm = tuning["model"]
    edge_lines = [f"**{w}**" for w in tuning["edge_warnings"]]
    edge_lines += [""] if edge_lines else []
    lines = [
        f"# {stem}",
        "",
        f"`{out['command']}`",
        "",
        f"{out['flight']}; MOCAP {out['mocap']}.",
        "",
        f"Tuned on the same data ({tuning['tuning_flights']} tuning flights; grids at an edge "
        f"widened up to {MAX_WIDENINGS} times): CV acceleration densities per group from "
        f"{CV_GRID} (others at {CV_BASE}): {cv_txt}. Model filter ({tuning['selection']}), "
        f"white acceleration x isotropic disturbance density: {pick(tm['iso'])}; white "
        f"acceleration x force-shaped disturbance density: {pick(tm['force'])}; kept: "
        f"{tuning['model_shape']}. `model_tuned_kappa`: kappa x disturbance density at that "
        f"acceleration and shape: {pick(tuning['force_scale'])}; its kappa at the end of the "
        f"flight {out['model_tuned_kappa_final_force_scale']:.4f} (plant masses "
        f"x{args.mass_scale:g}). `model` = the flight graph's defaults (FilterConfig() = "
        f"config/params/estimator.yaml, input_lag_s {INPUT_LAG_S:g} for this plant: "
        f"{out['defaults']}), not tuned on this data. "
        "`model_reference` is the filter as first written (no kappa: for the "
        "step time).",
        "",
        *edge_lines,
        "| filter | pos RMSE [mm] | rot RMSE [deg] | joint RMSE [deg] | lin vel RMSE [mm/s] | "
        "ang vel RMSE [deg/s] | joint vel RMSE [deg/s] | lag [ms] | outliers | "
        "step median [us] | step p99 [us] | step CPU median [us] | step CPU p99 [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['position_m'] * 1e3:.3f} | {np.degrees(r['rotation_rad']):.3f} | "
            f"{np.degrees(r['joint_rad']):.3f} | {r['linear_velocity_m_s'] * 1e3:.2f} | "
            f"{np.degrees(r['angular_velocity_rad_s']):.2f} | "
            f"{np.degrees(r['joint_velocity_rad_s']):.2f} | {r['lag_ms']:.2f} | "
            f"{r['outliers_rejected']} | "
            f"{r['step_us_median']:.0f} | {r['step_us_p99']:.0f} | "
            f"{r['step_cpu_us_median']:.0f} | {r['step_cpu_us_p99']:.0f} |"
        )
    la0, la1 = out["load_average_1_5_15_at_start"], out["load_average_1_5_15_at_end"]
    lines += [
        "",
        f"Machine: {out['machine']}, {out['cpus']} CPUs, load average (1/5/15 min) "
        f"{la0[0]:.1f}/{la0[1]:.1f}/{la0[2]:.1f} at the start, "
        f"{la1[0]:.1f}/{la1[1]:.1f}/{la1[2]:.1f} at the end; wall "
        f"{tuning['wall_s']:.0f} s (tuning) + {wall:.0f} s "
        "(comparison).",
        "",
        "Ratios (same run):",
        "",
    ]
    for k, v in ratios.items():
        if isinstance(v, dict):
            lines.append(f"- {k}: " + ", ".join(f"{kk} {vv:.3f}" for kk, vv in v.items()))
        else:
            lines.append(f"- {k}: {v:.3f}")
    lines += [
        "",
        f"`model` filter step replayed in isolation (the flight's calls to it, back to back into "
        f"a fresh filter, {isolated['repeats']} times, {isolated['steps']} steps; in the loop "
        "above the plant and controller run between its calls): median "
        f"{isolated['step_us_median']:.0f} us, p99 {isolated['step_us_p99']:.0f} us (CPU "
        f"{isolated['step_cpu_us_median']:.0f} / {isolated['step_cpu_us_p99']:.0f} us). "
        "The same with a 32 MB read before each step (cold caches, as in a node that shares the "
        f"CPUs with the graph): median {isolated_cold['step_us_median']:.0f} us, p99 "
        f"{isolated_cold['step_us_p99']:.0f} us (CPU {isolated_cold['step_cpu_us_median']:.0f} / "
        f"{isolated_cold['step_cpu_us_p99']:.0f} us). `model_tuned_kappa` replayed the same way: "
        f"median {isolated_k['step_us_median']:.0f} us, p99 {isolated_k['step_us_p99']:.0f} us "
        f"(CPU {isolated_k['step_cpu_us_median']:.0f} / {isolated_k['step_cpu_us_p99']:.0f} us).",
    ]
    lines += ["", f"Targets: {json.dumps(out['targets'])}", ""]
    (RESULTS / f"{stem}.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
