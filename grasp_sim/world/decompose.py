"""Convex decomposition of object meshes, keyed on a content hash so it runs once and is committed.

MuJoCo collides a mesh as its convex hull, so a non-convex object is given as several convex pieces. Pieces
are written as ``collision/<hash12>_<NN>.obj`` beside the visual mesh, where ``hash12`` is the first 12 hex
digits of sha256 over the visual mesh (vertex and face arrays, as read back from ``visual.obj``) and the
decomposition parameters. :func:`ensure_pieces` reuses pieces whose hash matches and only then calls coacd,
which is imported lazily: loading objects at run time never needs it.

Two methods:

* ``hull`` -- one piece, the convex hull of the mesh (convex or nearly convex objects: box, can, apple...).
* ``coacd`` -- approximate convex decomposition (Wei et al., SIGGRAPH 2022) with a fixed seed and
  ``max_convex_hull`` (about 10 pieces: DESIGN.md measured 10 pieces ~40% cheaper per clutter step than 25 at
  equal grasp success).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # imported where used: ~0.5 s, and reading pieces (every world build) does not need it
    import trimesh

#: Decimal places of coordinates in the OBJ files we write (metres: 1 micrometre).
OBJ_DECIMALS = 6


@dataclass(frozen=True)
class DecompositionParams:
    """How an object's collision pieces are made. ``method`` is ``"hull"`` or ``"coacd"``.

    The coacd fields mirror ``coacd.run_coacd``'s keyword arguments; they are ignored (and not hashed) for
    ``hull``. ``split_parts=True`` decomposes each connected closed part of the mesh on its own (a mug body
    and its handle, whose ends are buried in the wall, are two overlapping closed parts; coacd wants one
    manifold),
    each with ``max_convex_hull`` pieces at most, or ``part_max_convex_hull[i]`` for part ``i`` when given.
    """

    method: str = "coacd"
    threshold: float = 0.05
    max_convex_hull: int = 10
    preprocess_mode: str = "auto"
    preprocess_resolution: int = 50
    resolution: int = 2000
    mcts_nodes: int = 20
    mcts_iterations: int = 150
    mcts_max_depth: int = 3
    max_ch_vertex: int = 128
    seed: int = 0
    split_parts: bool = False
    part_max_convex_hull: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.method not in ("hull", "coacd"):
            raise ValueError(f"decomposition method must be 'hull' or 'coacd', got {self.method!r}")

    @classmethod
    def from_dict(cls, d: dict) -> DecompositionParams:
        """Inverse of :meth:`to_dict` (e.g. the ``[decomposition]`` table of an ``object.toml``)."""
        d = dict(d)
        if "part_max_convex_hull" in d:
            d["part_max_convex_hull"] = tuple(d["part_max_convex_hull"])
        return cls(**d)

    def to_dict(self) -> dict:
        """The parameters that define the result (what is hashed and written to ``object.toml``)."""
        if self.method == "hull":
            return {"method": "hull"}
        d = asdict(self)
        d["part_max_convex_hull"] = list(self.part_max_convex_hull)
        return d


HULL = DecompositionParams(method="hull")


# ---------------------------------------------------------------------------------------------- OBJ I/O
def obj_text(vertices: NDArray, faces: NDArray, comment: str = "") -> str:
    """Deterministic OBJ text (``v`` and ``f`` lines only, 1-based triangle indices)."""
    fmt = f"{{:.{OBJ_DECIMALS}f}}"
    lines = [f"# {line}" for line in comment.splitlines()] if comment else []
    v = np.round(np.asarray(vertices, dtype=np.float64), OBJ_DECIMALS)
    v[v == 0.0] = 0.0  # no "-0.000000": rounding noise around zero must not flip a sign in the file
    for x, y, z in v:
        lines.append(f"v {fmt.format(x)} {fmt.format(y)} {fmt.format(z)}")
    for a, b, c in np.asarray(faces, dtype=np.int64) + 1:
        lines.append(f"f {a} {b} {c}")
    return "\n".join(lines) + "\n"


def parse_obj(text: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices (N, 3) and triangle faces (M, 3, 0-based) of OBJ text with ``v`` and ``f`` lines."""
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append([float(t) for t in line.split()[1:4]])
        elif line.startswith("f "):
            idx = [int(t.split("/")[0]) - 1 for t in line.split()[1:]]
            faces.extend([idx[0], idx[i], idx[i + 1]] for i in range(1, len(idx) - 1))
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(
        -1, 3
    )


