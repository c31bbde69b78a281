"""Appearance: the table presets render as intended, random presets are seeded, names are validated."""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402

from grasp_sim.errors import UnknownNameError  # noqa: E402
from grasp_sim.world.appearance import (  # noqa: E402
    APPEARANCES,
    LIGHTING_PRESETS,
    PLAIN,
    TABLE_PRESETS,
    Appearance,
    apply_appearance,
    export_textures,
    get_appearance,
    lighting_look,
    table_look,
)
from grasp_sim.world.camera import Camera, CameraPose, CameraPreset, add_camera  # noqa: E402

G = mujoco.mjtGeom
PRESET = CameraPreset("small", 160, 120, math.radians(45.0), 0.01, 10.0, "none")


def make_spec(table_type: int = G.mjGEOM_PLANE) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.stat.extent = 2.0
    spec.worldbody.add_light(name="scene_light", pos=[0, 0, 2], dir=[0, 0, -1])  # replaced by the appearance
    spec.worldbody.add_geom(name="floor", type=G.mjGEOM_PLANE, size=[3, 3, 0.01], pos=[0, 0, -0.05])
    spec.worldbody.add_geom(name="table_top", type=table_type, size=[0.5, 0.4, 0.02], pos=[0, 0, -0.02])
    body = spec.worldbody.add_body(pos=[0.1, 0.05, 0.03])
    body.add_geom(type=G.mjGEOM_BOX, size=[0.03, 0.03, 0.03], rgba=[0.8, 0.1, 0.1, 1])
    add_camera(spec, "top", PRESET, CameraPose.overhead((0.0, 0.0), 0.7))
    return spec


def render(appearance: Appearance, table_type: int = G.mjGEOM_PLANE) -> np.ndarray:
    spec = make_spec(table_type)
    apply_appearance(spec, appearance)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with Camera(model, "top", PRESET.width, PRESET.height) as cam:
        return cam.capture(data).rgb


def table_pixels(rgb: np.ndarray) -> np.ndarray:
    """The left half of the image: table only (the box sits right of centre)."""
    return rgb[:, : rgb.shape[1] // 2 - 10].reshape(-1, 3).astype(float)


def test_cornell_white_is_bright_and_plain_wood_is_brown_and_textured():
    white = table_pixels(render(Appearance("cornell_white", "overhead")))
    wood = table_pixels(render(Appearance("wood", "overhead")))
    assert white.mean() > wood.mean() + 40
    assert 170 < white.mean() < 245 and (white >= 255).mean() < 0.01  # bright, not clipped
    r, g, b = wood.mean(axis=0)
    assert r > g > b and r - b > 40  # brown
    assert white.std(axis=0).max() < 3.0  # untextured and matte
    assert wood.mean(axis=1).std() > 5.0  # grain


@pytest.mark.parametrize("table_type", [G.mjGEOM_PLANE, G.mjGEOM_BOX])
def test_texture_shows_on_plane_and_box_tables(table_type):
    wood = table_pixels(render(Appearance("wood", "soft"), table_type))
    assert wood.mean(axis=1).std() > 5.0


def test_random_presets_are_seeded():
    a = render(Appearance("random", "random", seed=3))
    b = render(Appearance("random", "random", seed=3))
    c = render(Appearance("random", "random", seed=4))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c.astype(int)).mean() > 5


def test_seed_does_not_change_fixed_presets():
    np.testing.assert_array_equal(
        render(Appearance("wood", "overhead", 0)), render(Appearance("wood", "overhead", 9))
    )


def test_lighting_presets_differ():
    overhead = render(Appearance("cornell_white", "overhead")).astype(int)
    soft = render(Appearance("cornell_white", "soft")).astype(int)
    assert np.abs(overhead - soft).mean() > 2


def test_apply_replaces_lights_and_can_be_applied_twice():
    spec = make_spec()
    apply_appearance(spec, Appearance("random", "random", seed=1))
    apply_appearance(spec, Appearance("wood", "soft"))
    model = spec.compile()
    assert model.nlight == len(lighting_look(Appearance("wood", "soft")).lights) == 4
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, "scene_light") == -1
    table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table_top")
    assert (
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MATERIAL, model.geom_matid[table]) == "appearance_table"
    )


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(UnknownNameError, match="cornell_white, random, wood"):
        Appearance(table="marble")
    with pytest.raises(UnknownNameError, match="overhead, random, soft"):
        Appearance(lighting="disco")
    with pytest.raises(UnknownNameError, match="default"):
        get_appearance("nope")
    with pytest.raises(UnknownNameError, match="table_top"):
        apply_appearance(make_spec(), Appearance(), table_geom="desk")
    with pytest.raises(ValueError):
        Appearance(seed=-1)


