"""The dataset generator (analytic labels, physical checks, resume, determinism) and training / evaluation."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json
import math

import numpy as np
import pytest

from grasp_sim.data.formats import GeneratedSource, read_split
from grasp_sim.data.generate import GenerateConfig, generate_dataset
from grasp_sim.data.labeller import label_object, object_mesh_world, ray_extents
from grasp_sim.grasping.depth import height_map
from grasp_sim.world.grippers import get_gripper
from grasp_sim.world.scene import SceneConfig
from grasp_sim.world.scenes import plan_scene
from grasp_sim.world.world import World


def test_ray_extents_on_a_unit_cube():
    import trimesh

    cube = trimesh.creation.box((1.0, 1.0, 1.0))
    o = np.array([[-2.0, 0.0, 0.0], [-2.0, 0.2, 0.3], [-2.0, 2.0, 0.0]])
    d = np.array([[1.0, 0.0, 0.0]] * 3)
    first, last, f1, f2 = ray_extents(cube, o, d)
    assert first[:2] == pytest.approx([1.5, 1.5], abs=1e-12) and last[:2] == pytest.approx([2.5, 2.5], abs=1e-12)
    assert np.isnan(first[2]) and f1[2] == -1  # the third ray passes beside the cube
    assert cube.face_normals[f1[0]] == pytest.approx([-1, 0, 0])
    assert cube.face_normals[f2[0]] == pytest.approx([1, 0, 0])


@pytest.fixture(scope="module")
def box_scene():
    w = World(SceneConfig(objects=("box", "soda_can")), noise="none")
    rng = np.random.default_rng(4)
    plan = plan_scene("single", w.sm.object_names, w.sm.layout, rng, index=0)
    w.reset(list(plan.placements))
    w.settle(max_time=1.0)
    yield w
    w.close()


def test_box_labels_are_its_faces_at_its_sizes(box_scene):
    """Every label on a box closes across two opposite side faces: width = a side length (within 2 mm), the
    closing direction along a box axis (within 2 deg), the TCP inside the footprint, fingertips above the table."""
    w = box_scene
    g = get_gripper("robotiq_2f85")
    rgbd = w.capture()
    hm = height_map(rgbd.depth, rgbd.K, rgbd.T_world_cam)
    i = w.active_indices()[0]
    mesh = object_mesh_world(w.model, w.data, w.sm.object_bodies[i])
    labels = label_object(mesh, i, hm, rgbd.K, rgbd.T_world_cam, stroke=g.stroke, pad_width=g.pad_width,
                          pad_length=g.pad_length, finger_depth=g.finger_depth, rng=np.random.default_rng(0))
    assert len(labels) >= 3
    R = w.data.xmat[w.sm.object_bodies[i]].reshape(3, 3)
    axes = [R[:, k] for k in range(3) if abs(R[2, k]) < 0.1]  # the box's horizontal axes
    ext = mesh.extents
    sides = sorted(np.ptp(mesh.vertices @ a) for a in axes)
    for lab in labels:
        d = np.array([math.cos(lab.yaw), math.sin(lab.yaw), 0.0])
        k = int(np.argmax([abs(d @ a) for a in axes]))
        assert abs(d @ axes[k]) > math.cos(math.radians(2))
        assert lab.width == pytest.approx(np.ptp(mesh.vertices @ axes[k]), abs=0.002)
        assert lab.width + 0.01 <= g.stroke
        p = np.array(lab.position)
        assert np.all(np.abs((p - mesh.bounds.mean(axis=0))[:2]) <= ext[:2] / 2 + 1e-9)
        assert p[2] - g.pad_length / 2 >= 0.004 - 1e-9
    assert min(lab.width for lab in labels) == pytest.approx(sides[0], abs=0.002)


def test_generated_labels_lift_their_objects_and_the_run_resumes(tmp_path):
    cfg = GenerateConfig(scenes=3, seed=7, mix={"single": 1.0}, verify=1.0)
    out = tmp_path / "ds"
    first = generate_dataset(GenerateConfig(**{**cfg.__dict__, "scenes": 2}), out, progress=False)
    assert first["this_run"]["images"] == 2
    with pytest.raises(FileExistsError, match="--resume"):
        generate_dataset(cfg, out, progress=False)
    s = generate_dataset(cfg, out, resume=True, progress=False)
    assert s["this_run"]["images"] == 1 and s["samples"] == 3
    assert s["verified"] == s["labels"] > 0  # verify=1: every label was executed
    assert s["label_precision"] >= 0.7, s["verified_failures"]
    per = s["labels_per_object"]  # one object per single scene: each shown once, its labels counted on it
    metas_all = [json.loads((out / f"{i:06d}_meta.json").read_text()) for i in range(3)]
    for m in metas_all:
        (name,) = m["scene"]["objects"]
        assert per[name]["images"] >= 1
    assert sum(c["labels"] for c in per.values()) == s["labels"]
    assert sum(c["verified_lifted"] for c in per.values()) == s["verified_lifted"]
    for name, c in per.items():
        assert c["labels_per_image"] == pytest.approx(c["labels"] / c["images"])
        assert (name in s["under_labelled"]["objects"]) == (c["labels_per_image"] < s["under_labelled"]["floor"])
    split = read_split(out)
    assert sorted(split.objects) == ["000000", "000001", "000002"]
    src = GeneratedSource(out, None)
    metas = {m: json.loads((out / f"{m}_meta.json").read_text()) for m in split.objects}
    for sample in src:
        assert len(sample.grasps) == metas[sample.id]["n_labels"]
        assert sample.rgb.shape == (416, 416, 3) and sample.depth.shape == (416, 416)
        assert np.all((sample.grasps[:, :2] >= 0) & (sample.grasps[:, :2] <= 415))
    # the same seed writes the same labels
    again = tmp_path / "again"
    generate_dataset(GenerateConfig(**{**cfg.__dict__, "scenes": 1, "verify": 0.0}), again, progress=False)
    a = (out / "000000_grasps.txt").read_text()
    b = (again / "000000_grasps.txt").read_text()
    assert a == b


def test_training_resumes_and_evaluates(tmp_path):
    from grasp_sim.data.train import TrainConfig, TrainingError, evaluate_checkpoint, train
    from grasp_sim.networks.checkpoints import load_checkpoint, read_manifest

    data = tmp_path / "ds"
    generate_dataset(GenerateConfig(scenes=10, seed=3, mix={"single": 1.0}, verify=0.0), data, progress=False)
    cfg = TrainConfig(network="ggcnn2", data=str(data), out=str(tmp_path / "m"), epochs=1, input_size=96)
    r1 = train(cfg, progress=False)
    assert len(r1["history"]) == 1
    with pytest.raises(FileExistsError, match="--resume"):
        train(cfg, progress=False)
    r2 = train(TrainConfig(**{**cfg.__dict__, "epochs": 2}), resume=True, progress=False)
    assert [h["epoch"] for h in r2["history"]] == [1, 2]
    with pytest.raises(TrainingError, match="lr"):
        train(TrainConfig(**{**cfg.__dict__, "epochs": 3, "lr": 5e-4}), resume=True, progress=False)
    module, spec = load_checkpoint(r2["weights"])
    assert spec.input_size == 96 and spec.mm_per_pixel == pytest.approx(406 * 1.134 / 96, rel=0.05)
    man = read_manifest(r2["weights"])
    assert man["training_data"]["images"] >= 1 and "hardware" in man["training_data"]
    ev = evaluate_checkpoint(r2["weights"], data, split="train")
    assert ev["image_wise"]["images"] >= 1 and 0.0 <= ev["image_wise"]["top1"] <= 1.0


def test_ycb_scenes_generate_with_labels_in_stable_poses(tmp_path):
    """The generator on the YCB set (stable poses): each scene's objects are YCB ones, labels are found, and the
    executed labels mostly lift (the same >= 70 % as on the generated objects). An object in a pose wider than
    the stroke less the labeller's 10 mm clearance gets no labels (with seed 6: the bleach cleanser on its side,
    the 85 mm tuna can lying flat; the golf ball scene has 13), so only some scene must have them."""
    from grasp_sim.world.objects import get_object_set

    cfg = GenerateConfig(scenes=3, seed=6, object_set="ycb", poses="stable", mix={"single": 1.0}, verify=1.0)
    s = generate_dataset(cfg, tmp_path / "ycb", progress=False)
    metas = [json.loads(p.read_text()) for p in sorted((tmp_path / "ycb").glob("*_meta.json"))]
    assert len(metas) == 3 and s["labels"] > 0
    for m in metas:
        assert m["scene"]["objects"] and set(m["scene"]["objects"]) <= set(get_object_set("ycb"))
    assert sum(m["n_labels"] > 0 for m in metas) >= 1, [(m["scene"]["objects"], m["n_labels"]) for m in metas]
    assert s["label_precision"] >= 0.7, s["verified_failures"]


def test_dataset_cli_takes_an_object_set_and_refuses_an_unknown_one(tmp_path, capsys):
    from grasp_sim.cli import main

    assert main(["dataset", "--scenes", "1", "--out", str(tmp_path / "d"), "--object-set", "ycbb", "--quiet"]) == 2
    assert "unknown object set 'ycbb'" in capsys.readouterr().err and not (tmp_path / "d").exists()


def test_label_counts_per_object_name_the_under_labelled_types():
    from grasp_sim.data.generate import LABEL_FLOOR, label_counts_per_object

    def lab(obj, lifted=None):
        return {"object": obj, "verified": None if lifted is None else {"lifted": lifted, "reason": None}}

    metas = [
        {"scene": {"objects": ["mug", "box"]}, "labels": [lab("box", True), lab("box", False), lab("box")]},
        {"scene": {"objects": ["mug"]}, "labels": [lab("mug", True)]},
    ]
    per = label_counts_per_object(metas)
    assert per["box"] == {"images": 1, "labels": 3, "verified": 2, "verified_lifted": 1,
                          "labels_per_image": 3.0, "precision": 0.5}  # fmt: skip
    assert per["mug"]["images"] == 2 and per["mug"]["labels_per_image"] == 0.5 and per["mug"]["precision"] == 1.0
    assert [o for o, c in per.items() if c["labels_per_image"] < LABEL_FLOOR] == ["mug"]
