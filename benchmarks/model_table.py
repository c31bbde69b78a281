"""The table no paper has: for every trained network, offline accuracy and physical success side by side.

    python benchmarks/model_table.py --data data/sim_v1 [--models grasp_sim/resources/models] [--single-trials 4]
                                     [--clutter-rounds 10]
                                     [--multi-rounds 10] [--workers 2] [--only NAME ...]

For each ``grasp_sim/resources/models/<name>/<name>.pt`` (with its manifest):

* parameters (from the manifest) and CPU latency (median of 20 forward passes, batch 1, 2 threads, at its input size);
* rectangle accuracy, top-1, on the dataset's image-wise and object-wise test splits (the first ``--eval-images``
  of each, 200 by default; ``python -m grasp_sim evaluate`` scores them all);
* physical success with 95% Wilson intervals on the ``single``, ``multi`` and ``clutter`` protocols (the same
  seeds, hence the same scenes, for every network), policy ``network:<weights>``, refinement off;

then the Spearman rank correlation between image-wise accuracy and each physical success rate. Writes
``<models>/TABLE.md`` and ``<models>/table.json``, and a model card ``<models>/<name>/<name>.md`` for each network (the
manifest's training data, epochs, wall time, hardware, and the numbers above).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def latency_ms(weights: Path) -> float:
    """Median of 20 forward passes, batch 1, 2 threads (the networks table's own measurement)."""
    from grasp_sim.networks.checkpoints import load_checkpoint
    from grasp_sim.networks.efficiency import measure_latency

    module, spec = load_checkpoint(weights)
    return measure_latency(module, (1, spec.in_channels, spec.input_size, spec.input_size), threads=2, repeats=20)


def physical(weights: Path, protocol: str, trials: int | None, workers: int) -> dict:
    from grasp_sim.bench.protocols import load_protocol
    from grasp_sim.bench.report import per_scene_table
    from grasp_sim.bench.runner import run_protocol
    from grasp_sim.bench.stats import wilson_interval

    pr = load_protocol(protocol).with_counts(trials)
    pr = replace(pr, name=f"{pr.name}")
    out = Path(tempfile.mkdtemp(prefix="grasp_sim_table_"))
    try:
        s = run_protocol(pr, f"network:{weights}", out, workers=workers, progress=False, figures=0)
        recs = s.records
        keep = Path(weights).parent / "runs" / protocol
        if keep.exists():
            shutil.rmtree(keep)
        keep.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(out, keep)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    n, k = len(recs), sum(r.outcome.success for r in recs)
    lo, hi = wilson_interval(k, n)
    row = per_scene_table(recs)[0]
    return {"successes": k, "attempts": n, "rate": k / n if n else None, "ci": [lo, hi],
            "declutter": row.declutter_rate, "wall_s": s.wall_time}


def spearman(xs: list[float], ys: list[float]) -> float | None:
    from scipy.stats import spearmanr

    if len(xs) < 3:
        return None
    return float(spearmanr(xs, ys).statistic)


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _cell(p: dict | None) -> str:
    if not p:
        return "not measured"
    return f"{p['successes']}/{p['attempts']} = {_pct(p['rate'])} ({_pct(p['ci'][0])}–{_pct(p['ci'][1])})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--models", default="grasp_sim/resources/models")
    ap.add_argument("--single-trials", type=int, default=4, help="attempts per object type in 'single'")
    ap.add_argument("--multi-rounds", type=int, default=10)
    ap.add_argument("--clutter-rounds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--eval-images", type=int, default=200, help="images of each test split scored (first N)")
    ap.add_argument("--latency-only", action="store_true", help="re-measure only the latency column (quiet machine)")
    args = ap.parse_args()

    from grasp_sim.data.train import evaluate_checkpoint
    from grasp_sim.networks.checkpoints import read_manifest

    models = Path(args.models)
    table_path = models / "table.json"
    rows = json.loads(table_path.read_text())["rows"] if table_path.exists() else {}
    names = sorted(p.name for p in models.iterdir() if (p / f"{p.name}.pt").exists())
    if args.latency_only:
        for name in names:
            if name in rows:
                rows[name]["latency_ms"] = latency_ms(models / name / f"{name}.pt")
                _card(models / name, name, rows[name])
        table_path.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
        names = []
    for name in names:
        if args.only and name not in args.only:
            continue
        w = models / name / f"{name}.pt"
        man = read_manifest(w)
        print(f"== {name}", flush=True)
        ev = evaluate_checkpoint(w, args.data, split="test", limit=args.eval_images)
        row = {
            "parameters": man["parameters"],
            "input_size": man["spec"]["input_size"],
            "latency_ms": latency_ms(w),
            "rect_iw": ev["image_wise"],
            "rect_ow": ev["object_wise"],
            "training": man.get("training_data"),
        }
        counts = {"single": args.single_trials, "multi": args.multi_rounds, "clutter": args.clutter_rounds}
        for proto, n in counts.items():
            row[proto] = physical(w, proto, n, args.workers)
            print(f"   {proto}: {_cell(row[proto])}", flush=True)
        rows[name] = row
        _card(models / name, name, row)
        table_path.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    text = render(rows)
    (models / "TABLE.md").write_text(text + "\n")
    print(text)
    return 0


