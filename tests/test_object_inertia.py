"""PyBullet's object moments of inertia (PhysicsConfig.pybullet_object_inertia), tested by how fast a torque
spins an object: d(omega) = torque * dt / I about a principal axis."""

import numpy as np
import pytest

from grasp_bench.errors import ConfigError
from grasp_bench.scene.object_set import load_object_set
from grasp_bench.sim.config import PhysicsConfig
from grasp_bench.sim.pybullet_world import PyBulletWorld

TORQUE_NM = 1e-6


def _die():
    return next(o for o in load_object_set("delicate").objects if o.name == "die")


def _spin_rate(inertia: str) -> float:
    """Angular speed (rad/s) gained in one step under TORQUE_NM about world x, by the die floating in zero
    gravity far above the table (a cube: every axis through its centre is a principal one)."""
    die = _die()
    world = PyBulletWorld(PhysicsConfig(gravity_mps2=0.0, pybullet_object_inertia=inertia))
    try:
        T = np.eye(4)
        T[2, 3] = 1.0
        world.add_object(0, die, T)
        c, body = world.client, world.object_body(0)
        c.applyExternalTorque(body, -1, [TORQUE_NM, 0.0, 0.0], c.WORLD_FRAME)
        world.step()
        return float(np.linalg.norm(c.getBaseVelocity(body)[1]))
    finally:
        world.close()


def test_urdf_inertia_spins_a_die_as_a_solid_cube_of_its_mass_and_size():
    """A uniform cube of mass m and side a has I = m a^2 / 6 about any axis through its centre. With the
    URDF's moments a torque spins the die at that rate; PyBullet's bounding-box estimate is ~6x stiffer."""
    die = _die()
    side = float(np.mean(die.dimensions_m))
    rate_urdf, rate_box = _spin_rate("urdf"), _spin_rate("box")
    inertia_urdf = TORQUE_NM * PhysicsConfig().time_step_s / rate_urdf
    assert inertia_urdf == pytest.approx(die.mass_kg * side ** 2 / 6, rel=0.1)
    assert rate_urdf > 4 * rate_box  # the bounding-box estimate resists the same torque several times more


def test_an_unknown_inertia_source_is_refused_with_the_choices():
    with pytest.raises(ConfigError, match="pybullet_object_inertia must be one of box, urdf"):
        PhysicsConfig(pybullet_object_inertia="mesh")


@pytest.mark.parametrize("inertia, holds", [("box", True), ("urdf", False)])
def test_why_the_default_is_box_a_centred_arm_grasp_of_the_die_holds_only_with_it(delicate, inertia, holds):
    """Physically this grasp must lift: a 16 mm, 5 g cube squeezed at 20 N between parallel pads. With the
    URDF's moments (2e-7 kg m^2) PyBullet's arm shakes the die out of the fingers during the lift; with the
    bounding-box moments it holds, and SAPIEN holds it with the URDF's (docs/backends.md). So the box
    estimate is kept as PyBullet's default on purpose, as numerical regularisation, not as a fact about
    the die."""
    from grasp_bench.outcome import Outcome
    from grasp_bench.robot.description import load_fr3
    from grasp_bench.robot.executor import ExecutorConfig, GraspExecutor
    from grasp_bench.robot.kinematics import FR3Kinematics
    from grasp_bench.sim.pybullet_robot import PyBulletRobot
    from helpers import grasp_from_above, place_on_table

    kinematics = FR3Kinematics(load_fr3())
    world = PyBulletWorld(PhysicsConfig(pybullet_object_inertia=inertia))
    with world:
        place_on_table(world, delicate, ["die"], ((0.5, 0.0),))
        executor = GraspExecutor(world, PyBulletRobot(world, kinematics.description), ExecutorConfig(), kinematics)
        result = executor.execute(grasp_from_above(world, 0, depth=0.013), np.eye(4))
    assert (result.outcome is Outcome.SUCCESS) is holds, result
