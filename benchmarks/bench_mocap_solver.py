"""fpr_mocap's configuration solver, side by side: the direct path against the fit of the
platform and the drones.

`python benchmarks/bench_mocap_solver.py [--robot 3dsr] [--frames 4000]`

Frames along a slow motion (0.3 rad and 0.3 m over 20 s at 200 Hz, as in Table 2), every body
with the simulator's MOCAP noise (1 mm, 0.5 deg per axis on the world side, config/params/
realism.yaml's `paper`), each frame solved from the last solution as fpr_mocap does. Reported per
solver: the errors' standard deviation against the true q per coordinate, and the wall time of
one `solve` (median, p99). The two solvers alternate frame by frame, so the machine's speed
changes hit both alike.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from _common import machine, stats_us, write_results
from fpr_estimator.bodies import ConfigurationSolver
from fpr_estimator.model_plant import noisy_body_poses
from fpr_model.description import load_description
from fpr_model.model import FprModel


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="3dsr")
    ap.add_argument("--frames", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    model = FprModel(load_description(args.robot))
    sigma_p, sigma_r = 1e-3, math.radians(0.5)
    solvers = {
        "direct": ConfigurationSolver(model, fit_platform_and_drones=False),
        "fit": ConfigurationSolver(model, fit_platform_and_drones=True),
    }
    rng = np.random.default_rng(args.seed)
    q_a = model.nominal_configuration()
    dv = np.concatenate([np.full(3, 0.3), np.full(model.n_q - 3, 0.3)]) / math.sqrt(model.n_q)
    last = {k: q_a.copy() for k in solvers}
    errs: dict[str, list[np.ndarray]] = {k: [] for k in solvers}
    times: dict[str, list[float]] = {k: [] for k in solvers}
    sources: dict[str, dict[bool, int]] = {k: {} for k in solvers}
    clock = time.perf_counter_ns
    for k in range(args.frames):
        q = model.integrate(q_a, dv, k / args.frames)
        poses = noisy_body_poses(solvers["fit"].body_poses(q), rng, sigma_p, sigma_r)
        order = ("direct", "fit") if k % 2 == 0 else ("fit", "direct")
        for name in order:
            t0 = clock()
            res = solvers[name].solve(poses, last[name])
            times[name].append((clock() - t0) / 1000.0)
            if res.q is None:
                raise SystemExit(f"{name}: frame {k} unsolved: {res.message}")
            last[name] = res.q
            errs[name].append(model.difference(q, res.q))
            sources[name][res.refined] = sources[name].get(res.refined, 0) + 1
    coords = ["x", "y", "z", "rot x", "rot y", "rot z"] + [
        f"q{i + 1}" for i in range(model.n_q - 6)
    ]
    data = {
        "benchmark": "bench_mocap_solver",
        "robot": args.robot,
        "frames": args.frames,
        "noise": {"position_m": sigma_p, "rotation_deg": math.degrees(sigma_r)},
        "machine": machine(),
        "solvers": {},
    }
    for name in solvers:
        sd = np.std(np.array(errs[name][10:]), axis=0)
        data["solvers"][name] = {
            "sd": dict(zip(coords, sd.tolist(), strict=True)),
            "time": stats_us(np.array(times[name][10:])),
            "frames_fitted": sources[name].get(True, 0),
        }
    d, f = data["solvers"]["direct"], data["solvers"]["fit"]
    unit = [1e3] * 3 + [180.0 / math.pi] * (model.n_q - 3)
    lines = [
        f"# fpr_mocap's solver: direct path vs fit of platform and drones (`{args.robot}`)",
        "",
        "`python benchmarks/bench_mocap_solver.py` — "
        f"{args.frames} frames, 1 mm / 0.5 deg MOCAP noise per body, each solved from the last "
        "solution; error sd against the true q (x y z [mm], rotation and joints [deg]), the two "
        "solvers alternating frame by frame.",
        "",
        "| solver | " + " | ".join(coords) + " | solve median [us] | p99 [us] |",
        "|---" * (len(coords) + 3) + "|",
    ]
    for name, r in (("direct", d), ("fit", f)):
        cells = [f"{r['sd'][c] * u:.3f}" for c, u in zip(coords, unit, strict=True)]
        t = r["time"]
        lines.append(
            f"| {name} | " + " | ".join(cells) + f" | {t['median_us']:.0f} | {t['p99_us']:.0f} |"
        )
    ratio = [d["sd"][c] / f["sd"][c] for c in coords]
    lines.append(
        "| direct / fit | "
        + " | ".join(f"{x:.1f}x" for x in ratio)
        + f" | {d['time']['median_us'] / f['time']['median_us']:.2f}x | |"
    )
    lines += [
        "",
        f"Frames the fit solved: {f['frames_fitted']} of {args.frames} (the others: the direct "
        "solution, the fit refused).",
        "",
    ]
    name = "bench_mocap_solver" + ("" if args.robot == "3dsr" else f"_{args.robot}")
    write_results(name, data, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
