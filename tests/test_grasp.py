import math

import numpy as np
import pytest

from graspbench.grasp import (
    Grasp,
    WorldGrasp,
    angle_difference,
    grasp_iou,
    grasp_to_world,
    grasps_match,
    world_to_grasp,
    wrap_angle,
)
from graspbench.sim.camera import Camera, CameraIntrinsics


def test_grasp_validates_ranges():
    with pytest.raises(ValueError, match="width"):
        Grasp(10, 10, 0.0, 151.0)
    with pytest.raises(ValueError, match="angle"):
        Grasp(10, 10, 2.0, 10.0)
    with pytest.raises(ValueError, match="non-finite"):
        Grasp(float("nan"), 10, 0.0, 10.0)


def test_wrap_and_angle_difference():
    assert wrap_angle(math.pi / 2 + 0.1) == pytest.approx(-math.pi / 2 + 0.1)
    assert angle_difference(math.radians(85), math.radians(-85)) == pytest.approx(math.radians(10))
    assert angle_difference(0.3, 0.3 + math.pi) == pytest.approx(0.0, abs=1e-12)


def test_iou_identity_rotation_and_shift():
    g = Grasp(50, 50, 0.3, 40)
    assert grasp_iou(g, g) == pytest.approx(1.0, abs=1e-6)
    # The same rectangle turned by pi is the same grasp.
    assert grasp_iou(Grasp(50, 50, math.pi / 2 - 1e-9, 40), Grasp(50, 50, -math.pi / 2, 40)) == (
        pytest.approx(1.0, abs=1e-4)
    )
    # Shifted by half its length along its axis: overlap 1/2 of each, IoU = 1/3.
    shifted = Grasp(70, 50, 0.0, 40)
    assert grasp_iou(Grasp(50, 50, 0.0, 40), shifted) == pytest.approx(1 / 3, abs=1e-4)
    assert grasp_iou(Grasp(10, 10, 0.0, 10), Grasp(90, 90, 0.0, 10)) == 0.0


def test_iou_matches_rectangle_corners():
    g = Grasp(40, 60, 0.7, 30)
    corners = g.rectangle()
    sides = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)
    assert sorted(sides.round(6)) == sorted([15.0, 15.0, 30.0, 30.0])
    # Rotating the grasp by 90 degrees about its centre gives a cross whose IoU is
    # (15 x 15) / (2 x 450 - 225).
    crossed = Grasp(40, 60, 0.7 - math.pi / 2, 30)
    assert grasp_iou(g, crossed) == pytest.approx(225 / 675, abs=1e-4)


def test_paper_match_rule():
    label = Grasp(50, 50, 0.0, 40)
    assert grasps_match(Grasp(52, 50, math.radians(25), 40), label)
    assert not grasps_match(Grasp(50, 50, math.radians(35), 40), label)
    assert not grasps_match(Grasp(90, 50, 0.0, 40), label)


@pytest.mark.parametrize("size", [64, 128, 300])
def test_projection_round_trip_within_a_millimetre(size):
    camera = Camera(CameraIntrinsics.for_view(size))
    rng = np.random.default_rng(0)
    points = np.column_stack(
        [rng.uniform(-0.15, 0.15, 200), rng.uniform(-0.15, 0.15, 200), rng.uniform(0, 0.2, 200)]
    )
    u, v, depth = camera.project(points)
    back = camera.deproject(u, v, depth)
    assert np.abs(back - points).max() < 1e-3
    # And pixels -> world -> pixels.
    uu, vv = rng.uniform(0, size - 1, 50), rng.uniform(0, size - 1, 50)
    u2, v2, _ = camera.project(camera.deproject(uu, vv, 0.45))
    assert np.abs(u2 - uu).max() < 1e-9 and np.abs(v2 - vv).max() < 1e-9


def test_image_axes_follow_the_world():
    camera = Camera(CameraIntrinsics.for_view(128))
    u, v, _ = camera.project(np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]))
    k = camera.intrinsics
    assert u[0] > k.cx and v[0] == pytest.approx(k.cy)
    assert v[1] < k.cy and u[1] == pytest.approx(k.cx)


def test_world_grasp_round_trip():
    camera = Camera(CameraIntrinsics.for_view(128))
    world = WorldGrasp(position=np.array([0.03, -0.02, 0.04]), yaw=0.6, opening=0.05)
    image = world_to_grasp(world, camera)
    # 0.05 m at 0.46 m depth with fx = 200 px is about 21.7 px.
    assert image.width == pytest.approx(0.05 * camera.intrinsics.fx / 0.46, rel=1e-6)
    assert image.angle == pytest.approx(0.6)
    back = grasp_to_world(image, camera, depth_m=0.46)
    assert np.allclose(back.position, world.position, atol=1e-9)
    assert back.yaw == pytest.approx(0.6) and back.opening == pytest.approx(0.05)