def read_obj(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """:func:`parse_obj` of a file."""
    return parse_obj(Path(path).read_text())


def canonical_obj(vertices: NDArray, faces: NDArray, comment: str = "") -> tuple[str, NDArray, NDArray]:
    """OBJ text and the arrays as read back from it (rounded), so hashes agree with the committed file."""
    text = obj_text(vertices, faces, comment)
    v, f = parse_obj(text)
    return text, v, f


# ------------------------------------------------------------------------------------------------ hashing
def decomposition_hash(vertices: NDArray, faces: NDArray, params: DecompositionParams) -> str:
    """First 12 hex digits of sha256 over the mesh arrays (little-endian f8 / i8) and the parameters."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    h.update(json.dumps(params.to_dict(), sort_keys=True).encode())
    return h.hexdigest()[:12]


def piece_paths(collision_dir: Path, hash12: str) -> list[Path]:
    """Existing pieces ``<hash12>_<NN>.obj`` in ``collision_dir``, in piece order."""
    return sorted(collision_dir.glob(f"{hash12}_[0-9][0-9].obj"))


# ------------------------------------------------------------------------------------------ decomposition
def _as_hull(points: NDArray) -> trimesh.Trimesh:
    import trimesh

    hull = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    if hull.volume < 0:
        hull.invert()
    return hull


def connected_parts(vertices: NDArray, faces: NDArray) -> list[tuple[NDArray, NDArray]]:
    """The vertex-connected parts of a mesh, each re-indexed, ordered by their first vertex index."""
    parent = np.arange(len(vertices))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b, c in faces:
        ra, rb, rc = find(a), find(b), find(c)
        root = min(ra, rb, rc)
        parent[ra] = parent[rb] = parent[rc] = root
    roots = np.array([find(i) for i in range(len(vertices))])
    parts = []
    for r in sorted(set(roots[faces[:, 0]].tolist())):
        fmask = roots[faces[:, 0]] == r
        used = np.unique(faces[fmask])
        remap = np.full(len(vertices), -1)
        remap[used] = np.arange(len(used))
        parts.append((vertices[used], remap[faces[fmask]]))
    return parts


def decompose(vertices: NDArray, faces: NDArray, params: DecompositionParams) -> list[trimesh.Trimesh]:
    """Convex pieces of a mesh, each a clean convex hull with outward faces, in a deterministic order.

    ``hull`` returns the mesh's convex hull; ``coacd`` runs coacd (imported here, and only here).
    """
    if params.method == "hull":
        return [_as_hull(vertices)]
    import coacd  # noqa: PLC0415 -- heavy optional dependency, needed only to regenerate assets

    coacd.set_log_level("error")
    extra = ("method", "split_parts", "part_max_convex_hull")
    kwargs = {k: v for k, v in params.to_dict().items() if k not in extra}
    parts = connected_parts(vertices, faces) if params.split_parts else [(vertices, faces)]
    budgets = params.part_max_convex_hull or (params.max_convex_hull,) * len(parts)
    if len(budgets) != len(parts):
        raise ValueError(f"part_max_convex_hull has {len(budgets)} entries for {len(parts)} parts")
    pieces = []
    for (v, f), budget in zip(parts, budgets, strict=True):
        kwargs["max_convex_hull"] = int(budget)
        out = coacd.run_coacd(coacd.Mesh(np.asarray(v, float), np.asarray(f, np.int64)), **kwargs)
        pieces += [_as_hull(pv) for pv, _ in out if len(pv) >= 4]
    # coacd's output order is deterministic for a seed, but sort by position so names do not depend on it.
    pieces.sort(key=lambda p: tuple(np.round(p.bounds.mean(axis=0)[::-1], 5)))
    return pieces


def ensure_pieces(
    folder: Path,
    vertices: NDArray,
    faces: NDArray,
    params: DecompositionParams,
    allow_decompose: bool = True,
) -> tuple[str, list[Path], bool]:
    """Make sure ``folder/collision`` holds the pieces for this mesh and these parameters.

    Returns ``(hash12, piece paths, decomposed)``; ``decomposed`` is True when the pieces had to be computed.
    Pieces with another hash (stale) are removed when new ones are written. Raises ``FileNotFoundError`` if
    the pieces are missing and ``allow_decompose`` is False.
    """
    hash12 = decomposition_hash(vertices, faces, params)
    cdir = Path(folder) / "collision"
    existing = piece_paths(cdir, hash12)
    if existing:
        return hash12, existing, False
    if not allow_decompose:
        raise FileNotFoundError(
            f"no collision pieces {hash12}_NN.obj in {cdir} and decomposition is disabled"
        )
    pieces = decompose(vertices, faces, params)
    if not 1 <= len(pieces) <= 99:
        raise RuntimeError(f"decomposition of {folder.name} gave {len(pieces)} pieces")
    cdir.mkdir(parents=True, exist_ok=True)
    for old in cdir.glob("*.obj"):
        old.unlink()
    paths = []
    for i, piece in enumerate(pieces):
        path = cdir / f"{hash12}_{i:02d}.obj"
        path.write_text(
            obj_text(piece.vertices, piece.faces, f"convex piece {i} of {folder.name} ({params.method})")
        )
        paths.append(path)
    return hash12, paths, True


def piece_meshes(paths: Sequence[Path]) -> list[trimesh.Trimesh]:
    """Load pieces written by :func:`ensure_pieces`."""
    import trimesh

    return [trimesh.Trimesh(*read_obj(p), process=False) for p in paths]
