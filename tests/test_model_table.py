"""benchmarks/model_table.py's rendering: training status, learning curves, Spearman (no networks are run)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mt():
    spec = importlib.util.spec_from_file_location("model_table", ROOT / "benchmarks" / "model_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _row(top1: float, single: float, stopped: str | None) -> dict:
    phys = {"successes": round(120 * single), "attempts": 120, "rate": single, "ci": [single - 0.05, single + 0.05]}
    return {
        "parameters": 1000, "input_size": 224, "latency_ms": 10.0, "rect_data": "sim_v2",
        "rect_iw": {"top1": top1, "topk": top1}, "rect_ow": {"top1": top1, "topk": top1},
        "training": {"dataset": "sim_v2", "epochs_trained": 3, "wall_s": 100.0, "patience": 8, "hardware": "hw"},
        "single": phys, "multi": phys, "clutter": phys, "stopped": stopped,
    }  # fmt: skip


def test_the_table_says_which_rows_converged_and_what_the_others_would_need(mt):
    rows = {"a": _row(0.9, 0.9, "patience"), "b": _row(0.1, 0.2, "time_budget"), "c": _row(0.5, 0.6, None)}
    rates = {"rows": {"b": {"images_per_s": 2.0, "schedule_epochs": 50, "hours_for_schedule_on_10k": 55.6}}}
    text = mt.render(rows, rates)
    assert "- a: converged (8 epochs without a better val top-1)." in text
    assert "- b: **not converged**: stopped by its time budget; trains at 2.0 images/s here" in text
    assert "would take 56 h" in text
    assert "- c: **not converged**" in text  # no record: a budget stop, never called converged
    assert "| a | sim_v2 / sim_v2 |" in text
    # ranks agree exactly: +1.00 for every protocol
    assert text.count("success (raw): +1.00 over 3 networks.") == 3


def test_the_learning_curve_lists_every_epoch(mt, tmp_path):
    hist = tmp_path / "history.json"
    epochs = [
        {"epoch": 1, "train_loss": 0.02, "val_loss": 0.015, "val_top1": 0.25, "val_top5": 0.5, "seconds": 60.0},
        {"epoch": 2, "train_loss": 0.01, "val_loss": 0.011, "val_top1": 0.5, "val_top5": 0.75, "seconds": 61.0,
         "lr": 5e-4, "images_per_s": 27.25},
    ]  # fmt: skip
    hist.write_text(json.dumps({"settings": {}, "history": epochs}))
    lines = mt.learning_curve(hist)
    body = [ln for ln in lines if ln.startswith("| ") and ln[2].isdigit()]
    assert body == [
        "| 1 | 0.0200 | 0.0150 | 25.0% | 50.0% | - | - | 60 s |",
        "| 2 | 0.0100 | 0.0110 | 50.0% | 75.0% | 5e-04 | 27.2 | 61 s |",
    ]
    assert mt.learning_curve(tmp_path / "missing.json") == []
