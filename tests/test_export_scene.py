"""``export-scene``: the standalone MJCF starts from the settled scene (its ``qpos0``), and stepping it is calm."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from grasp_sim.cli import main
from grasp_sim.world.scene import SceneConfig, export_scene
from grasp_sim.world.world import Placement, World


def _free_bodies(m: mujoco.MjModel) -> np.ndarray:
    return np.array([m.jnt_bodyid[j] for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE])


def _step_from_reset(path, seconds: float = 1.0):
    """Load ``path``, step ``seconds`` from ``mj_resetData``; return (model, data, how far each free body moved)."""
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    mujoco.mj_forward(m, d)
    bodies = _free_bodies(m)
    start = d.xpos[bodies].copy()
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
        assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all(), f"NaN at t = {d.time:.3f} s"
    warnings = {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(d.warning) if w.number}
    assert not warnings, warnings
    return m, d, np.linalg.norm(d.xpos[bodies] - start, axis=1)


def test_exported_clutter_round_starts_settled_and_stays_put(tmp_path, capsys):
    out = tmp_path / "scene"
    assert main(["export-scene", "--protocol", "clutter", "--round", "0", "--out", str(out)]) == 0
    assert "mujoco.viewer --mjcf=" in capsys.readouterr().out
    m, d, moved = _step_from_reset(out / "scene.xml")
    assert moved.max() < 0.005  # metres, over 1 s: every object, on the table or parked
    key = m.key("scene")  # the same state as a keyframe
    np.testing.assert_allclose(key.qpos, m.qpos0, atol=1e-5)
    np.testing.assert_array_equal(key.ctrl, 0.0)


def test_export_keeps_the_kinematics_parking_and_held_controls(tmp_path):
    world = World(SceneConfig(objects=("banana", "mug", "soda_can")))
    world.reset([Placement(0, (0.45, 0.0, 0.002)), Placement(1, (0.55, 0.1, 0.002)), Placement(2, (0.5, -0.1, 0.03))])
    world.settle()
    world.remove_object(2)  # parked again: must stay parked (no gravity, no contacts) in the file
    path = export_scene(world.sm, world.data.qpos, tmp_path / "scene", ctrl=world.data.ctrl)
    m = mujoco.MjModel.from_xml_path(str(path))
    src = world.model
    assert (m.nbody, m.ngeom, m.nq, m.nu) == (src.nbody, src.ngeom, src.nq, src.nu)
    # MuJoCo writes 6 significant digits: the file's numbers are the scene's to about 1e-6 of their size.
    np.testing.assert_allclose(m.qpos0, world.data.qpos, atol=1e-5)

    # Same kinematics as the live model for any joint values (joint refs moved, bodies re-posed to match).
    rng = np.random.default_rng(0)
    d_src, d_exp = mujoco.MjData(src), mujoco.MjData(m)
    for _ in range(5):
        q = world.data.qpos.copy()
        q[world.sm.arm_qpos_adr] += rng.uniform(-1.0, 1.0, 6)
        q[world.sm.gripper_qpos_adr] = rng.uniform(0.0, 0.04)
        d_src.qpos[:], d_exp.qpos[:] = q, q
        mujoco.mj_kinematics(src, d_src)
        mujoco.mj_kinematics(m, d_exp)
        np.testing.assert_allclose(d_exp.xpos, d_src.xpos, atol=2e-5)  # metres
        np.testing.assert_allclose(d_exp.xmat, d_src.xmat, atol=2e-5)
        np.testing.assert_allclose(d_exp.site_xpos, d_src.site_xpos, atol=2e-5)

    # Parking copied from the live model.
    b = world.sm.object_bodies
    np.testing.assert_array_equal(m.body_gravcomp[b], [0.0, 0.0, 1.0])
    for i, on in enumerate((True, True, False)):
        g = world.sm.object_geoms[i]
        assert bool(m.geom_contype[g].any() or m.geom_conaffinity[g].any()) == on

    # Controls are offsets from the held ones: ctrl 0 in the file = the scene's ctrl in the live model.
    d_src.qpos[:] = d_exp.qpos[:] = world.data.qpos
    d_src.qvel[:] = d_exp.qvel[:] = 0.0
    d_src.ctrl[:], d_exp.ctrl[:] = world.data.ctrl, 0.0
    mujoco.mj_forward(src, d_src)
    mujoco.mj_forward(m, d_exp)
    kp = src.actuator_gainprm[:, 0]
    tol = 1e-5 * (1.0 + np.abs(kp * world.data.ctrl)) + kp * 1e-5  # the written bias and joint refs, 6 digits
    assert (np.abs(d_exp.actuator_force - d_src.actuator_force) <= tol).all()
    np.testing.assert_allclose(m.actuator_ctrlrange, src.actuator_ctrlrange - world.data.ctrl[:, None], atol=1e-4)

    _, _, moved = _step_from_reset(path)
    assert moved.max() < 0.005
