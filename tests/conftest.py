import pytest

from graspbench.dataset.generate import DatasetOptions, generate_dataset
from graspbench.sim.gripper import Gripper
from graspbench.sim.world import World

SMALL_IMAGE_PX = 64
ISOLATED = DatasetOptions(
    scenes="isolated",
    images=4,
    objects="primitives",
    seed=3,
    image_size=SMALL_IMAGE_PX,
    attempts=24,
    max_labels=12,
    shard_size=2,
)
"""A 4-image single-object dataset small enough to generate in a second."""


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """The ISOLATED dataset, generated once per test session (do not modify it)."""
    out = tmp_path_factory.mktemp("isolated")
    generate_dataset(ISOLATED, out, workers=1, progress=False)
    return out


@pytest.fixture
def world():
    w = World()
    yield w
    w.close()


@pytest.fixture
def gripper(world):
    return Gripper(world.p)
