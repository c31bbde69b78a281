"""Attempts per second of whole pick-and-place attempts (full motion within joint limits), with the per-stage split.

    python benchmarks/throughput.py [--workers 2] [--rounds 6] [--single-trials 4] [--backend process|ray|both]

Two measurements on this machine's cores:

* ``clutter``: 10 objects, 640x480 RGB-D, the oracle's grasps executed, and a ~0.5M-parameter CNN
  (GR-ConvNet, channel size 16: 479,156 parameters) run on every image so inference is paid as a network policy
  would pay it. The network is untrained, so its maps are computed and discarded (policy ``throughput:netcost``).
* ``single``: one object per attempt, the same policy.

``--backend both`` runs each measurement on the local process pool and then on a local Ray instance (started
once before the timed runs; its start-up time is printed separately) and prints the ratio Ray / pool.

Attempts/s = attempts / wall time of the run (worker start-up — spawn, imports, model build — included); the
steady state without start-up is workers / mean worker time per attempt. Stage times are medians per attempt from
the JSONL timings.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from grasp_sim.policies.base import Observation, Policy  # noqa: E402


class NetCostOracle(Policy):
    """The oracle's grasps, plus one forward pass of a ~0.5M-parameter CNN on the workspace crop."""

    name = "netcost"
    uses_ground_truth = True

    def __init__(self) -> None:
        from grasp_sim.networks import get_network
        from grasp_sim.policies import make_policy
        from grasp_sim.policies.network import NetworkPolicy

        self.oracle = make_policy("oracle")
        module, spec = get_network("grconvnet3", channel_size=16)  # 479,156 parameters
        self.net = NetworkPolicy(module, spec, trained=False)

    def predict(self, obs: Observation):
        self.net.predict(Observation(obs.rgbd, obs.table_z, None, obs.workspace))
        return self.oracle.predict(obs)


def netcost() -> Policy:
    return NetCostOracle()


def cnn_forward_time(n: int = 20) -> float:
    """Median seconds of one forward pass of the throughput CNN on a 224x224 RGB-D input, 1 thread."""
    import torch

    from grasp_sim.networks import get_network

    torch.set_num_threads(1)
    module, spec = get_network("grconvnet3", channel_size=16)
    x = torch.randn(1, 4, spec.input_size, spec.input_size, generator=torch.Generator().manual_seed(0))
    ts = []
    with torch.inference_mode():
        for _ in range(n + 3):
            t0 = time.perf_counter()
            module(x)
            ts.append(time.perf_counter() - t0)
    return statistics.median(ts[3:])


def _run(protocol, workers: int, backend: str = "process") -> dict:
    from grasp_sim.bench.runner import run_protocol

    out = Path(tempfile.mkdtemp(prefix="grasp_sim_tp_"))
    try:
        t0 = time.perf_counter()
        s = run_protocol(
            protocol, "throughput:netcost", out, workers=workers, progress=False, figures=0, backend=backend
        )
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    recs = s.records
    stages = ("physics", "render", "inference", "ik", "bookkeeping", "total")
    med = {k: statistics.median(r.timings.get(k, 0.0) for r in recs) for k in stages}
    tot = {k: sum(r.timings.get(k, 0.0) for r in recs) for k in stages}
    return {
        "attempts": len(recs),
        "wall": wall,
        "rate": len(recs) / wall,
        "median": med,
        "total": tot,
        "success": sum(r.outcome.success for r in recs),
    }


def _report(name: str, r: dict, backend: str, workers: int) -> float:
    print(
        f"\n{name}, {backend} backend: {r['attempts']} attempts in {r['wall']:.1f} s = {r['rate']:.2f} "
        f"attempts/s ({r['success']} lifted)"
    )
    busy = sum(r["total"][k] for k in ("physics", "render", "inference", "ik", "bookkeeping"))
    print("  stage        median/attempt   share of worker time")
    for k in ("physics", "render", "inference", "ik", "bookkeeping"):
        print(f"  {k:12s} {1000 * r['median'][k]:9.1f} ms   {100 * r['total'][k] / max(busy, 1e-9):6.1f}%")
    print(f"  worker time per attempt (median total): {1000 * r['median']['total']:.1f} ms")
    mean_total = r["total"]["total"] / max(r["attempts"], 1)
    print(
        f"  steady state without start-up: {workers} workers / {1000 * mean_total:.0f} ms mean per attempt "
        f"= {workers / mean_total:.2f} attempts/s"
    )
    return r["rate"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--single-trials", type=int, default=4)
    ap.add_argument("--backend", choices=("process", "ray", "both"), default="process")
    args = ap.parse_args()
    backends = ("process", "ray") if args.backend == "both" else (args.backend,)
    if "ray" in backends:
        import ray

        here = str(Path(__file__).resolve().parent)
        t0 = time.perf_counter()
        ray.init(
            num_cpus=args.workers,
            include_dashboard=False,
            object_store_memory=256 * 1024 * 1024,
            runtime_env={"env_vars": {"MUJOCO_GL": "egl", "PYTHONPATH": os.pathsep.join([here, *sys.path])}},
        )
        print(f"local Ray instance started in {time.perf_counter() - t0:.1f} s (not counted below)")
    import torch

    from grasp_sim.bench.protocols import load_protocol

    print(f"cores: {os.cpu_count()}, workers: {args.workers}, torch threads per worker: 1")
    print(f"CNN alone (GR-ConvNet ch16, 224x224 RGB-D, 1 thread): {1000 * cnn_forward_time():.1f} ms median; the")
    print("'inference' stage below is that CNN plus the oracle's grasp planning on ground truth")
    clutter = replace(load_protocol("clutter"), rounds=args.rounds, scene_params={"k_min": 10, "k_max": 10})
    single = load_protocol("ci_single").with_counts(args.single_trials)
    for name, pr in (("clutter (10 objects)", clutter), ("single", single)):
        rates = {backend: _report(name, _run(pr, args.workers, backend), backend, args.workers) for backend in backends}
        if len(rates) == 2:
            print(f"  Ray / process pool: {rates['ray'] / rates['process']:.3f} (attempts/s, start-up included)")
    del torch


if __name__ == "__main__":
    main()
