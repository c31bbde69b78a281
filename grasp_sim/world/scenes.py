"""Seeded scene generators: which pool objects go where.

Each generator is a small named function registered in :data:`SCENE_TYPES` and called through
:func:`plan_scene`; randomness comes in as a ``numpy.random.Generator``, never from global state.

* ``single``  — one object, random position in the workspace, random yaw, resting upright.
* ``multi``   — k objects, separated (bounding rectangles at least ``gap`` apart).
* ``clutter`` — 10–15 objects dropped as a pile over a small region with random orientations, then settled.
* ``packed``  — k objects upright with random yaw in a small square, rectangles allowed to touch (no gap).
* ``file``    — objects and poses read from a TOML file (hand-made hard cases), see :func:`load_scene_file`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_sim.errors import SceneFileError, WorkspaceError, lookup
from grasp_sim.geometry import is_finite_number
from grasp_sim.world.objects import get_object
from grasp_sim.world.scene import ArmLayout, check_placement
from grasp_sim.world.world import Placement, yaw_quat

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class ScenePlan:
    """Placements for one scene plus how long to settle it (s)."""

    type: str
    placements: tuple[Placement, ...]
    settle_time: float = 1.0


def random_quat(rng: np.random.Generator) -> tuple[float, float, float, float]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in (q if q[0] >= 0 else -q))  # type: ignore[return-value]


def _upright(name: str, x: float, y: float, yaw: float) -> tuple[tuple[float, float, float], tuple]:
    return (x, y, 0.002), yaw_quat(yaw)


def _obb_corners(name: str, x: float, y: float, yaw: float, pad: float) -> np.ndarray:
    dx, dy, _ = get_object(name).dimensions
    hx, hy = 0.5 * dx + pad, 0.5 * dy + pad
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quads (4, 2)."""
    for poly in (a, b):
        for k in range(4):
            e = poly[(k + 1) % 4] - poly[k]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def _sample_separated(
    names: Sequence[str], layout: ArmLayout, rng: np.random.Generator, gap: float, region: float | None = None
) -> list[tuple[float, float, float]]:
    """Rejection-sample (x, y, yaw) whose bounding rectangles are ``gap`` apart, centres inside the workspace
    (or inside a ``2*region`` square at its centre)."""
    ws = layout.workspace
    cx, cy = ws.centre
    for _ in range(100):
        placed: list[tuple[float, float, float]] = []
        boxes: list[np.ndarray] = []
        ok = True
        for n in names:
            half_min = 0.5 * min(get_object(n).dimensions[:2])
            for _ in range(300):
                if region is None:
                    x = rng.uniform(ws.x[0] + half_min, ws.x[1] - half_min)
                    y = rng.uniform(ws.y[0] + half_min, ws.y[1] - half_min)
                else:
                    x, y = cx + rng.uniform(-region, region), cy + rng.uniform(-region, region)
                yaw = rng.uniform(-math.pi, math.pi)
                box = _obb_corners(n, x, y, yaw, 0.5 * gap)
                if not any(_overlap(box, b) for b in boxes):
                    placed.append((x, y, yaw))
                    boxes.append(box)
                    break
            else:
                ok = False
                break
        if ok:
            return placed
    raise WorkspaceError(
        f"could not place {len(names)} objects {list(names)} apart by {gap} m in the workspace"
    )


def plan_single(
    pool: Sequence[str], layout: ArmLayout, rng: np.random.Generator, *, index: int | None = None
) -> ScenePlan:
    i = int(rng.integers(len(pool))) if index is None else index
    ((x, y, yaw),) = _sample_separated([pool[i]], layout, rng, gap=0.0)
    pos, quat = _upright(pool[i], x, y, yaw)
    return ScenePlan("single", (Placement(i, pos, quat),), settle_time=1.0)


def _choose(pool: Sequence[str], k: int, rng: np.random.Generator) -> list[int]:
    if k > len(pool):
        raise ValueError(f"scene asks for {k} objects but the pool has {len(pool)}")
    return sorted(int(i) for i in rng.choice(len(pool), size=k, replace=False))


def plan_multi(
    pool: Sequence[str], layout: ArmLayout, rng: np.random.Generator, *, k: int = 4, gap: float = 0.04
) -> ScenePlan:
    idx = _choose(pool, k, rng)
    poses = _sample_separated([pool[i] for i in idx], layout, rng, gap=gap)
    pl = [Placement(i, *_upright(pool[i], x, y, yaw)) for i, (x, y, yaw) in zip(idx, poses, strict=True)]
    return ScenePlan("multi", tuple(pl), settle_time=1.0)


def plan_packed(
    pool: Sequence[str], layout: ArmLayout, rng: np.random.Generator, *, k: int = 5, region: float = 0.1
) -> ScenePlan:
    idx = _choose(pool, k, rng)
    poses = _sample_separated([pool[i] for i in idx], layout, rng, gap=0.0, region=region)
    pl = [Placement(i, *_upright(pool[i], x, y, yaw)) for i, (x, y, yaw) in zip(idx, poses, strict=True)]
    return ScenePlan("packed", tuple(pl), settle_time=1.5)


