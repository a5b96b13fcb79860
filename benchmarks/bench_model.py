"""Benchmark (issue 3): one full evaluation of the 3-DSR model (kinematics, J, Jdot v, M, c and
alpha_f of eq. 29) from Python, median and p99 over >= 10,000 calls, beside the same quantities
computed with MuJoCo in the same process (an independent engine, see fpr_model/test).

    python benchmarks/bench_model.py [--calls 20000]

Writes benchmarks/results/bench_model.json and .md.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, stats_us, time_calls, timing_table, write_results  # noqa: E402
from fpr_model import quaternion as quat  # noqa: E402
from fpr_model.model import load_model  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _mujoco_builder():
    spec = importlib.util.spec_from_file_location(
        "mujoco_reference", REPO / "fpr_model" / "test" / "mujoco_reference.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.build_mjcf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()
    n_calls = max(10000, args.calls)

    fm = load_model("3dsr")
    rng = np.random.default_rng(0)
    states = [
        (fm.random_configuration(rng, 0.2, 0.2), rng.normal(size=fm.n_q), rng.normal(size=fm.n_q))
        for _ in range(64)
    ]
    k = [0]

    def fpr_full(check: bool):
        q, v, a = states[k[0] % 64]
        k[0] += 1
        ev = fm.evaluate(q, v)
        return fm.inverse_dynamics(ev, a, check=check)

    # MuJoCo: same mechanism, same quantities in the paper's coordinates
    m = mujoco.MjModel.from_xml_string(_mujoco_builder()(fm.description))
    d = mujoco.MjData(m)
    sites = [m.site(f"{dr.name}_tip").id for dr in fm.description.drones]
    Mbuf = np.zeros((m.nv, m.nv))
    jac = np.zeros((3, m.nv))
    jacdot = np.zeros((3, m.nv))

    def mujoco_full():
        q, v, a = states[k[0] % 64]
        k[0] += 1
        R = quat.to_matrix(q[3:7])
        d.qpos[:3] = q[:3]
        d.qpos[3:7] = quat.xyzw_to_wxyz(q[3:7])
        d.qpos[7:] = q[7:]
        T = np.eye(fm.n_q)
        T[3:6, 3:6] = R.T
        d.qvel[:] = T @ v
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, Mbuf)
        J = np.empty((3 * fm.n, m.nv))
        jdv = np.empty(3 * fm.n)
        for i, s in enumerate(sites):
            mujoco.mj_jacSite(m, d, jac, None, s)
            mujoco.mj_jacDot(m, d, jacdot, None, d.site_xpos[s], m.site_bodyid[s])
            J[3 * i : 3 * i + 3] = jac
            jdv[3 * i : 3 * i + 3] = jacdot @ d.qvel
        Jp = J @ T
        M = T.T @ Mbuf @ T
        c = T.T @ d.qfrc_bias
        return np.linalg.solve(Jp.T, M @ a + c), jdv

    # the three variants interleaved in rounds, so that machine load hits them alike
    rounds = 10
    per = n_calls // rounds
    samples = {"fpr_model": [], "fpr_model_with_svd_guard": [], "mujoco": []}
    for _ in range(rounds):
        samples["fpr_model"].append(time_calls(lambda: fpr_full(False), per))
        samples["fpr_model_with_svd_guard"].append(time_calls(lambda: fpr_full(True), per))
        samples["mujoco"].append(time_calls(mujoco_full, per))
    res = {name: stats_us(np.concatenate(s)) for name, s in samples.items()}
    ratio = res["mujoco"]["median_us"] / res["fpr_model"]["median_us"]
    data = {
        "benchmark": "bench_model",
        "robot": "3dsr",
        "what": "evaluate(q, v) + inverse_dynamics (kinematics, J, Jdot v, M, c, alpha_f)",
        "target_median_us": 20.0,
        "results": res,
        "mujoco_over_fpr_median_ratio": ratio,
        "machine": machine(),
    }
    md = [
        "# fpr_model: one full evaluation of the 3-DSR (issue 3)",
        "",
        f"`python benchmarks/bench_model.py --calls {n_calls}` — {n_calls} calls each, "
        f"interleaved in {rounds} rounds; load average at the end "
        f"{data['machine']['load_avg_1min']:.2f} on {data['machine']['cpus']} cores.",
        "",
        *timing_table(res, "variant"),
        "",
        f"Target: median <= 20 us (fpr_model, without the SVD guard). "
        f"MuJoCo / fpr_model median ratio: {ratio:.2f}.",
        "",
    ]
    write_results("bench_model", data, "\n".join(md))


if __name__ == "__main__":
    main()
