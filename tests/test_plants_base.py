"""jvs.plants.base: the Plant protocol every plant implements, checked at run time."""

from __future__ import annotations

import jax.numpy as jnp
import pytest

from jvs.geometry import lie
from jvs.plants import arm, base
from jvs.plants.kinematic import KinematicPlant

F32 = jnp.float32
GOAL = lie.Pose(jnp.eye(3, dtype=F32), jnp.array([0.0, 0.0, -0.5], F32))


@pytest.mark.parametrize("make", [KinematicPlant, lambda: arm.make_kinematic_arm(GOAL)], ids=["kinematic", "arm"])
def test_the_plants_are_plants(make):
    plant = make()
    assert isinstance(plant, base.Plant)
    state = plant.init(GOAL)
    pose = plant.tool_pose(state)
    assert isinstance(pose, lie.Pose)
    assert jnp.allclose(pose.trans, GOAL.trans, atol=1e-4) and int(plant.fault(state)) == 0
    moved = plant.step(state, jnp.array([0.0, 0.0, 0.0, 0.1, 0.0, 0.0], F32), F32(0.04))
    # v along x for 0.04 s: 4 mm along the tool's x (the goal's x), to first order for the arm
    assert jnp.allclose(plant.tool_pose(moved).trans - pose.trans, jnp.array([0.004, 0.0, 0.0], F32), atol=5e-5)


class _NoFault:
    def init(self, tool_pose):
        return tool_pose

    def step(self, state, twist, dt):
        return state

    def tool_pose(self, state):
        return state


def test_an_object_missing_a_method_is_not_a_plant():
    assert not isinstance(_NoFault(), base.Plant)
    assert not isinstance(object(), base.Plant)

    class Full(_NoFault):
        def fault(self, state):
            return jnp.int32(0)

    assert isinstance(Full(), base.Plant)
