"""Import layering (geometry -> world -> grasping -> policies -> bench -> cli), read from the modules' own import
statements (importing them through the package would load the whole API)."""

import ast
from pathlib import Path

import grasp_sim

ROOT = Path(grasp_sim.__file__).parent


def _imports(rel: str) -> list[str]:
    tree = ast.parse((ROOT / rel).read_text())
    mods = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    return mods + [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]


def test_depth_maps_are_image_geometry():
    """height_map / workspace_mask sit below the policies: they need only the geometry layer."""
    ours = [m for m in _imports("grasping/depth.py") if m.startswith("grasp_sim")]
    assert ours == ["grasp_sim"]  # from grasp_sim import geometry
    assert "from grasp_sim import geometry as geo" in (ROOT / "grasping/depth.py").read_text()


def test_network_policy_imports_no_sibling_policy_but_base():
    siblings = {m for m in _imports("policies/network.py") if m.startswith("grasp_sim.policies")}
    assert siblings <= {"grasp_sim.policies.base"}, siblings
    for rel in ("policies/pipeline.py", "data/generate.py"):
        assert "grasp_sim.policies.heuristic" not in _imports(rel), rel


#: The layers, lowest first; a module may import its own layer and the ones below (docs/DESIGN.md, "Layers").
#: ``networks`` (torch models) sits beside ``grasping``; ``data`` (datasets, training) beside ``bench``.
RANK = {
    "errors": 0, "geometry": 0, "resources": 0,
    "world": 1,
    "grasping": 2, "networks": 2,
    "policies": 3,
    "data": 4, "bench": 4,
    "evaluation": 5, "envs": 5,
    "cli": 6, "__main__": 7,
}  # fmt: skip


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_every_import_goes_down_the_layers():
    """Every grasp_sim import of every module (lazy ones inside functions included) is of its own layer or below."""
    upward = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        module = ".".join(rel.parts).removesuffix(".__init__")
        if module == "grasp_sim":
            continue  # the package's flat API re-exports from every layer
        mine = _layer(module)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("grasp_sim"):
                targets = [node.module] if node.module != "grasp_sim" else [f"grasp_sim.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names if a.name.startswith("grasp_sim")]
            else:
                continue
            for t in targets:
                theirs = _layer(t)
                if theirs in RANK and RANK[theirs] > RANK[mine]:
                    upward.append(f"{module} imports {t}")
    assert not upward, upward
    assert set(RANK) >= {p.stem if p.is_file() else p.name for p in ROOT.iterdir()
                         if (p.suffix == ".py" or (p / "__init__.py").is_file()) and p.stem != "__init__"}


def test_the_policy_contract_imports_no_policy():
    assert not [m for m in _imports("policies/base.py") if m.startswith("grasp_sim.policies")]
