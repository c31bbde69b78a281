"""Does grasp refinement close the jaws on nothing? Refined grasps on the ``single`` protocol, wood table.

    python benchmarks/refine_empty_jaws.py [--tag after] [--trials 2] [--workers 2] [--seed 0]
                                           [--out results/refine_empty_jaws] [--policies P ...]
                                           [--legacy-refine FILE]

Runs each policy (default: ``table_peak_policy:factory`` from ``tests/``, which this script puts on the path:
every quality peak on bare table, farther from the objects than refinement looks; the shipped default model
``network:fagdnet_long``; ``heuristic``) through the real runner with refinement on, on
``single`` (``--trials`` attempts per object type, 24 types) with the procedural wood table and soft lighting set
explicitly, into ``OUT/<tag>/<policy>/`` (resumable). For each it reports: attempts, successes, ``no_grasp``,
executed grasps (a grasp was planned and the arm ran it), how many of those closed on nothing (``empty_grasp``)
and how many were at most 2.5 px wide, and writes ``OUT/<tag>/summary.json``. When ``OUT/before/summary.json``
and ``OUT/after/summary.json`` both exist it also prints them side by side.

To measure the code before a change, run with ``--tag before`` on that code, then ``--tag after`` on the new one
(same seed and trials: the scenes are identical); or run ``--tag before`` on the new code with
``--legacy-refine FILE``, a copy of the old ``grasp_sim/grasping/refine.py``
(``git show REV:grasp_sim/grasping/refine.py > refine_before.py``): each worker then swaps that file's
``refine_grasp`` in for the current one (the policy is wrapped as ``refine_empty_jaws:legacy_policy``).

Measured (``--trials 2``, seed 0, 2 workers, 48 attempts per policy; before = ``--legacy-refine`` with the
refinement that had no object-under-the-pads test and no width floor):

    policy                     successes  no_grasp   executed  empty_grasp  <= 2.5 px
    table_peak_policy:factory  0 -> 0     2 -> 48    46 -> 0   46 -> 0      46 -> 0
    network (fagdnet_long)     45 -> 45   3 -> 3     45 -> 45  0 -> 0       0 -> 0
    heuristic                  47 -> 47   1 -> 1     47 -> 47  0 -> 0       1 -> 0
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]
# the table-peak plug-in lives in tests/, the legacy wrapper here; spawned workers inherit sys.path and PYTHONPATH
_PATHS = [str(ROOT / "tests"), str(ROOT / "benchmarks")]
sys.path[:0] = [p for p in _PATHS if p not in sys.path]
os.environ["PYTHONPATH"] = os.pathsep.join([*_PATHS, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)

DEFAULT_POLICIES = ("table_peak_policy:factory", "network:fagdnet_long", "heuristic")
NARROW_PX = 2.5  # the "closes on a speck" width
NOT_EXECUTED = {"no_grasp", "policy_error", "policy_timeout", "worker_crash"}


def _slug(policy: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in policy).strip("_")


def count(records) -> dict:
    """The issue's numbers for one run's attempt records."""
    executed = [r for r in records if r.grasp is not None and r.outcome.reason not in NOT_EXECUTED]
    widths = [float(r.grasp["width_px"]) for r in executed if "width_px" in r.grasp]
    return {
        "attempts": len(records),
        "successes": sum(bool(r.outcome.success) for r in records),
        "no_grasp": sum(r.outcome.reason == "no_grasp" for r in records),
        "executed": len(executed),
        "empty_grasp": sum(r.outcome.reason == "empty_grasp" for r in executed),
        "narrow": sum(w <= NARROW_PX for w in widths),
        "median_width_px": sorted(widths)[len(widths) // 2] if widths else None,
    }


def legacy_policy(inner: str, refine_path: str, **kwargs):
    """Policy ``inner``, with this process's refinement swapped for ``refine_grasp`` of the file ``refine_path``
    (the pipeline looks ``refine_grasp`` up in :mod:`grasp_sim.grasping.refine` at every attempt)."""
    import importlib.util

    import grasp_sim.grasping.refine as refine
    from grasp_sim.policies import make_policy

    spec = importlib.util.spec_from_file_location("refine_legacy", refine_path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    refine.refine_grasp = module.refine_grasp
    return make_policy(inner, **kwargs)


def run_policy(policy: str, trials: int, seed: int, workers: int, out: Path, legacy_refine: str | None = None) -> dict:
    from grasp_sim.bench.protocols import load_protocol
    from grasp_sim.bench.runner import run_protocol
    from grasp_sim.world.appearance import Appearance

    pr = load_protocol("single").with_counts(trials)
    pr = replace(pr, seed=seed, appearance=Appearance(table="wood", lighting="soft"))
    kw = {}
    if legacy_refine:
        kw = {"inner": policy, "refine_path": str(Path(legacy_refine).resolve())}
        policy = "refine_empty_jaws:legacy_policy"
    s = run_protocol(
        pr, policy, out, workers=workers, policy_kwargs=kw, resume=True, progress=False, figures=0, refine=True
    )
    return {**count(s.records), "wall_s": round(s.wall_time, 1)}


COLUMNS = ("attempts", "successes", "no_grasp", "executed", "empty_grasp", "narrow", "median_width_px")


def table(summary: dict) -> str:
    lines = ["| policy | " + " | ".join(COLUMNS) + " |", "|" + "---|" * (len(COLUMNS) + 1)]
    for policy, c in summary["policies"].items():
        lines.append(f"| {policy} | " + " | ".join(str(c.get(k)) for k in COLUMNS) + " |")
    return "\n".join(lines)


def side_by_side(before: dict, after: dict) -> str:
    lines = ["| policy | " + " | ".join(COLUMNS[1:-1]) + " |", "|" + "---|" * (len(COLUMNS) - 1)]
    for policy in after["policies"]:
        b, a = before["policies"].get(policy, {}), after["policies"][policy]
        cells = [f"{b.get(k, '-')} → {a[k]}" for k in COLUMNS[1:-1]]
        lines.append(f"| {policy} ({a['attempts']} attempts) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tag", default="after", help="name of this measurement (before / after)")
    ap.add_argument("--trials", type=int, default=2, help="attempts per object type (24 types)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="results/refine_empty_jaws")
    ap.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES))
    ap.add_argument("--legacy-refine", metavar="FILE", help="a copy of an older refine.py to measure instead")
    args = ap.parse_args()

    out = Path(args.out)
    path = out / args.tag / "summary.json"
    summary = {"trials": args.trials, "seed": args.seed, "protocol": "single", "table": "wood", "policies": {}}
    if path.exists():  # a run of some of the policies updates theirs and keeps the others'
        old = json.loads(path.read_text())
        if (old.get("trials"), old.get("seed")) == (args.trials, args.seed):
            summary["policies"] = old.get("policies", {})
    for policy in args.policies:
        summary["policies"][policy] = run_policy(
            policy, args.trials, args.seed, args.workers, out / args.tag / _slug(policy), args.legacy_refine
        )
        print(policy, summary["policies"][policy], flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"\n{args.tag}: refined grasps, single protocol, wood table, {args.trials} attempts per object type\n")
    print(table(summary))
    b, a = out / "before" / "summary.json", out / "after" / "summary.json"
    if b.exists() and a.exists():
        print("\nbefore → after\n")
        print(side_by_side(json.loads(b.read_text()), json.loads(a.read_text())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
