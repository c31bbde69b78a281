"""The table no paper has: for every trained network, offline accuracy and physical success side by side.

    python benchmarks/model_table.py --data data/sim_v2 [--models grasp_sim/resources/models] [--single-trials 5]
                                     [--multi-rounds 10] [--clutter-rounds 20] [--workers 2] [--only NAME ...]

For each ``grasp_sim/resources/models/<name>/<name>.pt`` (with its manifest):

* parameters (from the manifest) and CPU latency (median of 20 forward passes, batch 1, 2 threads, at its input size);
* rectangle accuracy, top-1, on the dataset's image-wise and object-wise test splits (the first ``--eval-images``
  of each, 200 by default; ``python -m grasp_sim evaluate`` scores them all);
* physical success with 95% Wilson intervals on the ``single``, ``multi`` and ``clutter`` protocols (the same
  seeds, hence the same scenes, for every network), policy ``network:<weights>``, raw (refinement off) and, with
  ``--refined`` (the default), refined too;
* how it was trained: epochs, wall time, hardware, and whether it converged (its ``history.json`` says training
  stopped on ``patience`` epochs without a better validation top-1) or was stopped by its budget; for the latter
  the training rate and the hours the papers' schedule would take here, from ``benchmarks/train_rate.py``'s
  ``train_rate.json`` when present;

then the Spearman rank correlation between image-wise accuracy and each physical success rate (raw). Writes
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


def physical(weights: Path, protocol: str, trials: int | None, workers: int, refine: bool = False) -> dict:
    from grasp_sim.bench.protocols import load_protocol
    from grasp_sim.bench.report import per_scene_table
    from grasp_sim.bench.runner import run_protocol
    from grasp_sim.bench.stats import wilson_interval

    pr = load_protocol(protocol).with_counts(trials)
    pr = replace(pr, name=f"{pr.name}")
    out = Path(tempfile.mkdtemp(prefix="grasp_sim_table_"))
    try:
        s = run_protocol(pr, f"network:{weights}", out, workers=workers, progress=False, figures=0, refine=refine)
        recs = s.records
        keep = Path(weights).parent / "runs" / (protocol + ("-refine" if refine else ""))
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
    ap.add_argument("--single-trials", type=int, default=5, help="attempts per object type in 'single'")
    ap.add_argument("--multi-rounds", type=int, default=10)
    ap.add_argument("--clutter-rounds", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--eval-images", type=int, default=200, help="images of each test split scored (first N)")
    ap.add_argument("--latency-only", action="store_true", help="re-measure only the latency column (quiet machine)")
    ap.add_argument("--render-only", action="store_true", help="rewrite TABLE.md and the cards from table.json")
    ap.add_argument("--no-refined", dest="refined", action="store_false", help="measure raw success only")
    args = ap.parse_args()

    from grasp_sim.data.train import evaluate_checkpoint
    from grasp_sim.networks.checkpoints import read_manifest

    models = Path(args.models)
    table_path = models / "table.json"
    rows = json.loads(table_path.read_text())["rows"] if table_path.exists() else {}
    weights = {p.name: _weights(p) for p in models.iterdir() if p.is_dir()}
    weights = {k: v for k, v in weights.items() if v is not None}
    names = sorted(weights)
    if args.latency_only:
        for name in names:
            if name in rows:
                rows[name]["latency_ms"] = latency_ms(weights[name])
                _card(models / name, name, rows[name])
        table_path.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
        names = []
    if args.render_only:
        names = []
    for name in names:
        if args.only and name not in args.only:
            continue
        w = weights[name]
        man = read_manifest(w)
        print(f"== {name}", flush=True)
        ev = evaluate_checkpoint(w, args.data, split="test", limit=args.eval_images)
        row = {
            "parameters": man["parameters"],
            "input_size": man["spec"]["input_size"],
            "latency_ms": latency_ms(w),
            "rect_iw": ev["image_wise"],
            "rect_ow": ev["object_wise"],
            "rect_data": Path(args.data).name,
            "training": man.get("training_data"),
        }
        row["stopped"] = _stopped(models / name)
        counts = {"single": args.single_trials, "multi": args.multi_rounds, "clutter": args.clutter_rounds}
        for proto, n in counts.items():
            row[proto] = physical(w, proto, n, args.workers)
            print(f"   {proto}: {_cell(row[proto])}", flush=True)
            if args.refined:
                row[f"{proto}_refined"] = physical(w, proto, n, args.workers, refine=True)
                print(f"   {proto} refined: {_cell(row[f'{proto}_refined'])}", flush=True)
        rows[name] = row
        _card(models / name, name, row)
        table_path.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    rates_path = models / "train_rate.json"
    rates = json.loads(rates_path.read_text()) if rates_path.exists() else None
    for name, row in rows.items():
        row["stopped"] = _stopped(models / name) or row.get("stopped")
        _card(models / name, name, row)
    text = render(rows, rates)
    (models / "TABLE.md").write_text(text + "\n")
    print(text)
    return 0


def _weights(folder: Path) -> Path | None:
    """The checkpoint of a model folder: ``<folder>/<folder>.pt``, or its only ``*.pt`` with a manifest
    (``fagdnet_long/fagdnet.pt``); ``last.pt`` is a resume state, not a checkpoint."""
    own = folder / f"{folder.name}.pt"
    if own.exists():
        return own
    found = [p for p in folder.glob("*.pt") if p.name != "last.pt" and p.with_suffix(".json").exists()]
    return found[0] if len(found) == 1 else None


def _stopped(folder: Path) -> str | None:
    """Why the network's training stopped, from its history.json (None when it does not say: written before
    training recorded it, i.e. stopped by the time budget of ``make train-all``)."""
    h = folder / "history.json"
    return json.loads(h.read_text()).get("stopped") if h.exists() else None


def _status(r: dict, rate: dict | None) -> str:
    t = r.get("training") or {}
    if r.get("stopped") == "patience":
        return f"converged ({t.get('patience')} epochs without a better val top-1)"
    why = {"epochs": "its epoch limit", "time_budget": "its time budget"}.get(r.get("stopped"), "its time budget")
    text = f"**not converged**: stopped by {why}"
    if rate:
        text += (f"; trains at {rate['images_per_s']:.1f} images/s here, so the papers' {rate['schedule_epochs']} "
                 f"epochs of 8,000 images would take {rate['hours_for_schedule_on_10k']:.0f} h")  # fmt: skip
    return text


def render(rows: dict, rates: dict | None = None) -> str:
    rate_rows = (rates or {}).get("rows", {})
    lines = [
        "| network | trained on / scored on | parameters | CPU latency (batch 1, 2 threads) | epochs | training wall "
        "| rectangle top-1 / top-5 IW | rectangle top-1 / top-5 OW | single raw | single refined | multi raw "
        "| multi refined | clutter raw | clutter refined |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in sorted(rows.items()):
        t = r.get("training") or {}
        iw, ow = r["rect_iw"] or {}, r["rect_ow"] or {}
        lines.append(
            f"| {name} | {t.get('dataset', '-')} / {r.get('rect_data', 'sim_v1')} | {r['parameters']:,} | "
            f"{r['latency_ms']:.0f} ms at {r['input_size']}² | "
            f"{t.get('epochs_trained', '-')} | {t.get('wall_s', 0):.0f} s | "
            f"{_pct(iw.get('top1'))} / {_pct(iw.get('topk'))} | {_pct(ow.get('top1'))} / {_pct(ow.get('topk'))} | "
            + " | ".join(_cell(r.get(k)) for k in ("single", "single_refined", "multi", "multi_refined", "clutter",
                                                   "clutter_refined"))  # fmt: skip
            + " |"
        )
    lines.append("")
    hw = sorted({(r.get("training") or {}).get("hardware") for r in rows.values()} - {None})
    lines.append("Hardware (training): " + "; ".join(hw) + ".")
    lines.append("")
    lines.append("Training status of each row (a row that did not converge is not the architecture at its best):")
    lines.append("")
    for name, r in sorted(rows.items()):
        lines.append(f"- {name}: {_status(r, rate_rows.get(name))}.")
    lines.append("")
    lines.append("Learning curves (per epoch: losses, validation top-1/top-5, learning rate, training images/s): "
                 "in each model card, `<name>/<name>.md` (`learning_curve.md` where the folder's card is its own).")
    lines.append("")
    iw = [(r["rect_iw"] or {}).get("top1") or 0.0 for r in rows.values()]
    for proto in ("single", "multi", "clutter"):
        phys = [(r.get(proto) or {}).get("rate") or 0.0 for r in rows.values()]
        rho = spearman(iw, phys)
        lines.append(
            f"Spearman rank correlation, image-wise rectangle accuracy vs {proto} success (raw): "
            + ("not defined (fewer than 3 networks)" if rho is None else f"{rho:+.2f}")
            + f" over {len(rows)} networks."
        )
    return "\n".join(lines)


def _card(folder: Path, name: str, r: dict) -> None:
    """The model card ``<folder>/<name>.md``; a folder whose checkpoint has another stem keeps its own card
    (``fagdnet_long/fagdnet.md``, written by ``benchmarks/default_model.py``)."""
    if not (folder / f"{name}.pt").exists():
        curve = learning_curve(folder / "history.json")
        if curve:
            (folder / "learning_curve.md").write_text(f"# {name}: learning curve\n" + "\n".join(curve[2:]) + "\n")
        return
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
        f"- Refined: single {_cell(r.get('single_refined'))}; multi {_cell(r.get('multi_refined'))}; clutter "
        f"{_cell(r.get('clutter_refined'))}.",
        f"- Training stopped: {r.get('stopped') or 'by its time budget (not recorded)'}.",
        "",
        "Measured by `python benchmarks/model_table.py`; the runs are in `runs/` beside this file (not committed).",
    ]
    lines += learning_curve(folder / "history.json")
    (folder / f"{name}.md").write_text("\n".join(lines) + "\n")


def learning_curve(history: Path) -> list[str]:
    """The card's learning curve: per epoch the losses, validation top-1/top-5, learning rate and training
    images/s from ``history.json`` (empty when there is none)."""
    if not history.exists():
        return []
    epochs = json.loads(history.read_text()).get("history") or []
    if not epochs:
        return []
    out = [
        "",
        "## Learning curve (history.json)",
        "",
        "| epoch | train loss | val loss | val top-1 | val top-5 | lr | train images/s | epoch wall |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for e in epochs:
        lr = f"{e['lr']:.0e}" if e.get("lr") is not None else "-"
        rate = f"{e['images_per_s']:.1f}" if e.get("images_per_s") is not None else "-"
        out.append(
            f"| {e['epoch']} | {e['train_loss']:.4f} | {e['val_loss']:.4f} | {_pct(e.get('val_top1'))} "
            f"| {_pct(e.get('val_top5'))} | {lr} | {rate} | {e.get('seconds', 0):.0f} s |"
        )
    return out


if __name__ == "__main__":
    sys.exit(main())
