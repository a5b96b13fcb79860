"""The headless loop (benchmarks/bench_tracking.py) flies the flight graph's estimator: its
FilterConfig equals the one fpr_estimator builds from the same graph's parameters."""

from __future__ import annotations

import sys
from pathlib import Path

import rclpy
from rclpy.parameter import Parameter

REPO = Path(__file__).resolve().parents[1]


def test_bench_tracking_filter_config_is_the_estimator_nodes():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import bench_tracking
    finally:
        sys.path.pop(0)
    from fpr_bringup.graph import load_graph
    from fpr_estimator.estimator_node import EstimatorNode

    spec = load_graph("flight").node("fpr_estimator")
    params = dict(spec.effective_parameters(), trace_file="")  # no trace file from a test
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = EstimatorNode(
            context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
        )
        try:
            assert node.kf.cfg == bench_tracking.graph_filter_config()
            # and the graph's own override reached both (not only the params file's values)
            assert node.kf.cfg.gate_max_consecutive == spec.parameters["gate_max_consecutive"]
        finally:
            node.destroy_node()
    finally:
        ctx.try_shutdown()
