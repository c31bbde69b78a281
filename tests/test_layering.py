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
