"""The CI regression gate: significant drops fail, noise does not, any change is flagged; entries are keyed by
policy identity; trials/seed must match; errored runs fail; JUnit, report and hint."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET

import pytest

from grasp_sim.bench.baseline import (
    BASELINE_FORMAT,
    DEFAULT_BASELINE,
    BaselineError,
    SuiteEntry,
    check_settings,
    compare_to_baseline,
    comparison_to_dict,
    errored_entries,
    format_comparison,
    is_default_baseline,
    load_baseline,
    render_report,
    save_baseline,
    summarize_suite,
    summary_for_baseline,
    update_command,
)
from grasp_sim.bench.junit import junit_tree, write_junit
from grasp_sim.bench.outcomes import Outcome
from grasp_sim.bench.results import AttemptRecord


def entry(protocol="single", policy="oracle", s=0, n=0, objs=None, *, refine=False, trials=4, seed=7, errored=0):
    key = f"{protocol}={policy}" + ("+refine" if refine else "")
    return key, {
        "protocol": protocol, "policy": policy, "policy_key": policy, "refine": refine, "trials": trials,
        "seed": seed, "successes": s, "attempts": n, "errored": errored,
        "errors": {"policy_error": errored} if errored else {}, "objects": objs or {},
    }  # fmt: skip


def summary(*entries, trials=None, seed=None) -> dict:
    return {
        "format": BASELINE_FORMAT,
        "criterion": "lifted",
        "info": {"trials": trials, "seed": seed, "versions": []},
        "entries": dict(entries),
    }


def single(s, n, objs=None, **kw) -> dict:
    return summary(entry("single", "oracle", s, n, objs, **kw))


def rec(i: int, obj: str, ok: bool, *, policy="oracle", protocol="single", refine=False, reason="slipped"):
    return AttemptRecord(
        protocol=protocol, policy=policy, refine=refine, round=i, attempt=0, seed=i,
        scene={"type": "single", "objects": [obj]}, object=obj, grasp=None,
        outcome=Outcome.ok(True) if ok else Outcome.fail(reason, "boom" if reason == "policy_error" else ""),
        objects_presented=1, objects_removed=int(ok), round_done=True,
    )  # fmt: skip


# ------------------------------------------------------------------------------------------------ the test
def test_drop_from_45_to_30_of_50_regresses():
    c = compare_to_baseline(single(30, 50), single(45, 50))
    (row,) = c.rows
    assert row.regressed and row.changed and not c.ok
    assert row.delta == pytest.approx(-0.3) and row.p_value < 0.001
    assert c.regressions == [row] and row.key == "single=oracle" and row.name == "single=oracle"
    text = format_comparison(c)
    assert "REGRESSED" in text and "FAILED" in text and "45/50 (90.0%)" in text and "30/50 (60.0%)" in text


def test_drop_from_45_to_44_of_50_is_noise_but_changed():
    c = compare_to_baseline(single(44, 50), single(45, 50))
    (row,) = c.rows
    assert not row.regressed and row.changed and c.ok and c.changed
    assert row.p_value == pytest.approx(0.3746, abs=1e-3)
    text = format_comparison(c, update_command="make baseline")
    assert text.count("| single=oracle") == 1 and "OK" in text and "`make baseline`" in text


def test_threshold_edge_and_improvement():
    base = single(45, 50)
    assert compare_to_baseline(single(35, 50), base).rows[0].regressed  # p = 0.0062
    assert not compare_to_baseline(single(36, 50), base).rows[0].regressed  # p = 0.011
    assert not compare_to_baseline(single(36, 50), base, alpha=0.05).ok
    up = compare_to_baseline(single(50, 50), base)
    assert up.ok and up.changed and up.rows[0].delta > 0


def test_identical_is_unchanged_and_missing_fails():
    objs = {"mug": {"successes": 9, "attempts": 10}}
    base = summary(entry("single", "oracle", 45, 50, objs), entry("clutter", "oracle", 20, 25))
    same = compare_to_baseline(base, base)
    assert same.ok and not same.changed
    assert [r.name for r in same.rows] == ["clutter=oracle", "single=oracle", "single=oracle/mug"]
    assert "No differences" in format_comparison(same)
    missing = compare_to_baseline(single(45, 50, objs), base)
    assert not missing.ok and [r.status for r in missing.rows] == ["MISSING", "same", "same"]
    new = compare_to_baseline(base, single(45, 50, objs))
    assert new.ok and new.changed and new.rows[0].status == "new"


def test_summary_from_records_save_load_round_trip(tmp_path):
    records = [rec(0, "mug", True), rec(1, "mug", False), rec(2, "box", True), rec(2, "box", False)]  # dup key
    s = summary_for_baseline(records)
    (e,) = s["entries"].values()
    assert list(s["entries"]) == ["single=oracle"] and e["policy"] == "oracle" and e["policy_key"] == "oracle"
    assert e["successes"] == 2 and e["attempts"] == 3 and e["errored"] == 0
    assert e["objects"] == {"box": {"successes": 1, "attempts": 1}, "mug": {"successes": 1, "attempts": 2}}
    path = tmp_path / "baselines" / "ci.json"
    save_baseline(s, path)
    assert load_baseline(path) == s
    assert compare_to_baseline(records, load_baseline(path)).ok


def test_bad_and_old_format_baselines(tmp_path):
    with pytest.raises(BaselineError, match="does not exist"):
        load_baseline("no/such/baseline.json")
    bad = single(1, 2)
    del bad["entries"]["single=oracle"]["successes"]
    with pytest.raises(BaselineError, match="successes"):
        compare_to_baseline(single(1, 2), bad)
    with pytest.raises(BaselineError, match="criterion"):
        compare_to_baseline({**single(1, 2), "criterion": "placed"}, single(1, 2))
    wrong_key = single(1, 2)
    wrong_key["entries"]["single=network:x.pt"] = wrong_key["entries"].pop("single=oracle")
    with pytest.raises(BaselineError, match="key does not match"):
        compare_to_baseline(single(1, 2), wrong_key)
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"format": 1, "criterion": "lifted", "protocols": {"single.oracle": {}}}))
    recreate = r"format 1 .*re-create it with `python -m grasp_sim ci --baseline .*old\.json"
    with pytest.raises(BaselineError, match=recreate):
        load_baseline(old)
    with pytest.raises(BaselineError, match="re-create it with `make baseline`"):
        load_baseline(old, update_command="make baseline")


# ------------------------------------------------------------------------------------------------ identity
def test_entries_keyed_by_weights_not_spelling(tmp_path, monkeypatch):
    from grasp_sim.networks import get_network
    from grasp_sim.networks.checkpoints import save_checkpoint

    module, spec = get_network("ggcnn2")
    save_checkpoint(module, spec, tmp_path / "tiny.pt")
    (tmp_path / "elsewhere").mkdir()
    shutil.copy(tmp_path / "tiny.pt", tmp_path / "elsewhere" / "copy.pt")
    shutil.copy(tmp_path / "tiny.json", tmp_path / "elsewhere" / "copy.json")
    monkeypatch.chdir(tmp_path)

    a = SuiteEntry("ci_single", "network:tiny.pt", True)
    b = SuiteEntry("ci_single", "network:./tiny.pt", True)
    c = SuiteEntry("ci_single", f"network:{tmp_path / 'elsewhere' / 'copy.pt'}", True)
    assert a.key == b.key == c.key and a.key.startswith("ci_single=network@sha256:") and a.key.endswith("+refine")
    assert a.label == "ci_single=network:tiny.pt+refine" != b.label
    assert SuiteEntry("ci_single", "network:tiny.pt").key != a.key  # refinement is part of the key

    mine = [rec(i, "mug", i % 3 != 0, policy="network:tiny.pt", refine=True) for i in range(6)]
    theirs = [rec(i, "mug", i % 3 != 0, policy="network:./tiny.pt", refine=True) for i in range(6)]
    base = summary_for_baseline(mine)
    cmp = compare_to_baseline(theirs, base)
    assert cmp.ok and not cmp.changed and all(r.status == "same" for r in cmp.rows)
    assert cmp.rows[0].label == "single=network:./tiny.pt+refine"  # the current spelling is displayed
    assert any("'network:tiny.pt'" in n for n in cmp.notes)
    with pytest.raises(BaselineError, match="same policy"):
        summarize_suite([(a, []), (b, [])])

    # other weights are another policy: every baseline row is missing, the gate fails
    torch = pytest.importorskip("torch")
    with torch.no_grad():
        next(module.parameters()).add_(1.0)
    save_checkpoint(module, spec, tmp_path / "tiny.pt")
    retrained = [rec(i, "mug", i % 3 != 0, policy="network:tiny.pt", refine=True) for i in range(6)]
    moved = compare_to_baseline(retrained, base)
    assert not moved.ok and {r.status for r in moved.rows} == {"MISSING", "new"}


# ------------------------------------------------------------------------------------------------ trials/seed
def test_trials_or_seed_mismatch_is_an_error_naming_both():
    base = summary(entry("single", "oracle", 20, 24, trials=4, seed=7), trials=None, seed=None)
    with pytest.raises(BaselineError, match=r"baseline trials 4, seed 7; this run trials 1, seed 7") as e:
        compare_to_baseline(summary(entry("single", "oracle", 5, 6, trials=1, seed=7), trials=1), base)
    assert "no --trials" in str(e.value) and "--trials 1" in str(e.value)
    with pytest.raises(BaselineError, match=r"seed 7; this run trials 4, seed 3"):
        check_settings([SuiteEntry("single", "oracle", trials=4, seed=3)], base, update_command="X --update-baseline")
    with pytest.raises(BaselineError, match="re-create the baseline with `X --update-baseline`"):
        check_settings([SuiteEntry("single", "oracle", trials=4, seed=3)], base, update_command="X --update-baseline")
    check_settings([SuiteEntry("single", "oracle", trials=4, seed=7)], base)  # same effective settings: fine
    check_settings([SuiteEntry("single", "heuristic", trials=1, seed=0)], base)  # not in the baseline: missing


# ------------------------------------------------------------------------------------------------ errored runs
def test_an_entry_that_mostly_errored_fails_even_against_itself():
    records = [rec(i, "mug", False, reason="policy_error") for i in range(5)] + [rec(9, "mug", True)]
    s = summary_for_baseline(records)
    e = s["entries"]["single=oracle"]
    assert e["errored"] == 5 and e["errors"] == {"policy_error": 5} and e["first_error"] == "policy_error: boom"
    c = compare_to_baseline(s, s)
    assert not c.changed and not c.regressions and not c.ok
    text = format_comparison(c, update_command="make baseline")
    assert "MEASURED NOTHING" in text and "5 of 6 attempts errored (policy_error 5)" in text
    assert "mostly errored" in text and "`make baseline`" not in text  # updating does not fix it
    # below half errored: a measurement (the gate judges the counts)
    fine = summary_for_baseline([rec(0, "mug", False, reason="worker_crash"), rec(1, "mug", True), rec(2, "mug", True)])
    assert errored_entries(fine) == [] and compare_to_baseline(fine, fine).ok
    # an entry that recorded nothing also fails
    empty = summarize_suite([(SuiteEntry("single", "oracle", trials=1, seed=0), [])])
    (nothing,) = errored_entries(empty)
    assert nothing.message == "single=oracle: no attempt was recorded; the entry measured nothing"


# ------------------------------------------------------------------------------------------------ output
def _mixed_comparison():
    objs_b = {"mug": {"successes": 18, "attempts": 20}, "box": {"successes": 10, "attempts": 10}}
    objs_c = {"mug": {"successes": 10, "attempts": 20}, "box": {"successes": 10, "attempts": 10}}
    base = summary(
        entry("single", "oracle", 28, 30, objs_b),
        entry("clutter", "oracle", 8, 10, {"can": {"successes": 8, "attempts": 10}}),
        entry("single", "heuristic", 6, 6),
    )
    cur = summary(entry("single", "oracle", 20, 30, objs_c), entry("single", "heuristic", 0, 6, errored=6))
    return compare_to_baseline(cur, base)


def test_junit_parses_with_a_testcase_per_row_and_failures(tmp_path):
    c = _mixed_comparison()
    # rows: clutter 2 (missing), single=heuristic 1 (regressed + errored), single=oracle 3 (all, mug regressed)
    assert [r.status for r in c.rows] == ["MISSING", "MISSING", "REGRESSED", "REGRESSED", "same", "REGRESSED"]
    cmd = "python -m grasp_sim ci --baseline my.json --update-baseline"
    props = {"baseline": "my.json", "trials": None}
    path = write_junit(c, tmp_path / "reports" / "ci.xml", properties=props, time_s=3.5, update_command=cmd)
    root = ET.parse(path).getroot()
    (suite,) = root.findall("testsuite")
    cases = suite.findall("testcase")
    failures = suite.findall("testcase/failure")
    assert len(cases) == 6 and int(suite.get("tests")) == 6 == int(root.get("tests"))
    assert len(failures) == 5 and int(suite.get("failures")) == 5 and suite.get("errors") == "0"
    assert {p.get("name"): p.get("value") for p in suite.iter("property")} == {"baseline": "my.json", "trials": ""}
    by = {(x.get("classname"), x.get("name")): x for x in cases}
    assert set(by) == {("clutter=oracle", "all"), ("clutter=oracle", "can"), ("single=heuristic", "all"),
                       ("single=oracle", "all"), ("single=oracle", "box"), ("single=oracle", "mug")}  # fmt: skip
    mug = by[("single=oracle", "mug")].find("failure")
    assert mug.get("message").startswith("REGRESSED: 10/20 (50.0%) vs baseline 18/20 (90.0%), p = 0.0")
    assert "baseline: 18/20 (90.0%)" in mug.text and "current:  10/20 (50.0%)" in mug.text
    assert "one-sided p (drop): 0.00" in mug.text and "--baseline my.json --update-baseline" in mug.text
    heur = by[("single=heuristic", "all")].find("failure").get("message")
    assert "REGRESSED" in heur and "MEASURED NOTHING" in heur and "6 of 6 attempts errored" in heur
    assert "MISSING: baseline 8/10 (80.0%)" in by[("clutter=oracle", "can")].find("failure").get("message")
    assert by[("single=oracle", "box")].find("failure") is None
    ok = junit_tree(compare_to_baseline(single(45, 50), single(45, 50))).getroot()
    assert ok.get("tests") == "1" and ok.get("failures") == "0" and not list(ok.iter("failure"))


def test_report_and_comparison_json_and_hint(tmp_path):
    c = _mixed_comparison()
    cmd = update_command("my.json", ["single=oracle", "clutter=network:a b.pt+refine"], trials=2, seed=5)
    assert cmd == (
        "python -m grasp_sim ci --baseline my.json --suite single=oracle 'clutter=network:a b.pt+refine' "
        "--trials 2 --seed 5 --update-baseline"
    )
    assert update_command(DEFAULT_BASELINE, ["x=y"], make_target=True) == "make baseline"
    assert is_default_baseline(DEFAULT_BASELINE) and not is_default_baseline(tmp_path / "ci.json")
    text = format_comparison(c, all_rows=True, update_command=cmd)
    assert "FAILED: 3 regression(s), 2 baseline row(s) missing, 1 entry mostly errored" in text
    assert f"update the baseline with `{cmd}`" in text and "make baseline" not in text
    report = render_report(c, baseline_path="my.json", trials=2, seed=5, update_command=cmd,
                           run_dirs={"single=oracle": tmp_path / "run"})  # fmt: skip
    assert "| Entry" in report and "Policy key" in report and "verdict: FAILED" in report
    assert "--trials: 2; --seed: 5" in report and str(tmp_path / "run") in report
    data = json.loads(json.dumps(comparison_to_dict(c, baseline_path="my.json", trials=2, seed=5)))
    assert data["ok"] is False and data["baseline"] == "my.json" and len(data["rows"]) == 6
    mug = next(r for r in data["rows"] if r["key"] == "single=oracle/mug")
    assert (mug["baseline_successes"], mug["baseline_attempts"], mug["current_successes"], mug["current_attempts"]) == (
        18, 20, 10, 20
    ) and mug["status"] == "REGRESSED" and mug["p_value"] < 0.01  # fmt: skip
    assert [e["entry"] for e in data["errored"]] == ["single=heuristic"]
    assert {e["key"] for e in data["entries"]} == {"single=oracle", "single=heuristic"}


# ------------------------------------------------------------------------------------------------ the command
def test_ci_command_refuses_old_baseline_and_other_settings_before_running(tmp_path, capsys):
    from grasp_sim.cli import main

    old = tmp_path / "my.json"
    old.write_text(json.dumps({"format": 1, "criterion": "lifted", "protocols": {}}))
    out = tmp_path / "out"
    assert main(["ci", "--baseline", str(old), "--suite", "ci_single=oracle", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    recreate = f"python -m grasp_sim ci --baseline {old} --suite ci_single=oracle --update-baseline"
    assert f"re-create it with `{recreate}`" in err
    assert "make baseline" not in err and not out.exists()

    base = summary(entry("ci_single", "oracle", 24, 24, trials=4, seed=7))
    save_baseline(base, old)
    argv = ["ci", "--baseline", str(old), "--suite", "ci_single=oracle", "--trials", "1", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "baseline trials 4, seed 7; this run trials 1, seed 7" in err and "--trials 1 --update-baseline" in err
    assert not out.exists()


def test_ci_command_end_to_end(tmp_path, capsys):
    """One tiny suite: write the baseline, then gate against it with an extra baseline entry (missing)."""
    from grasp_sim.cli import main

    base, out = tmp_path / "my_baseline.json", tmp_path / "ci"
    common = ["--suite", "ci_single=oracle", "--trials", "1", "--seed", "3", "--workers", "1", "--quiet"]
    assert main(["ci", "--baseline", str(base), *common, "--out", str(out), "--update-baseline"]) == 0
    written = load_baseline(base)
    (e,) = written["entries"].values()
    assert written["info"]["trials"] == 1 and written["info"]["seed"] == 3
    assert (e["trials"], e["seed"], e["attempts"], e["errored"]) == (1, 3, 6, 0)
    capsys.readouterr()

    written["entries"]["ci_single=heuristic"] = {**e, "policy": "heuristic", "policy_key": "heuristic"}
    save_baseline(written, base)
    (out / "ci_single.oracle" / "run.json").write_text('{"stale": true}')  # reset with the results
    junit = tmp_path / "ci.xml"
    assert main(["ci", "--baseline", str(base), *common, "--out", str(out), "--junit", str(junit)]) == 1
    cap = capsys.readouterr()
    assert f"update the baseline: python -m grasp_sim ci --baseline {base}" in cap.err
    assert "--update-baseline" in cap.err and "make baseline" not in cap.out + cap.err
    run_json = out / "ci_single.oracle" / "run.json"
    assert not run_json.exists() or '"stale"' not in run_json.read_text()
    n_objects = len(e["objects"])
    suite = ET.parse(junit).getroot().find("testsuite")
    assert int(suite.get("tests")) == 2 * (1 + n_objects) and int(suite.get("failures")) == 1 + n_objects
    data = json.loads((out / "comparison.json").read_text())
    assert {r["status"] for r in data["rows"] if r["entry"] == "ci_single=oracle"} == {"same"}
    assert {r["status"] for r in data["rows"] if r["entry"] == "ci_single=heuristic"} == {"MISSING"}
    assert "ci_single=oracle" in (out / "report.md").read_text()
