"""Guard (issue 32): the dynamic-model filter's velocity RMSE is below a constant-velocity
filter's on every group (linear, angular, joint), in a short seeded flight of bench_estimator's
two plants, one flight carrying the model filter and CV filters over a density grid. The CV
filter's best grid value per group is the reference, and it must not sit at an edge of the grid
(else the grid, not the CV filter, set the bar).

- fpr_sim's paper profile (flown by the cascade controller on the true state): the flight graph's
  own estimator settings (estimator.yaml with flight.yaml's overrides), the ones it flies with.
- the model plant (masses x 1.1, commanded forces applied at once): the graph's settings with
  this plant's noise densities (PLANT_MODEL_DENSITIES: its unmodelled acceleration is a constant
  mass error, where the graph's force-shaped disturbance density, chosen for the gusts of the
  paper profile, makes the angular and joint velocity worse than the CV filter's:
  benchmarks/results/bench_estimator.md, row `model`).

bench_estimator.py's full run tunes both filters and gives the ratios (target <= 0.5).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]

#: CV acceleration densities, every group at once (the groups are decoupled in the CV filter)
CV_GRID = [0.01, 0.02, 0.035, 0.06, 0.1, 0.17, 0.3, 0.5, 1.0]
#: the model plant's densities on top of the graph's settings: white acceleration and force-shaped
#: disturbance near the benchmark's tuning on that plant, kappa for its mass error
PLANT_MODEL_DENSITIES = {
    "accel_density_linear": 0.016,
    "accel_density_angular": 0.016,
    "accel_density_joint": 0.016,
    "disturbance_density": 0.0,
    "disturbance_force_density": 0.003,
    "force_scale_density": 0.001,
}


def _bench():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import bench_estimator
        import bench_tracking
    finally:
        sys.path.pop(0)
    return bench_estimator, bench_tracking


@pytest.mark.parametrize(("plant", "seed"), [("model", 7), ("sim", 0)])
def test_model_filter_velocity_beats_cv_on_every_group(plant, seed):
    be, bt = _bench()
    from fpr_estimator.kalman import FilterConfig, FprKalmanFilter
    from fpr_model.description import load_description
    from fpr_model.model import FprModel
    from fpr_model.trajectory import load_trajectory

    desc = load_description("3dsr")
    model = FprModel(desc)
    traj = load_trajectory("table2", joint_names=desc.joint_names)
    graph = bt.graph_filter_config()
    # the model plant applies the commanded forces at once (no attitude loop to lag them)
    lag = 0.0 if plant == "model" else graph.input_lag_s
    cfg = dataclasses.replace(graph, input_lag_s=lag)
    if plant == "model":
        cfg = dataclasses.replace(cfg, **PLANT_MODEL_DENSITIES)
    filters = {"graph": FprKalmanFilter(model, cfg)}
    for s in CV_GRID:
        cfg = FilterConfig(
            model_based=False,
            input_lag_s=lag,
            cv_accel_density_linear=s,
            cv_accel_density_angular=s,
            cv_accel_density_joint=s,
        )
        filters[f"cv_{s:g}"] = FprKalmanFilter(model, cfg)
    args = SimpleNamespace(plant=plant, duration=30.0, seed=seed, mass_scale=1.1, realism="paper")
    traces, _, _ = be.flight(args, desc, model, traj, filters)
    rows = {k: tr.rms(t0=1.0) for k, tr in traces.items()}
    for group, metric in be.GROUPS.items():
        cv = [rows[f"cv_{s:g}"][metric] for s in CV_GRID]
        k = int(np.argmin(cv))
        assert 0 < k < len(CV_GRID) - 1, f"{plant} {group}: CV best at the grid's edge {cv}"
        m = rows["graph"][metric]
        assert m < cv[k], (
            f"{plant} {group}: the model filter's {m:.5f} is not below the best CV "
            f"filter's {cv[k]:.5f} (density {CV_GRID[k]:g}): ratio {m / cv[k]:.3f}"
        )


def test_graph_design_is_near_the_best_linear_estimator_of_the_gusts():
    """The graph's noise densities against the bound of bench_estimator_floor.py: on the paper
    profile's gusts (linearised at the nominal configuration, bench_estimator's MOCAP noise) the
    graph's design is within 10 % of the best linear estimator's velocity error on every group,
    and that best is above 0.5x the CV filter's (the issue's target is out of reach there:
    benchmarks/results/bench_estimator_floor.md) - so a change of the densities that drifts
    from the gusts' optimum, or of the bound's model, shows here."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import bench_estimator_floor as bf
    finally:
        sys.path.pop(0)
    import yaml

    from fpr_estimator.kalman import FilterConfig
    from fpr_model.description import load_description
    from fpr_model.forward_terms import force_acceleration_map
    from fpr_model.model import FprModel

    gusts = yaml.safe_load((REPO / "config/params/realism.yaml").read_text())
    gusts = gusts["profiles"]["paper"]["gusts"]
    model = FprModel(load_description("3dsr"))
    G = force_acceleration_map(model, model.nominal_configuration(), np.zeros(model.n_q))
    lin = bf.Linearised(G, bf.MOCAP["bench"])
    truth = lin.gust_truth(gusts["std_n"], gusts["correlation_time_s"])
    floor = lin.floor(gusts["std_n"], gusts["correlation_time_s"])
    c = FilterConfig()
    accel = (c.accel_density_linear, c.accel_density_angular, c.accel_density_joint)
    graph = lin.mismatched(*lin.design(c.disturbance_force_density, accel), truth)
    # the CV filter's tuned error on the paper profile, as bench_estimator measured it
    cv_paper = bf.bench_rows("_sim")["cv_tuned"]
    for g in bf.GROUPS:
        assert floor[g] <= graph[g] <= 1.1 * floor[g], (g, graph[g], floor[g])
        assert floor[g] > 0.5 * cv_paper[g], (g, floor[g], cv_paper[g])
