"""``python -m grasp_sim catalog [--set NAME]``: the objects of a set with extents, mass and stable poses."""

from __future__ import annotations

from grasp_sim.cli import main
from grasp_sim.world import objects


def _table(out: str) -> list[dict[str, str]]:
    head, *rows = [line.split(" | ") for line in out.strip().splitlines()]
    return [dict(zip(head, r, strict=True)) for r in rows]


def test_catalog_of_a_set_lists_its_objects_with_extents_mass_and_stable_poses(capsys):
    assert main(["catalog", "--set", "ycb"]) == 0
    rows = _table(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(objects.get_object_set("ycb"))
    for r in rows:
        obj = objects.get_object(r["name"])
        dims = tuple(float(x) for x in r["dimensions_mm"].strip("()").split(", "))
        assert all(abs(d - 1000 * e) <= 0.05 for d, e in zip(dims, obj.dimensions, strict=True)), r
        assert abs(float(r["mass_g"]) - 1000 * obj.mass) <= 0.05
        assert int(r["stable_poses"]) == len(obj.stable_poses) >= 1
        assert r["category"] == "ycb" and r["source"].startswith("YCB object ")


def test_catalog_without_a_set_lists_every_object_and_generated_ones_have_no_poses(capsys):
    assert main(["catalog"]) == 0
    rows = {r["name"]: r for r in _table(capsys.readouterr().out)}
    assert set(rows) == set(objects.load_catalog())
    assert rows["box"]["stable_poses"] == "0" and int(rows["ycb_003_cracker_box"]["stable_poses"]) > 1


def test_unknown_set_is_an_error_listing_the_valid_sets(capsys):
    assert main(["catalog", "--set", "ycbb"]) == 2
    err = capsys.readouterr().err
    assert "unknown object set 'ycbb'" in err
    for name in objects.OBJECT_SETS:
        assert name in err