def plan_clutter(
    pool: Sequence[str],
    layout: ArmLayout,
    rng: np.random.Generator,
    *,
    k_min: int = 10,
    k_max: int = 15,
    region: float = 0.09,
) -> ScenePlan:
    """A pile: objects dropped one above the other over a ``2*region`` square at the workspace centre."""
    k = int(rng.integers(k_min, k_max + 1))
    idx = _choose(pool, min(k, len(pool)), rng)
    order = [idx[j] for j in rng.permutation(len(idx))]
    cx, cy = layout.workspace.centre
    pl, z = [], 0.02
    for i in order:
        dims = get_object(pool[i]).dimensions
        z += 0.5 * max(dims) + 0.01
        x, y = cx + rng.uniform(-region, region), cy + rng.uniform(-region, region)
        pl.append(Placement(i, (x, y, z), random_quat(rng)))
        z += 0.5 * max(dims)
    return ScenePlan("clutter", tuple(pl), settle_time=3.0)


#: The keys of a scene file's ``[[object]]`` entry.
SCENE_FILE_KEYS = ("name", "pos", "yaw_deg")
#: Highest start height (m) of an object in a scene file: objects rest on the table or drop from above it.
MAX_DROP_HEIGHT = 1.0


def load_scene_file(path: str | Path, pool: Sequence[str], layout: ArmLayout) -> ScenePlan:
    """Read a hand-made scene: ``[[object]]`` entries with ``name``, ``pos = [x, y]`` or ``[x, y, z]`` (m,
    ``0 <= z <= MAX_DROP_HEIGHT``), and optional ``yaw_deg``. Objects are matched to the pool by name, in order.

    Errors (:class:`~grasp_sim.errors.SceneFileError`) name the file and the entry at fault.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:  # ValueError: TOMLDecodeError, UnicodeDecodeError, a NUL in the path
        raise SceneFileError(f"{path}: cannot read scene file: {e}") from None
    unknown = sorted(set(data) - {"object"})
    if unknown:
        raise SceneFileError(f"{path}: unknown keys {unknown}; a scene file holds only [[object]] entries")
    entries = data.get("object")
    if not isinstance(entries, list) or not entries:
        raise SceneFileError(f"{path}: needs at least one [[object]] entry")
    used: set[int] = set()
    pl = []
    for n, e in enumerate(entries):
        where = f"{path}: [[object]] entry {n}"
        if not isinstance(e, dict) or "name" not in e or "pos" not in e:
            raise SceneFileError(f"{where}: needs 'name' and 'pos'")
        bad = sorted(set(e) - set(SCENE_FILE_KEYS))
        if bad:
            raise SceneFileError(f"{where}: unknown keys {bad}; valid keys: {list(SCENE_FILE_KEYS)}")
        name = e["name"]
        if not isinstance(name, str):
            raise SceneFileError(f"{where}: 'name' must be an object name, got {name!r}")
        try:
            get_object(name)
        except KeyError as err:
            raise SceneFileError(f"{where}: {err}") from None
        pos = e["pos"]
        if not (isinstance(pos, list) and len(pos) in (2, 3) and all(map(is_finite_number, pos))):
            raise SceneFileError(
                f"{where} ({name}): 'pos' must be [x, y] or [x, y, z], finite numbers in metres, got {pos!r}"
            )
        z = float(pos[2]) if len(pos) == 3 else 0.002
        if not 0.0 <= z <= MAX_DROP_HEIGHT:
            raise SceneFileError(
                f"{where} ({name}): 'pos' z = {z} m must be in [0, {MAX_DROP_HEIGHT}] m (the table top is z = 0)"
            )
        yaw = e.get("yaw_deg", 0.0)
        if not is_finite_number(yaw):
            raise SceneFileError(f"{where} ({name}): 'yaw_deg' must be a finite number of degrees, got {yaw!r}")
        try:
            check_placement(layout, name, float(pos[0]), float(pos[1]))
        except WorkspaceError as err:
            raise SceneFileError(f"{where}: {err}") from None
        cands = [i for i, p in enumerate(pool) if p == name and i not in used]
        if not cands:
            raise SceneFileError(
                f"{where}: object {name!r} is not in the scene's object pool {sorted(set(pool))}"
            )
        used.add(cands[0])
        pl.append(Placement(cands[0], (float(pos[0]), float(pos[1]), z), yaw_quat(math.radians(yaw))))
    return ScenePlan("file", tuple(pl), settle_time=1.0)


SceneFn = Callable[..., ScenePlan]
SCENE_TYPES: dict[str, SceneFn] = {
    "single": plan_single,
    "multi": plan_multi,
    "clutter": plan_clutter,
    "packed": plan_packed,
}


def plan_scene(
    scene_type: str, pool: Sequence[str], layout: ArmLayout, rng: np.random.Generator, **params
) -> ScenePlan:
    """Plan a scene of a registered type (unknown types list the valid ones)."""
    fn = lookup("scene type", SCENE_TYPES, scene_type)
    return fn(pool, layout, rng, **params)