def render(rows: dict) -> str:
    lines = [
        "| network | parameters | CPU latency (batch 1, 2 threads) | rectangle top-1 IW | rectangle top-1 OW | "
        "single | multi | clutter |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in sorted(rows.items()):
        lines.append(
            f"| {name} | {r['parameters']:,} | {r['latency_ms']:.0f} ms at {r['input_size']}² | "
            f"{_pct((r['rect_iw'] or {}).get('top1'))} | {_pct((r['rect_ow'] or {}).get('top1'))} | "
            f"{_cell(r.get('single'))} | {_cell(r.get('multi'))} | {_cell(r.get('clutter'))} |"
        )
    iw = [(r["rect_iw"] or {}).get("top1") or 0.0 for r in rows.values()]
    lines.append("")
    for proto in ("single", "multi", "clutter"):
        phys = [(r.get(proto) or {}).get("rate") or 0.0 for r in rows.values()]
        rho = spearman(iw, phys)
        lines.append(
            f"Spearman rank correlation, image-wise rectangle accuracy vs {proto} success: "
            + ("not defined (fewer than 3 networks)" if rho is None else f"{rho:+.2f}")
            + f" over {len(rows)} networks."
        )
    return "\n".join(lines)


def _card(folder: Path, name: str, r: dict) -> None:
    t = r.get("training") or {}
    lines = [
        f"# Model card: {name}",
        "",
        f"- Architecture: `{name}` (grasp_sim/networks), {r['parameters']:,} parameters, input {r['input_size']}².",
        f"- Training data: `{t.get('dataset')}` ({t.get('split')}, {t.get('images')} images; validation "
        f"{t.get('validation_images')}), {t.get('depth')} depth, view {t.get('view_px')} px, encoding "
        f"{t.get('encoding')}, loss {t.get('loss')}.",
        f"- Budget: {t.get('time_budget_s')} s; trained {t.get('epochs_trained')} epochs "
        f"({t.get('images_seen')} images seen), {t.get('wall_s', 0):.0f} s wall; best epoch {t.get('best_epoch')}; "
        f"Adam lr {t.get('lr')}, batch {t.get('batch_size')}, seed {t.get('seed')}.",
        f"- Hardware: {t.get('hardware')}.",
        f"- CPU latency: {r['latency_ms']:.0f} ms (batch 1, 2 threads).",
        f"- Rectangle accuracy (top-1, test): image-wise {_pct((r['rect_iw'] or {}).get('top1'))}, "
        f"object-wise {_pct((r['rect_ow'] or {}).get('top1'))}.",
        f"- Physical success (UR5 + 2F-85, RealSense-like camera, refinement off): single {_cell(r.get('single'))}; "
        f"multi {_cell(r.get('multi'))}; clutter {_cell(r.get('clutter'))}.",
        "",
        "Measured by `python benchmarks/model_table.py`; the runs are in `runs/` beside this file (not committed).",
    ]
    (folder / f"{name}.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
