"""benchmarks/figures.py (issue 32: the README's and docs' figures come from
benchmarks/results/*.json, never by hand): the estimator's result files have extractors that
read them, and
the flight graph's filter per coordinate group that it derives from the results is the one the
graph runs (docs/estimator.md, "Filter per group": the model filter on every group, and the
estimator has no per-group switch)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

import figures  # noqa: E402


def test_the_estimators_result_files_have_extractors_that_read_them():
    # rows() runs every extractor on its file: a result whose keys changed raises here
    rows = figures.rows(figures.RESULTS)
    estimator = {name for name, *_ in rows if "estimator" in name}
    assert "bench_estimator_floor.json" in estimator
    orphans = [n for n, _, measured, _ in rows if n in estimator and "no extractor" in measured]
    assert not orphans, f"estimator result files figures.py cannot print: {orphans}"


def test_the_filter_chosen_per_group_from_the_results_is_the_graphs():
    from fpr_bringup.graph import load_graph

    floor = json.loads((figures.RESULTS / "bench_estimator_floor.json").read_text())
    choice = {g: figures.filter_choice(floor, g) for g in figures.GROUPS}
    node = next(n for n in load_graph("flight").nodes if n.name == "fpr_estimator")
    assert node.effective_parameters()["model_based"] is True
    assert choice == dict.fromkeys(figures.GROUPS, "model"), (
        f"the results choose {choice}: the graph runs the model filter on every group "
        "(docs/estimator.md, Filter per group)"
    )
