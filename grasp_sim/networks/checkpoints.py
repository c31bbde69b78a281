"""Weights on disk: state_dict files with a JSON manifest, and official GR-ConvNet checkpoints.

Our format (see ``models/README.md``): ``NAME.pt`` holds only a ``state_dict``
(``torch.save(module.state_dict())``, loadable with ``torch.load(weights_only=True)``); ``NAME.json``
beside it is the manifest — the :class:`NetworkSpec` (architecture, its arguments, modality and channel
order, input size, width scale, smoothing), training data, metrics, and the sha256 of the weights file,
which :func:`load_checkpoint` verifies.

Official GR-ConvNet releases are either state_dict files or whole pickled modules (``torch.save(net)``), whose
classes are recorded as ``inference.models.grconvnet3.GenerativeResnet`` and ``ResidualBlock`` under
``inference.models.grconvnet3`` or ``inference.models.grasp_model``. :func:`load_grconvnet_official` reads
both through :class:`RestrictedUnpickler`, which maps those names onto :mod:`grasp_sim.networks.grconvnet` and
allows only the handful of torch / builtin / collections names a module pickle needs: any other global
(``os.system``, ``builtins.eval``, a class of some other package) raises :class:`GlobalNotAllowed` before
it is imported, so nothing in the file runs. The trust model is written out in ``models/README.md``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import pickle
import types
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import torch
from torch import nn

from grasp_sim.errors import ConfigurationError
from grasp_sim.networks.base import NetworkSpec
from grasp_sim.networks.grconvnet import DEFAULT_SPEC as GRCONVNET_SPEC
from grasp_sim.networks.grconvnet import GenerativeResnet, ResidualBlock
from grasp_sim.networks.registry import build_network

MANIFEST_FORMAT = "grasp_sim.checkpoint/1"


class CheckpointError(ConfigurationError):
    """A checkpoint or manifest that cannot be used; the message names the file and the problem."""


class ChecksumError(CheckpointError):
    """The weights file does not have the sha256 its manifest records."""


class CheckpointMismatchError(CheckpointError):
    """A state_dict that does not fit the network: missing, unexpected or differently shaped tensors."""

    def __init__(self, source: str, missing: list[str], unexpected: list[str], shapes: list[str]):
        self.missing, self.unexpected, self.shapes = missing, unexpected, shapes
        parts = []
        if missing:
            parts.append(f"missing keys: {', '.join(missing)}")
        if unexpected:
            parts.append(f"unexpected keys: {', '.join(unexpected)}")
        if shapes:
            parts.append(f"shape mismatches: {', '.join(shapes)}")
        super().__init__(f"{source} does not fit the network: " + "; ".join(parts))


class GlobalNotAllowed(CheckpointError, pickle.UnpicklingError):
    """A pickle asked for a global outside the allow-list; it was not imported and nothing was called."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name
        super().__init__(
            f"pickle global {module}.{name} is not allowed: only GR-ConvNet's classes and the torch / "
            "builtin types a module pickle needs may be loaded (see models/README.md, trust model)"
        )


# ------------------------------------------------------------------------------------------ hashing / i/o
def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def manifest_path(path: str | Path) -> Path:
    """``NAME.json`` for ``NAME.pt`` (or the path itself when it is the manifest)."""
    p = Path(path)
    return p if p.suffix == ".json" else p.with_suffix(".json")


def load_state_dict_checked(module: nn.Module, state_dict: Mapping[str, torch.Tensor], source: str) -> None:
    """``module.load_state_dict(state_dict)``, or :class:`CheckpointMismatchError` naming every bad key."""
    own = module.state_dict()
    missing = sorted(k for k in own if k not in state_dict)
    unexpected = sorted(k for k in state_dict if k not in own)
    shapes = sorted(
        f"{k} {tuple(state_dict[k].shape)} vs {tuple(own[k].shape)}"
        for k in own
        if k in state_dict and tuple(state_dict[k].shape) != tuple(own[k].shape)
    )
    if missing or unexpected or shapes:
        raise CheckpointMismatchError(source, missing, unexpected, shapes)
    module.load_state_dict(state_dict, strict=True)


