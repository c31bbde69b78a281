"""Weights: our state_dict + manifest format, official GR-ConvNet checkpoints, the restricted unpickler."""

from __future__ import annotations

import json
import os
import pickle
import re
import sys
import types

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from grasp_sim.networks import (
    CheckpointMismatchError,
    ChecksumError,
    GlobalNotAllowed,
    get_network,
    load_checkpoint,
    load_grconvnet_official,
    read_manifest,
    save_checkpoint,
)
from grasp_sim.networks.checkpoints import load_state_dict_checked, restricted_torch_load

torch.set_num_threads(1)


def _outputs(module, x):
    module.eval()
    with torch.no_grad():
        return module(x)


def _settle_bn(module, channels, size=16):
    """Give batch norms non-trivial running statistics."""
    module.train()
    with torch.no_grad():
        for i in range(3):
            module(torch.randn(2, channels, size, size, generator=torch.Generator().manual_seed(i)))
    module.eval()


# ------------------------------------------------------------------------------------------ our format
def test_save_and_load_round_trip(tmp_path):
    torch.manual_seed(0)
    module, spec = get_network("grconvnet3", channel_size=8, input_size=64)
    _settle_bn(module, 4)
    path = tmp_path / "grconvnet3_test.pt"
    mpath = save_checkpoint(
        module, spec, path, training_data={"dataset": "unit test", "images": 0}, metrics={"iw_accuracy": 0.5}
    )
    assert mpath == tmp_path / "grconvnet3_test.json"
    manifest = json.loads(mpath.read_text())
    assert manifest["spec"]["name"] == "grconvnet3" and manifest["spec"]["arch_kwargs"] == {"channel_size": 8}
    assert manifest["spec"]["width_scale"] == 112.0 and manifest["spec"]["channels"] == [
        "depth",
        "r",
        "g",
        "b",
    ]
    assert manifest["metrics"] == {"iw_accuracy": 0.5} and len(manifest["sha256"]) == 64
    assert manifest["parameters"] == sum(p.numel() for p in module.parameters())
    assert isinstance(torch.load(path, weights_only=True), dict)  # a plain state_dict
    loaded, lspec = load_checkpoint(path)
    assert lspec == spec and not loaded.training
    x = torch.randn(1, 4, 32, 32)
    for a, b in zip(_outputs(module, x), _outputs(loaded, x), strict=True):
        assert torch.equal(a, b)
    loaded2, _ = load_checkpoint(mpath)  # by manifest path too
    assert read_manifest(path)["weights"] == path.name


def test_tampered_weights_fail_the_checksum(tmp_path):
    module, spec = get_network("ggcnn2")
    path = tmp_path / "g.pt"
    save_checkpoint(module, spec, path)
    data = bytearray(path.read_bytes())
    data[-100] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ChecksumError, match="sha256"):
        load_checkpoint(path)


def test_wrong_architecture_names_missing_and_unexpected_keys(tmp_path):
    module, spec = get_network("ggcnn2")
    path = tmp_path / "g.pt"
    mpath = save_checkpoint(module, spec, path)
    manifest = json.loads(mpath.read_text())
    manifest["spec"] = get_network("grconvnet3", channel_size=8)[1].to_dict()
    manifest["spec"]["modality"], manifest["spec"]["channels"] = "depth", ["depth"]
    mpath.write_text(json.dumps(manifest))
    with pytest.raises(CheckpointMismatchError) as e:
        load_checkpoint(path)
    msg = str(e.value)
    assert "missing keys" in msg and "conv1.weight" in msg and "res1.conv1.weight" in msg
    assert "unexpected keys" in msg and "features.0.weight" in msg
    # same architecture, other width: shapes named
    small, _ = get_network("grconvnet3", channel_size=8)
    big, _ = get_network("grconvnet3", channel_size=16)
    with pytest.raises(CheckpointMismatchError, match=r"shape mismatches: .*bn1.bias \(16,\) vs \(8,\)"):
        load_state_dict_checked(small, big.state_dict(), "big")


