"""The oracle: grasps that hang the object below the contacts, objects outside the workspace, the bin's walls."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from grasp_sim.grasping.execution import ExecutionConfig, Executor
from grasp_sim.policies import make_policy
from grasp_sim.policies.base import Observation
from grasp_sim.policies.oracle import bin_wall_points
from grasp_sim.world.scene import ARM_LAYOUTS, SceneConfig
from grasp_sim.world.world import Placement, World, yaw_quat


@pytest.fixture(scope="module")
def world():
    w = World(SceneConfig(objects=("adv_c1", "box", "soda_can")))
    yield w
    w.close()


def _obs(world, workspace=True):
    ws = world.sm.layout.workspace
    return Observation(world.capture(), world=world, workspace=ws if workspace else None)


def test_bin_wall_points_cover_the_walls_as_built(world):
    """The wall points span the bin's walls in the compiled model: outer faces, inner faces, rim height."""
    b = world.sm.layout.bin
    pts = bin_wall_points(b)
    m, d = world.model, world.data
    walls = (("bin_wall_px", 0, 1), ("bin_wall_nx", 0, -1), ("bin_wall_py", 1, 1), ("bin_wall_ny", 1, -1))
    for name, axis, sign in walls:
        g = m.geom(name).id
        outer = d.geom_xpos[g][axis] + sign * m.geom_size[g][axis]
        inner = d.geom_xpos[g][axis] - sign * m.geom_size[g][axis]
        extreme = pts[:, axis].max() if sign > 0 else pts[:, axis].min()
        assert abs(extreme - outer) < 0.004, (name, extreme, outer)
        assert abs(d.geom_xpos[g][2] + m.geom_size[g][2] - pts[0, 2]) < 1e-9  # the rim
        # some points on the inner face, none inside the bin
        assert np.any(np.abs(pts[:, axis] - inner) < 0.004), name
    c = np.asarray(b.centre)
    inside = np.all(np.abs(pts[:, :2] - c) < np.asarray(b.half_size) - 1e-6, axis=1)
    assert not inside.any()


@pytest.mark.parametrize("yaw", [0.3, 1.4, 2.6])
def test_faceted_low_polytope_is_held_from_above_its_centre_of_mass(world, yaw):
    """adv_c1 (10 g, 22 mm tall, faceted): the narrowest strip has its contacts below the centre of mass and
    the object tips out of the jaws; the oracle's grasp lifts it and holds it."""
    ex = Executor(world, ExecutionConfig(hold_time=1.0))
    oracle = make_policy("oracle")
    world.reset([Placement(0, (0.5, 0.05, 0.002), yaw_quat(yaw))])
    world.settle()
    g = oracle.predict(_obs(world))[0]
    res = ex.execute(g)
    assert res.lifted, (yaw, res.reason, res.message)


def test_outside_the_workspace_after_those_inside_and_only_where_reachable(world):
    oracle = make_policy("oracle")
    ws = world.sm.layout.workspace
    # beyond the workspace (and its 3 cm margin) but within the arm's reach
    world.reset([Placement(1, (ws.x[1] + 0.08, 0.0, 0.002), yaw_quat(0.2))])
    world.settle()
    gs = oracle.predict(_obs(world))
    assert len(gs) == 1 and gs[0].target_id == 1
    # one inside too: it comes first
    world.reset(
        [Placement(1, (ws.x[1] + 0.08, 0.0, 0.002), yaw_quat(0.2)), Placement(2, (0.45, 0.1, 0.002), yaw_quat(0.0))]
    )
    world.settle()
    gs = oracle.predict(_obs(world))
    assert [g.target_id for g in gs] == [2, 1]
    # out of reach (0.9 m from the base, the UR5 reaches 0.85 m): no grasp with a workspace, one without
    world.reset([Placement(1, (0.9, 0.0, 0.002), yaw_quat(0.2))])
    world.settle()
    assert world.on_table(1)
    assert oracle.predict(_obs(world)) == []
    assert len(oracle.predict(_obs(world, workspace=False))) == 1


def test_fingers_stay_off_the_bin_walls(world):
    """A can just outside the bin's +x wall: the grasp goes down without touching the wall, and lifts it."""
    b = ARM_LAYOUTS["ur5"].bin
    oracle = make_policy("oracle")
    x = b.centre[0] + b.half_size[0] + 2 * b.wall_thickness + 0.045
    world.reset([Placement(2, (x, b.centre[1], 0.002), yaw_quat(0.0))])
    world.settle()
    gs = oracle.predict(_obs(world))
    assert gs, "the can is reachable and grasps closing along the wall are free"
    res = Executor(world).execute(gs[0])
    assert res.lifted, (res.reason, res.message)