def save_checkpoint(
    module: nn.Module,
    spec: NetworkSpec,
    path: str | Path,
    *,
    training_data: Mapping[str, Any] | str | None = None,
    metrics: Mapping[str, Any] | None = None,
    notes: str = "",
) -> Path:
    """Write ``path`` (the state_dict) and its manifest ``NAME.json``; return the manifest path.

    training_data: what the weights were trained on (a dataset name, or a dict: dataset, split, images,
    epochs…).
    metrics: measured results (rectangle accuracy, success rates…), stored as given; keep them out of file
    names.
    """
    path = Path(path)
    if path.suffix == ".json":
        raise ValueError(f"{path}: the weights path must not end in .json (that is the manifest)")
    path.parent.mkdir(parents=True, exist_ok=True)
    state = OrderedDict((k, v.detach().cpu().contiguous()) for k, v in module.state_dict().items())
    torch.save(state, path)
    manifest = {
        "format": MANIFEST_FORMAT,
        "weights": path.name,
        "sha256": sha256_file(path),
        "bytes": path.stat().st_size,
        "parameters": sum(p.numel() for p in module.parameters()),
        "spec": spec.to_dict(),
        "training_data": training_data,
        "metrics": dict(metrics) if metrics is not None else None,
        "notes": notes,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        "torch_version": torch.__version__,
    }
    out = manifest_path(path)
    out.write_text(json.dumps(manifest, indent=2, sort_keys=False) + "\n")
    return out


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of a checkpoint (given the ``.pt`` or the ``.json`` path), checked for required fields."""
    mpath = manifest_path(path)
    if not mpath.is_file():
        raise CheckpointError(f"{mpath}: manifest not found (a checkpoint is NAME.pt plus NAME.json)")
    try:
        manifest = json.loads(mpath.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{mpath}: not valid JSON: {e}") from e
    missing = [k for k in ("format", "weights", "sha256", "spec") if k not in manifest]
    if missing:
        raise CheckpointError(f"{mpath}: manifest lacks {', '.join(missing)}")
    if manifest["format"] != MANIFEST_FORMAT:
        raise CheckpointError(f"{mpath}: format {manifest['format']!r}, expected {MANIFEST_FORMAT!r}")
    return manifest


def load_checkpoint(
    path: str | Path, *, map_location: str | torch.device = "cpu", verify: bool = True
) -> tuple[nn.Module, NetworkSpec]:
    """Build the network a manifest describes and load its weights; returns ``(module in eval mode, spec)``.

    path: the weights file or its manifest. The weights' sha256 is checked against the manifest
    (:class:`ChecksumError`) unless ``verify=False``; a state_dict that does not fit raises
    :class:`CheckpointMismatchError` naming the missing, unexpected and mis-shaped keys.
    """
    mpath = manifest_path(path)
    manifest = read_manifest(mpath)
    named = manifest["weights"]
    if not isinstance(named, str) or not named or Path(named).name != named:
        raise CheckpointError(f"{mpath}: 'weights' must be a file name beside the manifest, got {named!r}")
    weights = mpath.parent / named
    given = Path(path)
    if given.suffix != ".json" and given.name != named:
        # NAME.pt is what was asked for: loading another file that NAME.json happens to name would measure
        # weights nobody chose (a copied or renamed checkpoint pair).
        raise CheckpointError(
            f"{given} was asked for, but its manifest {mpath} describes the weights file {named!r}: a copied or "
            f"renamed checkpoint? Load {weights}, or re-save the checkpoint under its new name (save_checkpoint)"
        )
    if not weights.is_file():
        raise CheckpointError(f"{mpath}: weights file {weights.name} not found beside the manifest")
    if verify:
        digest = sha256_file(weights)
        if digest != manifest["sha256"]:
            raise ChecksumError(
                f"{weights}: sha256 {digest} differs from the sha256 {manifest['sha256']} that its manifest {mpath} "
                "records: the weights were changed or replaced after saving"
            )
    try:
        spec = NetworkSpec.from_dict(manifest["spec"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{mpath}: bad spec: {e}") from e
    module = build_network(spec)
    state = torch.load(weights, map_location=map_location, weights_only=True)
    if not isinstance(state, Mapping):
        raise CheckpointError(f"{weights}: expected a state_dict, found {type(state).__name__}")
    load_state_dict_checked(module, state, str(weights))
    return module.to(map_location).eval(), spec


# ------------------------------------------------------------------------------------------ restricted pickle
#: Legacy GR-ConvNet class paths → our classes.
LEGACY_CLASSES: dict[tuple[str, str], type] = {
    ("inference.models.grconvnet3", "GenerativeResnet"): GenerativeResnet,
    ("inference.models.grconvnet3", "ResidualBlock"): ResidualBlock,
    ("inference.models.grasp_model", "ResidualBlock"): ResidualBlock,
}

#: The torch / builtin / collections names a pickled GR-ConvNet module (or a state_dict) needs.
#: Storage types (``torch.FloatStorage`` …) are resolved by torch.load itself before this list is consulted.
ALLOWED_GLOBALS: frozenset[tuple[str, str]] = frozenset(
    {
        ("collections", "OrderedDict"),
        ("builtins", "set"),
        ("builtins", "frozenset"),
        ("torch._utils", "_rebuild_tensor"),
        ("torch._utils", "_rebuild_tensor_v2"),
        ("torch._utils", "_rebuild_parameter"),
        ("torch._utils", "_rebuild_parameter_with_state"),
        ("torch.nn.parameter", "Parameter"),
        ("torch.nn.modules.conv", "Conv2d"),
        ("torch.nn.modules.conv", "ConvTranspose2d"),
        ("torch.nn.modules.batchnorm", "BatchNorm2d"),
        ("torch.nn.modules.dropout", "Dropout"),
    }
)

_PY2_MODULES = {"__builtin__": "builtins", "copy_reg": "copyreg"}


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler whose ``find_class`` resolves only :data:`LEGACY_CLASSES` and :data:`ALLOWED_GLOBALS`.

    Everything else raises :class:`GlobalNotAllowed` — before import, so a ``__reduce__`` that names
    ``os.system`` never gets the function, let alone calls it.
    """

    def find_class(self, module: str, name: str) -> Any:
        if not isinstance(module, str) or not isinstance(name, str):
            raise GlobalNotAllowed(str(module), str(name))
        module = _PY2_MODULES.get(module, module)
        key = (module, name)
        if key in LEGACY_CLASSES:
            return LEGACY_CLASSES[key]
        if key in ALLOWED_GLOBALS:
            return super().find_class(module, name)
        raise GlobalNotAllowed(module, name)