# ------------------------------------------------------------------------------------------ official
# GR-ConvNet
class _StandInResidualBlock(nn.Module):
    """Written here independently of grasp_sim: the official layout, to be pickled at the legacy path."""

    def __init__(self, in_channels, out_channels, kernel_size=3):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, kernel_size, padding=1)
        self.bn1 = nn.BatchNorm2d(in_channels)
        self.conv2 = nn.Conv2d(in_channels, out_channels, kernel_size, padding=1)
        self.bn2 = nn.BatchNorm2d(in_channels)

    def forward(self, x_in):
        x = F.relu(self.bn1(self.conv1(x_in)))
        return self.bn2(self.conv2(x)) + x_in


class _StandInGenerativeResnet(nn.Module):
    def __init__(self, input_channels=4, output_channels=1, channel_size=32, dropout=False, prob=0.0):
        super().__init__()
        c = channel_size
        self.conv1 = nn.Conv2d(input_channels, c, kernel_size=9, stride=1, padding=4)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, c * 2, kernel_size=4, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(c * 2)
        self.conv3 = nn.Conv2d(c * 2, c * 4, kernel_size=4, stride=2, padding=1)
        self.bn3 = nn.BatchNorm2d(c * 4)
        block = type(self).block  # set when the stand-in is placed at its legacy module path
        for i in range(1, 6):
            setattr(self, f"res{i}", block(c * 4, c * 4))
        self.conv4 = nn.ConvTranspose2d(c * 4, c * 2, kernel_size=4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(c * 2)
        self.conv5 = nn.ConvTranspose2d(c * 2, c, kernel_size=4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, kernel_size=9, stride=1, padding=4)
        self.pos_output = nn.Conv2d(c, output_channels, kernel_size=2)
        self.cos_output = nn.Conv2d(c, output_channels, kernel_size=2)
        self.sin_output = nn.Conv2d(c, output_channels, kernel_size=2)
        self.width_output = nn.Conv2d(c, output_channels, kernel_size=2)
        self.dropout = dropout
        self.dropout_pos = nn.Dropout(p=prob)
        self.dropout_cos = nn.Dropout(p=prob)
        self.dropout_sin = nn.Dropout(p=prob)
        self.dropout_wid = nn.Dropout(p=prob)

    def forward(self, x_in):
        x = F.relu(self.bn1(self.conv1(x_in)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = F.relu(self.bn3(self.conv3(x)))
        for i in range(1, 6):
            x = getattr(self, f"res{i}")(x)
        x = F.relu(self.bn4(self.conv4(x)))
        x = F.relu(self.bn5(self.conv5(x)))
        x = self.conv6(x)
        return self.pos_output(x), self.cos_output(x), self.sin_output(x), self.width_output(x)


@pytest.fixture
def legacy_modules():
    """Fake ``inference.models.grconvnet3`` / ``.grasp_model`` modules holding the stand-in classes."""
    names = ["inference", "inference.models", "inference.models.grconvnet3", "inference.models.grasp_model"]

    def install(block_module: str):
        mods = {n: types.ModuleType(n) for n in names}
        sys.modules.update(mods)
        blk = type("ResidualBlock", (_StandInResidualBlock,), {"__module__": block_module})
        gen = type(
            "GenerativeResnet",
            (_StandInGenerativeResnet,),
            {"__module__": "inference.models.grconvnet3", "block": blk},
        )
        mods[block_module].ResidualBlock = blk
        mods["inference.models.grconvnet3"].GenerativeResnet = gen
        return gen

    yield install
    for n in names:
        sys.modules.pop(n, None)


@pytest.mark.parametrize("block_module", ["inference.models.grconvnet3", "inference.models.grasp_model"])
def test_legacy_whole_module_pickle_loads_with_identical_outputs(tmp_path, legacy_modules, block_module):
    gen = legacy_modules(block_module)
    torch.manual_seed(0)
    net = gen(input_channels=4, channel_size=8, dropout=True, prob=0.1)
    _settle_bn(net, 4)
    x = torch.randn(2, 4, 32, 32, generator=torch.Generator().manual_seed(5))
    expected = _outputs(net, x)
    path = tmp_path / "epoch_30_iou_0.97"
    torch.save(net, path)
    with open(path, "rb") as f:
        raw = f.read()
    assert block_module.encode() in raw  # the pickle names the legacy path
    for n in ["inference.models.grasp_model", "inference.models.grconvnet3", "inference.models", "inference"]:
        del sys.modules[n]  # the original code is not installed when we load
    del net, gen
    module, spec = load_grconvnet_official(path)
    assert spec.name == "grconvnet3" and spec.modality == "rgbd" and spec.kwargs["channel_size"] == 8
    assert spec.kwargs["dropout"] is True and spec.kwargs["prob"] == pytest.approx(0.1)
    assert spec.width_scale == 112.0 and not module.training
    for a, b in zip(expected, _outputs(module, x), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)


def test_official_state_dict_files_load(tmp_path):
    torch.manual_seed(1)
    ours, _ = get_network("grconvnet3", channel_size=8, modality="depth")
    _settle_bn(ours, 1)
    path = tmp_path / "sd.pt"
    torch.save({"module." + k: v for k, v in ours.state_dict().items()}, path)  # DataParallel prefix too
    module, spec = load_grconvnet_official(path, input_size=300)
    assert spec.modality == "depth" and spec.input_size == 300 and spec.width_scale == 150.0
    x = torch.randn(1, 1, 32, 32)
    for a, b in zip(_outputs(ours, x), _outputs(module, x), strict=True):
        assert torch.equal(a, b)


def test_official_loader_rejects_other_architectures(tmp_path):
    path = tmp_path / "gg.pt"
    torch.save(get_network("ggcnn2")[0].state_dict(), path)
    with pytest.raises(CheckpointMismatchError, match="conv1.weight"):
        load_grconvnet_official(path)
    full = tmp_path / "gr_missing.pt"
    sd = get_network("grconvnet3", channel_size=8)[0].state_dict()
    del sd["res3.bn2.running_mean"]
    sd["extra.weight"] = torch.zeros(1)
    torch.save(sd, full)
    with pytest.raises(
        CheckpointMismatchError,
        match=r"missing keys: res3.bn2.running_mean.*unexpected keys: "
        r"extra.weight",
    ):
        load_grconvnet_official(full)


# ------------------------------------------------------------------------------------------ refusal
class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_malicious_pickle_is_refused_without_running(tmp_path):
    marker = tmp_path / "pwned"
    for i, save in enumerate((torch.save, lambda obj, p: p.write_bytes(pickle.dumps(obj, protocol=2)))):
        path = tmp_path / f"evil{i}.pt"
        save({"state_dict": _Evil(marker)}, path)
        with pytest.raises(GlobalNotAllowed, match=r"(posix|os|nt)\.system"):
            load_grconvnet_official(path)
        assert not marker.exists()


def test_unlisted_classes_are_refused_by_name(tmp_path):
    path = tmp_path / "linear.pt"
    torch.save(nn.Sequential(nn.Linear(2, 2)), path)
    with pytest.raises(GlobalNotAllowed) as e:
        restricted_torch_load(path)
    assert "torch.nn.modules.container.Sequential" in str(e.value)
    path2 = tmp_path / "ours.pt"
    torch.save(get_network("ggcnn2")[0], path2)  # a pickled module of some other package's class
    with pytest.raises(GlobalNotAllowed, match="grasp_sim.networks.ggcnn.GGCNN2"):
        restricted_torch_load(path2)


# ------------------------------------------------------------------------------------------ convert-checkpoint
def test_convert_checkpoint_cli_whole_module_pickle(tmp_path, legacy_modules, capsys):
    from grasp_sim.cli import main

    gen = legacy_modules("inference.models.grconvnet3")
    torch.manual_seed(2)
    net = gen(input_channels=1, channel_size=8)
    _settle_bn(net, 1)
    x = torch.randn(2, 1, 32, 32, generator=torch.Generator().manual_seed(6))
    expected = _outputs(net, x)
    src = tmp_path / "epoch_42_iou_0.93"
    torch.save(net, src)
    for n in ["inference.models.grasp_model", "inference.models.grconvnet3", "inference.models", "inference"]:
        del sys.modules[n]  # the original code is not installed when we convert
    del net, gen
    out = tmp_path / "conv" / "grconvnet3_official.pt"
    argv = ["convert-checkpoint", str(src), str(out), "--arch", "grconvnet3", "--mm-per-pixel", "1.2",
            "--crop", "objects", "--min-quality", "0.05", "--width-scale", "150", "--input-size", "300"]  # fmt: skip
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert str(out) in captured.out and "warning" not in captured.err
    manifest = read_manifest(out)
    provenance = manifest["training_data"]
    assert provenance["source_file"] == src.name and len(provenance["source_sha256"]) == 64
    assert isinstance(torch.load(out, weights_only=True), dict)  # a plain state_dict
    module, spec = load_checkpoint(out)
    assert (spec.name, spec.modality, spec.input_size, spec.kwargs) == ("grconvnet3", "depth", 300, {"channel_size": 8})
    assert spec.mm_per_pixel == 1.2 and spec.crop == "objects" and spec.min_quality == 0.05
    assert spec.width_scale == 150.0
    for a, b in zip(expected, _outputs(module, x), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)


def test_convert_checkpoint_state_dict_of_another_architecture(tmp_path):
    from grasp_sim.networks.checkpoints import CheckpointError, convert_checkpoint

    torch.manual_seed(3)
    gg, _ = get_network("ggcnn2")
    src = tmp_path / "ggcnn2_release.pth"
    torch.save({"model_state_dict": gg.state_dict()}, src)
    out = convert_checkpoint(src, tmp_path / "gg.pt", "ggcnn2", mm_per_pixel=1.5, min_quality=0.1)
    module, spec = load_checkpoint(out)
    assert spec.name == "ggcnn2" and spec.mm_per_pixel == 1.5 and spec.min_quality == 0.1 and spec.crop is None
    x = torch.randn(1, 1, 32, 32)
    for a, b in zip(_outputs(gg, x), _outputs(module, x), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(CheckpointError, match=r"supported are grconvnet3 .*ggcnn2.*rsconvnet"):
        convert_checkpoint(src, tmp_path / "x.pt", "resnet50", mm_per_pixel=1.0)
    with pytest.raises(CheckpointMismatchError, match=r"as --arch lrcnn.*missing keys"):
        convert_checkpoint(src, tmp_path / "x.pt", "lrcnn", mm_per_pixel=1.0)
    with pytest.raises(CheckpointError, match="overwrite the source"):
        convert_checkpoint(src, src, "ggcnn2", mm_per_pixel=1.0)
    with pytest.raises(CheckpointError, match="unknown spec fields"):
        convert_checkpoint(src, tmp_path / "x.pt", "ggcnn2", mm_per_pxl=1.0)
    assert not (tmp_path / "x.pt").exists()


def test_convert_checkpoint_refuses_a_foreign_global_without_running_it(tmp_path, capsys):
    from grasp_sim.cli import main

    marker = tmp_path / "pwned"
    src = tmp_path / "evil.pt"
    torch.save({"state_dict": _Evil(marker)}, src)
    out = tmp_path / "out.pt"
    assert main(["convert-checkpoint", str(src), str(out), "--arch", "grconvnet3", "--mm-per-pixel", "1"]) == 2
    err = capsys.readouterr().err
    assert re.search(r"error: pickle global (posix|os|nt)\.system is not allowed", err), err
    assert not marker.exists()  # nothing in the pickle ran
    assert not out.exists() and not out.with_suffix(".json").exists()  # and nothing was written


def test_convert_checkpoint_without_scale_warns(tmp_path, capsys):
    from grasp_sim.cli import main
    from grasp_sim.networks.checkpoints import ScaleNotDeclaredWarning, convert_checkpoint

    ours, _ = get_network("grconvnet3", channel_size=8)
    src = tmp_path / "sd.pt"
    torch.save(ours.state_dict(), src)
    out = tmp_path / "gr.pt"
    assert main(["convert-checkpoint", str(src), str(out), "--arch", "grconvnet3"]) == 0
    err = capsys.readouterr().err
    assert err.startswith("warning: no --mm-per-pixel given")
    assert "--mm-per-pixel" in err and "whole workspace" in err
    m = re.search(r"that is a (\d+)-px crop of ([\d.]+) mm per image pixel, resized to 224 px: ([\d.]+) mm", err)
    assert m, err
    crop_px, image_mm, input_mm = int(m[1]), float(m[2]), float(m[3])
    assert input_mm == pytest.approx(crop_px * image_mm / 224, rel=0.01) and 1.8 < input_mm < 2.3
    assert "Cornell" in err and "Jacquard" in err and "not published" in err
    _, spec = load_checkpoint(out)
    assert spec.mm_per_pixel is None and spec.crop is None and spec.min_quality is None
    with pytest.warns(ScaleNotDeclaredWarning, match="--mm-per-pixel"):  # the Python API warns too
        convert_checkpoint(src, tmp_path / "gr2.pt", "grconvnet3")


# ------------------------------------------------------------------------------------------ spec policy fields
def test_spec_min_quality_and_crop_round_trip_and_are_checked():
    from grasp_sim.networks import NetworkSpec

    spec = NetworkSpec("ggcnn2", min_quality=0.05, crop="objects", mm_per_pixel=1.5)
    d = spec.to_dict()
    assert d["min_quality"] == 0.05 and d["crop"] == "objects"
    assert NetworkSpec.from_dict(json.loads(json.dumps(d))) == spec
    assert NetworkSpec.from_dict(NetworkSpec("ggcnn2").to_dict()).min_quality is None
    bad_values = [
        ("min_quality", 1.0), ("min_quality", -0.1), ("min_quality", float("nan")), ("min_quality", "0.1"),
        ("min_quality", True), ("crop", "everything"), ("mm_per_pixel", 0.0), ("mm_per_pixel", -1.0),
    ]  # fmt: skip
    for key, value in bad_values:
        with pytest.raises(ValueError, match=key):
            NetworkSpec("ggcnn2", **{key: value})


def test_old_manifest_without_the_new_keys_loads(tmp_path):
    module, spec = get_network("ggcnn2")
    path = tmp_path / "old.pt"
    mpath = save_checkpoint(module, spec, path)
    manifest = json.loads(mpath.read_text())
    for key in ("min_quality", "crop"):
        del manifest["spec"][key]
    mpath.write_text(json.dumps(manifest))
    _, loaded = load_checkpoint(path)
    assert loaded.min_quality is None and loaded.crop is None and loaded == spec


def test_network_policy_takes_min_quality_and_crop_from_the_spec(tmp_path):
    from grasp_sim.policies.network import NetworkPolicy

    module, spec = get_network("ggcnn2", min_quality=0.07, crop="objects")
    path = tmp_path / "g.pt"
    save_checkpoint(module, spec, path)
    p = NetworkPolicy.from_name(str(path))
    assert (p.min_quality, p.crop_policy) == (0.07, "objects")
    d = p.describe()
    assert (d["min_quality"], d["min_quality_source"], d["crop"], d["crop_source"]) == (0.07, "spec", "objects", "spec")
    # explicit arguments win over the spec
    p = NetworkPolicy.from_name(str(path), crop="workspace", min_quality=0.3)
    d = p.describe()
    assert (d["min_quality"], d["min_quality_source"], d["crop"], d["crop_source"]) == (
        0.3, "argument", "workspace", "argument"
    )  # fmt: skip
    # a spec without them: the policy's defaults
    bare_module, bare = get_network("ggcnn2")
    d = NetworkPolicy(bare_module, bare).describe()
    assert (d["min_quality"], d["min_quality_source"], d["crop"], d["crop_source"]) == (
        NetworkPolicy.min_quality, "default", "workspace", "default"
    )  # fmt: skip
    assert NetworkPolicy.min_quality == 0.02


def test_the_shipped_default_model_declares_its_min_quality():

    from grasp_sim.cli import DEFAULT_MODEL
    from grasp_sim.resources import shipped_model

    manifest = read_manifest(shipped_model(DEFAULT_MODEL))
    assert manifest["spec"]["min_quality"] == 0.02  # chosen on the development seed (README)
