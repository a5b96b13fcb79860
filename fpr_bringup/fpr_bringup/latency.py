"""Where the MOCAP -> set-point latency goes: the nodes' stamp traces joined hop by hop (issue 8).

Each node on the path writes a trace (fpr_model.stamp_trace: stamp, the stamp it answers,
CLOCK_MONOTONIC after the publication). A set-point the relay sent for stamp t_k is walked
back: the controller's set-points stamped t_k, the estimator's state stamped t_k and the
MOCAP configuration it answered (stamped with the exposure time), and the simulator's frame of
that exposure. The hops are the differences of those wall times; "total" is the issue's
latency, a MOCAP frame's publication to the SET_ATTITUDE_TARGET leaving the relay. Only the
first publication of a stamp counts (the relay re-sends a set-point on its tick).

The same traces split each lockstep period's wall time in two (:func:`period_split`): the
*graph* part, a frame's publication to the last relay's set-point answering it, and the
*simulator* part, that last set-point to the next frame's publication (one UDP hop, the
simulator's wake-up, the physics step and the outputs it publishes before the frame). Their
sum is the period: the flight's wall time is the number of periods times it.

`python -m fpr_bringup.latency <flight output dir>` prints both tables.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# the path in order: the node whose trace file is trace/<name>.json, and its hop's label
PATH = ("fpr_sim", "fpr_mocap", "fpr_estimator", "fpr_controller")
HOPS = ("mocap", "estimator", "controller", "relay")


def _key(stamp_s: float) -> int:
    return int(round(stamp_s * 1e6))  # us: stamps are ns integers, round-tripped through float


def load_trace(path: str | Path) -> dict[int, tuple[int, int]]:
    """{stamp [us]: (answered stamp [us], wall [ns])}, the first publication of each stamp."""
    doc = json.loads(Path(path).read_text())
    out: dict[int, tuple[int, int]] = {}
    for s, a, w in zip(doc["stamp_s"], doc["answers_s"], doc["wall_ns"], strict=True):
        k = _key(s)
        if k not in out:
            out[k] = (_key(a), int(w))
    return out


def hop_latencies(
    sim: dict, mocap: dict, estimator: dict, controller: dict, relay: dict
) -> dict[str, np.ndarray]:
    """Per hop and in total [ms], one value per set-point of `relay` traced back to a frame."""
    rows = []
    for stamp, (_, w_relay) in relay.items():
        c = controller.get(stamp)
        e = estimator.get(stamp)
        if c is None or e is None:
            continue
        m = mocap.get(e[0])
        if m is None:
            continue
        f = sim.get(e[0])
        if f is None:
            continue
        rows.append((f[1], m[1], e[1], c[1], w_relay))
    if not rows:
        return {h: np.empty(0) for h in (*HOPS, "total")}
    w = np.asarray(rows, dtype=np.int64)
    d = np.diff(w, axis=1) * 1e-6
    out = {h: d[:, i] for i, h in enumerate(HOPS)}
    out["total"] = (w[:, -1] - w[:, 0]) * 1e-6
    return out


@dataclass(frozen=True)
class Traces:
    """A flight's stamp traces (load_trace): the PATH nodes' by name, and each relay's."""

    path: dict[str, dict[int, tuple[int, int]]]
    relays: dict[str, dict[int, tuple[int, int]]]


def load_traces(output: str | Path, nodes: tuple[str, ...] = PATH) -> Traces:
    """The traces under <output>/trace: one per node of `nodes` (PATH: all) and one per relay
    (FileNotFoundError naming a missing file)."""
    d = Path(output) / "trace"
    path = {n: load_trace(d / f"{n}.json") for n in nodes}
    relays = {f.stem: load_trace(f) for f in sorted(d.glob("relay*.json"))}
    return Traces(path=path, relays=relays)


def _traces(output_or_traces: str | Path | Traces, nodes: tuple[str, ...]) -> Traces:
    if not isinstance(output_or_traces, Traces):
        return load_traces(output_or_traces, nodes)
    missing = [n for n in nodes if n not in output_or_traces.path]
    if missing:
        raise FileNotFoundError(f"traces loaded without {missing}")
    return output_or_traces


def flight_latency(output: str | Path | Traces) -> dict:
    """Median and p99 [ms] per hop and in total, per relay and pooled, of a flight's traces
    (its output directory, or its traces loaded once with load_traces)."""
    tr = _traces(output, PATH)
    path = [tr.path[n] for n in PATH]
    per_relay = {name: hop_latencies(*path, relay) for name, relay in tr.relays.items()}
    result: dict = {"per_relay": {}, "pooled": {}}
    for name, hops in per_relay.items():
        result["per_relay"][name] = _stats(hops)
    if per_relay:
        pooled = {h: np.concatenate([p[h] for p in per_relay.values()]) for h in (*HOPS, "total")}
        result["pooled"] = _stats(pooled)
    return result


