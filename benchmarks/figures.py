"""The README's and docs' benchmark figures, generated from benchmarks/results/*.json (never
copied by hand): one Markdown table row per result file, each with the time of its run.

    python benchmarks/figures.py [--results DIR] [--check FILE ...]

prints `| benchmark | measured (date) | target |` rows for every result file it knows (a file it
has no extractor for is listed as such, so a new benchmark cannot go unnoticed). `--check FILE`
also reports, per row, whether FILE contains its figures (every number in the row's "measured"
cell, as printed); exit status 1 when a row's figures are missing from a checked file.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
GROUPS = ("linear", "angular", "joint")


def _date(d: dict) -> str:
    m = d.get("machine")
    for t in (
        d.get("time_utc"),
        d.get("date_utc"),
        m.get("time_utc") if isinstance(m, dict) else None,
    ):
        if t:
            return str(t)[:16].replace("T", " ")
    return "undated"


def _ratios(r: dict) -> str:
    return " / ".join(f"{r[f'{g}_velocity_rmse_over_cv']:.2f}" for g in GROUPS)


def estimator(d: dict) -> list[tuple[str, str, str]]:
    """Velocity RMSE ratios model / tuned CV (linear / angular / joint) and the step time."""
    r, t = d["ratios"], d["results"]
    flight = d.get("flight", "")
    lag = f"lag {t['model']['lag_ms']:.2f} vs {t['cv_tuned']['lag_ms']:.2f} ms"
    rows = [
        (
            f"`bench_estimator.py` velocity RMSE model / tuned CV, linear / angular / joint "
            f"({flight})",
            f"flight graph's settings {_ratios(r['model_defaults_over_cv_tuned'])} ({lag}); "
            f"tuned on the data {_ratios(r['model_tuned_over_cv_tuned'])}; tuned with kappa "
            f"{_ratios(r['model_tuned_kappa_over_cv_tuned'])}",
            "≤ 0.5 on every group",
        )
    ]
    iso, cold = d["model_step_isolated"], d["model_step_isolated_cold_caches"]
    m = t["model"]
    rows.append(
        (
            "`bench_estimator.py` filter step (predict + update), flight graph's settings",
            f"replayed alone median {iso['step_us_median']:.0f} µs, p99 {iso['step_us_p99']:.0f} "
            f"µs; cold caches {cold['step_us_median']:.0f} / {cold['step_us_p99']:.0f} µs; in "
            f"the benchmark's loop {m['step_us_median']:.0f} / {m['step_us_p99']:.0f} µs",
            f"p99 ≤ {d['targets']['step_p99_us_max']:.0f} µs",
        )
    )
    return rows


def estimator_flight(d: dict) -> list[tuple[str, str, str]]:
    """The filter step in a flight, from the estimator node's own /diagnostics."""
    st = d["stats"]
    return [
        (
            "fpr_estimator's filter step in a Table 2 flight (its /diagnostics, median report)",
            f"median {st['filter_step_us_median']['median']:.0f} µs, p99 "
            f"{st['filter_step_us_p99']['median']:.0f} µs wall; CPU "
            f"{st['filter_step_cpu_us_median']['median']:.0f} / "
            f"{st['filter_step_cpu_us_p99']['median']:.0f} µs",
            f"p99 ≤ {d['target_p99_us']:.0f} µs",
        )
    ]


def estimator_floor(d: dict) -> list[tuple[str, str, str]]:
    """The best linear estimator of the paper profile's gusts over the tuned CV filter."""
    fl, cv = d["bench"]["floor_gusts"], d["bench_paper_profile"]["cv_tuned"]
    pp, mp = d["bench_paper_profile"], d["bench_model_plant"]
    graph = next(
        r
        for r in d["bench"]["design_sweep_d_f"].values()
        if r["d_f"] == d["graph_d_f"] and list(r["accel"]) == list(d["design_white_accel"])
    )
    return [
        (
            "`bench_estimator_floor.py` velocity error bound / tuned CV, linear / angular / joint "
            "(paper profile's gusts, bench MOCAP)",
            "best linear estimator "
            + " / ".join(f"{fl[g] / cv[g]:.2f}" for g in GROUPS)
            + "; the graph's densities "
            + " / ".join(f"{graph['gusts'][g] / cv[g]:.2f}" for g in GROUPS),
            "≤ 0.5 on every group: out of reach",
        ),
        (
            "the flight graph's filter per group (docs/estimator.md): velocity RMSE / tuned CV "
            "on the paper profile, its floor, and on the model plant",
            "; ".join(
                f"{g}: {filter_choice(d, g)} ({pp['model'][g] / pp['cv_tuned'][g]:.2f}, floor "
                f"{fl[g] / cv[g]:.2f}; model plant {mp['model'][g] / mp['cv_tuned'][g]:.2f})"
                for g in GROUPS
            ),
            "model below 1 on the paper profile",
        ),
    ]