def _restricted_load(file: IO[bytes], **kwargs: Any) -> Any:
    return RestrictedUnpickler(file, **kwargs).load()


#: A pickle-module stand-in for ``torch.load(pickle_module=...)``.
restricted_pickle = types.ModuleType("grasp_sim_restricted_pickle")
restricted_pickle.Unpickler = RestrictedUnpickler  # type: ignore[attr-defined]
restricted_pickle.load = _restricted_load  # type: ignore[attr-defined]
restricted_pickle.UnpicklingError = pickle.UnpicklingError  # type: ignore[attr-defined]


def restricted_torch_load(path: str | Path | IO[bytes], map_location: str | torch.device = "cpu") -> Any:
    """``torch.load`` through :class:`RestrictedUnpickler` (zip and legacy formats)."""
    return torch.load(path, map_location=map_location, pickle_module=restricted_pickle, weights_only=False)


_MODALITY_BY_CHANNELS = {1: "depth", 3: "rgb", 4: "rgbd"}


def _unwrap_state_dict(obj: Any, source: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    extra: dict[str, Any] = {}
    if isinstance(obj, nn.Module):
        if isinstance(obj, GenerativeResnet):
            extra["dropout"] = bool(obj.__dict__.get("dropout", False))
            drop = obj._modules.get("dropout_pos")
            if isinstance(drop, nn.Dropout):
                extra["prob"] = float(drop.p)
        obj = obj.state_dict()
    elif isinstance(obj, Mapping):
        for key in ("state_dict", "model_state_dict", "model", "net"):
            if key in obj and isinstance(obj[key], Mapping | nn.Module):
                return _unwrap_state_dict(obj[key], source)
    if not isinstance(obj, Mapping) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointError(f"{source}: neither a GR-ConvNet module nor a state_dict of tensors")
    state = {}
    for k, v in obj.items():
        k = str(k)
        state[k[len("module.") :] if k.startswith("module.") else k] = v
    return state, extra


def load_grconvnet_official(
    path: str | Path | IO[bytes],
    *,
    modality: str | None = None,
    input_size: int = 224,
    width_scale: float | None = None,
    map_location: str | torch.device = "cpu",
) -> tuple[GenerativeResnet, NetworkSpec]:
    """Load an official GR-ConvNet checkpoint (state_dict or whole pickled module) without its code.

    Channel size, input and output channels are read from the weights; modality defaults from the input
    channels (1 depth, 3 rgb, 4 rgbd as [depth, r, g, b]). width_scale defaults to ``input_size / 2``, what
    the official training divides widths by (112 for 224² crops); its inference code's ×150 is the known
    1.34× trap.
    Returns a freshly built :class:`GenerativeResnet` in eval mode holding the weights, and its spec.
    """
    source = str(getattr(path, "name", path))
    obj = restricted_torch_load(path, map_location=map_location)
    state, extra = _unwrap_state_dict(obj, source)
    for key in ("conv1.weight", "pos_output.weight"):
        if key not in state:
            raise CheckpointMismatchError(source, [key], [], [])
    channel_size, input_channels = int(state["conv1.weight"].shape[0]), int(state["conv1.weight"].shape[1])
    output_channels = int(state["pos_output.weight"].shape[0])
    if modality is None:
        if input_channels not in _MODALITY_BY_CHANNELS:
            raise CheckpointError(f"{source}: {input_channels} input channels match no modality")
        modality = _MODALITY_BY_CHANNELS[input_channels]
    kwargs: dict[str, Any] = {"channel_size": channel_size}
    if output_channels != 1:
        kwargs["output_channels"] = output_channels
    if extra.get("dropout"):
        kwargs.update(dropout=True, prob=extra.get("prob", 0.0))
    spec = NetworkSpec(
        name=GRCONVNET_SPEC.name,
        arch_kwargs=kwargs,
        modality=modality,
        input_size=input_size,
        width_scale=width_scale if width_scale is not None else input_size / 2,
    )
    if spec.in_channels != input_channels:
        raise CheckpointError(
            f"{source}: weights take {input_channels} channels, modality {modality!r} has {spec.in_channels}"
        )
    module = GenerativeResnet(input_channels=input_channels, **kwargs)
    load_state_dict_checked(module, state, source)
    return module.to(map_location).eval(), spec
