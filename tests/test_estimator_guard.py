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