def filter_choice(d: dict, group: str) -> str:
    """The filter the flight graph uses on a coordinate group (docs/estimator.md, "Filter per
    group"): the model filter where, with the graph's settings, its velocity RMSE is below the
    tuned CV filter's on the paper profile (the plant the graph flies; the model plant has no
    gusts), else the CV filter."""
    pp = d["bench_paper_profile"]
    return "model" if pp["model"][group] < pp["cv_tuned"][group] else "CV"


def estimator_step(d: dict) -> list[tuple[str, str, str]]:
    """The filter step replayed, before and after, per mode."""
    cells = []
    for mode, per in d["results"].items():
        cells.append(
            f"{mode} "
            + " -> ".join(f"{s['median_us']:.0f} / {s['p99_us']:.0f} µs" for s in per.values())
        )
    return [
        (
            f"`bench_estimator_step.py` filter step median / p99, {d['before']} -> this tree",
            "; ".join(cells),
            "p99 ≤ 200 µs",
        )
    ]


def estimator_step_flights(d: dict) -> list[tuple[str, str, str]]:
    """The filter step in whole-graph flights, per flight (its /diagnostics, median report)."""
    cells = [
        f"{r['flight']}: {r['stats']['filter_step_us_median']['median']:.0f} / "
        f"{r['stats']['filter_step_us_p99']['median']:.0f} µs (CPU p99 "
        f"{r['stats']['filter_step_cpu_us_p99']['median']:.0f} µs, load {r['load_1min']})"
        for r in d["runs"]
    ]
    return [
        (
            "fpr_estimator's filter step median / p99 in Table 2 flights",
            "; ".join(cells),
            "p99 ≤ 200 µs",
        )
    ]


def model(d: dict) -> list[tuple[str, str, str]]:
    r = d["results"]
    return [
        (
            "`bench_model.py` one evaluation + alpha_f",
            f"median {r['fpr_model']['median_us']:.1f} µs, p99 {r['fpr_model']['p99_us']:.1f} µs "
            f"(MuJoCo {r['mujoco']['median_us']:.1f} µs)",
            f"median ≤ {d['target_median_us']:.0f} µs",
        )
    ]


def controller_step(d: dict) -> list[tuple[str, str, str]]:
    r = d["results"]["controller_step"]
    return [
        (
            "`bench_controller_step.py`",
            f"median {r['median_us']:.0f} µs, p99 {r['p99_us']:.0f} µs",
            f"p99 ≤ {d['target_p99_us']:.0f} µs",
        )
    ]


def mocap_solver(d: dict) -> list[tuple[str, str, str]]:
    out = []
    for name, s in d["solvers"].items():
        sd = s["sd"]
        rot = max(sd["rot x"], sd["rot y"], sd["rot z"])
        legs = max(v for k, v in sd.items() if re.fullmatch(r"q\d+", k))
        out.append(
            f"{name}: error sd rotation ≤ {math.degrees(rot):.3f}°, legs ≤ "
            f"{math.degrees(legs):.3f}°, solve median {s['time']['median_us']:.0f} µs, p99 "
            f"{s['time']['p99_us']:.0f} µs"
        )
    return [("`bench_mocap_solver.py`", "; ".join(out), "—")]


def sim_rtf(d: dict) -> list[tuple[str, str, str]]:
    r = d["results"]
    ideal = next(v for k, v in r.items() if "ideal" in k and "default" in k)
    paper = next(v for k, v in r.items() if "paper" in k)
    return [
        (
            "`bench_sim_rtf.py` ideal / paper profile",
            f"{ideal['median_rtf']:.1f}× / {paper['median_rtf']:.1f}× real time",
            f"≥ {d['meta']['target_rtf']:.0f}×",
        )
    ]


def bridge_latency(d: dict) -> list[tuple[str, str, str]]:
    return [
        (
            "`bench_bridge_latency.py` command -> SET_ATTITUDE_TARGET",
            f"median {d['median_ms']:.2f} ms, p99 {d['p99_ms']:.2f} ms",
            f"median ≤ {d['target_median_ms']:g} ms",
        )
    ]