def answered_frames(sim: dict, estimator: dict, relays: list[dict]) -> list[tuple[int, int, int]]:
    """(frame's index in the simulator's trace, its publication wall [ns], the last relay's
    datagram answering it [ns]) for every frame that every relay answered, in order."""
    index = {k: i for i, k in enumerate(sorted(sim))}
    rows = []
    for stamp in relays[0] if relays else ():
        sends = [r.get(stamp) for r in relays]
        e = estimator.get(stamp)
        if e is None or any(x is None for x in sends) or e[0] not in sim:
            continue
        rows.append((index[e[0]], sim[e[0]][1], max(x[1] for x in sends)))
    rows.sort()
    return rows


def period_split(output: str | Path | Traces) -> dict:
    """Median and p90 [ms] of each lockstep period's graph part (frame published -> the last
    relay's set-point for it sent), its simulator part (that set-point -> the next frame
    published) and the period (frame to frame), over pairs of consecutive frames both
    answered by every relay."""
    tr = _traces(output, ("fpr_sim", "fpr_estimator"))
    sim, est = tr.path["fpr_sim"], tr.path["fpr_estimator"]
    relays = list(tr.relays.values())
    w = np.asarray(answered_frames(sim, est, relays), dtype=np.int64).reshape(-1, 3)
    nxt = np.flatnonzero(np.diff(w[:, 0]) == 1)  # row i and i + 1 are consecutive frames
    parts = {
        "graph": (w[nxt, 2] - w[nxt, 1]) * 1e-6,
        "simulator": (w[nxt + 1, 1] - w[nxt, 2]) * 1e-6,
        "period": (w[nxt + 1, 1] - w[nxt, 1]) * 1e-6,
    }
    return {
        k: {
            "count": int(len(a)),
            "median_ms": float(np.median(a)) if len(a) else None,
            "p90_ms": float(np.percentile(a, 90)) if len(a) else None,
        }
        for k, a in parts.items()
    }


#: period_split's parts, in the order the tables print them
PERIOD_PARTS = ("graph", "simulator", "period")


def period_split_cells(split: dict) -> list[str]:
    """'median (p90)' [ms] of each of PERIOD_PARTS ('-' for a part without samples)."""
    return [
        f"{split[c]['median_ms']:.2f} ({split[c]['p90_ms']:.2f})" if split[c]["count"] else "-"
        for c in PERIOD_PARTS
    ]


def format_period_split(split: dict) -> str:
    """Markdown: one row, median (p90) [ms] of the graph and simulator parts and the period."""
    cells = period_split_cells(split)
    return "\n".join(
        [
            "| frame -> last set-point sent (graph) | -> next frame published (simulator) "
            "| period |",
            "|---|---|---|",
            "| " + " | ".join(cells) + " |",
        ]
    )


def _stats(hops: dict[str, np.ndarray]) -> dict:
    out = {}
    for h, a in hops.items():
        out[h] = {
            "count": int(len(a)),
            "median_ms": float(np.median(a)) if len(a) else None,
            "p99_ms": float(np.percentile(a, 99)) if len(a) else None,
        }
    return out


def format_table(result: dict) -> str:
    """Markdown: one row per relay and the pooled one, median (p99) per hop [ms]."""
    cols = (*HOPS, "total")
    lines = [
        "| set-points of | " + " | ".join(cols) + " |",
        "|---" * (len(cols) + 1) + "|",
    ]
    rows = [*result["per_relay"].items(), ("pooled", result["pooled"])]
    for name, st in rows:
        if not st:
            continue
        cells = [
            f"{st[c]['median_ms']:.3f} ({st[c]['p99_ms']:.2f})" if st[c]["count"] else "-"
            for c in cols
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m fpr_bringup.latency <flight output dir>", file=sys.stderr)
        return 2
    try:
        traces = load_traces(argv[0])
    except FileNotFoundError as exc:
        print(f"fpr_bringup.latency: no trace: {exc}", file=sys.stderr)
        return 1
    print("median (p99) [ms]; hop: from the previous node's publication to this one's")
    print(format_table(flight_latency(traces)))
    print()
    print("lockstep period, median (p90) [ms]")
    print(format_period_split(period_split(traces)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