def test_registries_and_round_trip():
    assert set(TABLE_PRESETS) == {"cornell_white", "wood", "random"}
    assert set(LIGHTING_PRESETS) == {"overhead", "soft", "random"}
    assert set(APPEARANCES) == {"plain", "default", "cornell", "wood_soft", "randomised"}
    for a in APPEARANCES.values():
        assert Appearance.from_dict(a.to_dict()) == a
    assert Appearance("random", "soft", 5).to_dict() == {"table": "random", "lighting": "soft", "seed": 5}
    assert get_appearance("randomised", seed=7) == Appearance("random", "random", 7)
    assert PLAIN.describe() == "cornell_white/soft" and Appearance("wood", "soft", 4).describe() == "wood/soft"
    assert Appearance("random", "soft", 3).describe() == "random/soft/seed 3"


# --------------------------------------------------------------------------------- which appearance is used
def test_the_plain_appearance_is_a_matte_light_untextured_table():
    assert PLAIN == APPEARANCES["plain"] == Appearance("cornell_white", "soft")
    table, _ = table_look(PLAIN)
    assert table.texture is None and table.reflectance == 0.0 and table.specular <= 0.05
    assert min(table.rgba[:3]) > 0.85  # light
    px = table_pixels(render(PLAIN))
    assert 150 < px.mean() < 245 and (px >= 255).mean() < 0.01  # bright under soft light, not clipped
    assert px.std(axis=0).max() < 3.0  # no grain, no highlight


#: The protocols every result table of the README comes from: the main, paper and CI protocols.
MAIN_PROTOCOLS = (
    "single", "multi", "clutter", "packed", "ci_single", "ci_clutter", "fagdnet_single", "fagdnet_multi",
    "fagdnet_clutter", "fagdnet_adversarial", "efficient_grasp_single", "efficient_grasp_multi",
    "efficient_grasp_clutter", "improved_gcnn_single", "lrcnn_single", "lrcnn_multi", "rs_convnet_vrep",
)


def test_every_main_protocol_states_the_plain_appearance():
    tomllib = pytest.importorskip("tomllib" if sys.version_info >= (3, 11) else "tomli")
    from grasp_sim.bench.protocols import PROTOCOLS_DIR, list_protocols, load_protocol

    assert set(MAIN_PROTOCOLS) <= set(list_protocols())
    for name in MAIN_PROTOCOLS:
        raw = tomllib.loads((PROTOCOLS_DIR / f"{name}.toml").read_text())
        # stated in the file (a reader sees it), not left to the dataclass default
        assert {"table", "lighting"} <= set(raw.get("appearance", {})), name
        assert load_protocol(name).appearance == PLAIN, name
        assert load_protocol(name).scene_config().appearance == PLAIN, name


def test_the_default_is_the_plain_table_and_the_dataset_generator_pins_its_own():
    """``Appearance()`` is the plain table; the dataset generator's ``wood_soft`` (sim_v1's, which the shipped
    networks were made with) is pinned by name, not by the default (its own default, ``varied``, draws looks per
    block: tests/test_data_generate.py)."""
    from grasp_sim.bench.protocols import parse_protocol
    from grasp_sim.data.generate import DATASET_APPEARANCE_NAME, GenerateConfig, _state
    from grasp_sim.world.scene import SceneConfig

    assert Appearance() == APPEARANCES["default"] == APPEARANCES["plain"] == Appearance("cornell_white", "soft", 0)
    assert SceneConfig().appearance == Appearance()
    assert APPEARANCES[DATASET_APPEARANCE_NAME] == Appearance("wood", "soft", 0)
    world = _state(GenerateConfig(scenes=1, appearance=DATASET_APPEARANCE_NAME))["world"]
    assert world.sm.config.appearance == Appearance("wood", "soft", 0)
    # a protocol file of one's own without [appearance] gets the plain table, and says so in its settings
    p = parse_protocol({"scene": "single", "objects": ["box"]})
    assert p.appearance == Appearance() and p.to_dict()["appearance"]["table"] == "cornell_white"
    # wood is one key away
    q = parse_protocol({"scene": "single", "objects": ["box"], "appearance": {"table": "wood", "lighting": "soft"}})
    assert q.appearance == APPEARANCES["wood_soft"]


def test_exported_scene_keeps_the_procedural_textures(tmp_path):
    spec = make_spec()
    apply_appearance(spec, Appearance("random", "soft", seed=2))
    original = spec.compile()
    copy = spec.copy()
    files = export_textures(copy, tmp_path)
    assert [f.name for f in files] == ["appearance_table_tex.png"]
    (tmp_path / "scene.xml").write_text(copy.to_xml())
    reloaded = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    np.testing.assert_array_equal(reloaded.tex_data, original.tex_data)
    assert len(spec.textures[0].data) > 0  # the original spec still holds its texture in memory