def seeds(d: dict) -> list[tuple[str, str, str]]:
    mins = d["summary"]["min"]
    low = min(mins, key=mins.get)
    return [
        (
            f"`bench_seeds.py` baseline / ours over seeds {[s['seed'] for s in d['seeds']]}",
            "minimum ratio " + ", ".join(f"{k} {v:.2f}" for k, v in mins.items()),
            f"≥ {d['target_ratio']:g}× (lowest: {low} {mins[low]:.2f})",
        )
    ]


def flight(d: dict) -> list[tuple[str, str, str]]:
    runs = d["runs"]
    cells = []
    for r in runs:
        if r["controller"] != "cascade" or r["profile"] != "paper":
            continue
        t3 = r["table3"]
        legs = " / ".join(f"{t3[k]['mean_abs_error']:.2f}" for k in t3 if k.startswith("leg"))
        lat = r["latency_to_relay_send"]["pooled"]["total"]
        cells.append(
            f"{r['mode']}: roll {t3['roll']['mean_abs_error']:.2f}°, legs {legs}°, x "
            f"{t3['x']['mean_abs_error'] * 100:.2f} cm, wall {r['trajectory_wall_s']:.0f} s, "
            f"latency median {lat['median_ms']:.2f} ms"
        )
    base = {r["profile"]: r for r in runs if r["controller"] == "baseline"}
    ours = {
        r["profile"]: r for r in runs if r["controller"] == "cascade" and r["mode"] == "lockstep"
    }
    if "paper" in base and "paper" in ours:
        b, o = base["paper"]["table3"], ours["paper"]["table3"]
        ratio = {k: b[k]["mean_abs_error"] / o[k]["mean_abs_error"] for k in o}
        low = min(ratio, key=ratio.get)
        cells.append(f"baseline / ours (paper, lockstep) lowest {low} {ratio[low]:.2f}")
    return [
        ("`bench_flight.py` Table 2, cascade on the paper profile per mode", "; ".join(cells), "")
    ]


EXTRACTORS: dict[str, Callable[[dict], list[tuple[str, str, str]]]] = {
    "bench_estimator": estimator,
    "bench_estimator_flight": estimator_flight,
    "bench_estimator_floor": estimator_floor,
    "bench_estimator_step": estimator_step,
    "estimator_step_flights": estimator_step_flights,
    "bench_model": model,
    "bench_controller_step": controller_step,
    "bench_mocap_solver": mocap_solver,
    "bench_sim_rtf": sim_rtf,
    "bridge_latency": bridge_latency,
    "bench_seeds": seeds,
    "bench_flight": flight,
}


def extractor(stem: str) -> Callable[[dict], list[tuple[str, str, str]]] | None:
    """The extractor of a result file: its name, or the longest known name it starts with
    (bench_estimator_sim, bench_flight_fit)."""
    known = [k for k in EXTRACTORS if stem == k or stem.startswith(k + "_")]
    return EXTRACTORS[max(known, key=len)] if known else None


def rows(results: Path) -> list[tuple[str, str, str, str]]:
    """(file, benchmark, measured with its date, target) per row, files in name order."""
    out = []
    for p in sorted(results.glob("*.json")):
        d = json.loads(p.read_text())
        fn = extractor(p.stem)
        if fn is None:
            out.append((p.name, f"`{p.name}`", "(no extractor in benchmarks/figures.py)", ""))
            continue
        for bench, measured, target in fn(d):
            out.append((p.name, bench, f"{measured} ({_date(d)} UTC, `{p.name}`)", target))
    return out


def numbers(text: str) -> list[str]:
    return re.findall(r"\d+\.\d+", text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--check", type=Path, nargs="*", default=[], metavar="FILE")
    args = ap.parse_args(argv)
    table = rows(args.results)
    print("| benchmark | measured | target |")
    print("|---|---|---|")
    for _, bench, measured, target in table:
        print(f"| {bench} | {measured} | {target} |")
    status = 0
    for f in args.check:
        text = f.read_text()
        print(f"\n{f}:")
        for name, bench, measured, _ in table:
            missing = [n for n in numbers(measured.rsplit(" (", 1)[0]) if n not in text]
            if missing:
                status = 1
            print(f"- {name}: {bench}: " + (f"MISSING {missing}" if missing else "all present"))
    return status


if __name__ == "__main__":
    sys.exit(main())
