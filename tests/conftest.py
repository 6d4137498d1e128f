import pytest

from graspbench.sim.gripper import Gripper
from graspbench.sim.world import World

SMALL_IMAGE_PX = 64


@pytest.fixture
def world():
    w = World()
    yield w
    w.close()


@pytest.fixture
def gripper(world):
    return Gripper(world.p)
