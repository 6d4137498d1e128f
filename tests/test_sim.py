import numpy as np
import pytest

from graspbench.grasp import WorldGrasp
from graspbench.sim.camera import Camera, CameraIntrinsics, DepthNoise
from graspbench.sim.execution import EPSILON_M, SUCCESS_LIFT_M, execute_grasp
from graspbench.sim.gripper import MAX_OPENING_M, PARK_POSITION_M, Gripper
from graspbench.sim.objects import (
    PRIMITIVES,
    ObjectLoadError,
    ObjectSpec,
    find_object,
    load_object,
)
from graspbench.sim.scenes import build_scene
from graspbench.sim.world import World

BOX = find_object(PRIMITIVES, "box_small")  # 0.05 x 0.03 x 0.04 m


def place_box(world, spec=BOX, xy=(0.0, 0.0)):
    body = load_object(world.p, spec, (xy[0], xy[1], spec.size[2] / 2 + 0.001))
    world.add_object(body, spec.name)
    assert world.settle().at_rest
    return body


def test_world_settings_and_close_twice():
    world = World()
    assert world.p.getPhysicsEngineParameters()["fixedTimeStep"] == pytest.approx(1 / 240)
    world.close()
    world.close()
    with pytest.raises(RuntimeError, match="closed"):
        world.step()


def test_settle_stops_when_at_rest_and_respects_budget(world):
    place_box(world)
    result = world.settle(max_steps=600)
    assert result.at_rest and result.steps < 600
    body = load_object(world.p, BOX, (0.05, 0.05, 0.3))
    world.add_object(body, "falling")
    result = world.settle(max_steps=5)
    assert result.steps == 5 and not result.at_rest


def test_objects_leaving_the_workspace_are_removed_and_recorded(world):
    place_box(world)
    body = load_object(world.p, BOX, (0.0, 0.0, 0.1))
    world.add_object(body, "pushed")
    world.p.resetBaseVelocity(body, (3.0, 0.0, 0.0))
    result = world.settle()
    assert [r.name for r in result.removed] == ["pushed"]
    assert result.removed[0].reason in ("left_workspace", "fell_off_table")
    assert world.removed == result.removed and body not in world.objects


def test_prune_detects_a_blowup(world):
    body = place_box(world)
    world.p.resetBaseVelocity(body, (0.0, 0.0, 1e4))
    removed, blowup = world.prune()
    assert blowup and removed[0].reason == "blowup"


def test_depth_render_is_metric(world):
    place_box(world)
    camera = Camera(CameraIntrinsics.for_view(128))
    image = camera.render(world.p)
    assert image.depth.dtype == np.float32 and image.depth.shape == (128, 128)
    k = camera.intrinsics
    centre = image.depth[int(k.cy), int(k.cx)]
    assert centre == pytest.approx(0.5 - BOX.size[2], abs=1e-3)
    assert image.depth[2, 2] == pytest.approx(0.5, abs=1e-3)  # the table top
    # The box's footprint in the image matches the projection of its extents.
    mask = image.depth < 0.5 - BOX.size[2] / 2
    cols = np.flatnonzero(mask.any(axis=0))
    expected_px = BOX.size[0] * k.fx / (0.5 - BOX.size[2])
    assert abs(len(cols) - expected_px) <= 2


def test_render_at_the_papers_size(world):
    place_box(world)
    image = Camera(CameraIntrinsics.for_view(300)).render(world.p)
    assert image.depth.shape == (300, 300)
    assert image.depth.min() == pytest.approx(0.5 - BOX.size[2], abs=1e-3)


def test_depth_noise_is_seeded_and_inpainted():
    depth = np.full((64, 64), 0.5, dtype=np.float32)
    noise = DepthNoise(sigma_m=0.002, dropout=0.05)
    a = noise.apply(depth, np.random.default_rng(3))
    b = noise.apply(depth, np.random.default_rng(3))
    assert np.array_equal(a, b) and a.dtype == np.float32
    assert a.min() > 0.4  # dropped pixels were filled, none reads 0
    assert 0.001 < float(np.std(a - depth)) < 0.004
    holes = DepthNoise(sigma_m=0.0, dropout=0.05, inpaint=False).apply(
        depth, np.random.default_rng(3)
    )
    assert (holes == 0).mean() == pytest.approx(0.05, abs=0.02)


def grasp_box(world, gripper, yaw, opening, xy=(0.0, 0.0)):
    body = place_box(world)
    top = world.p.getAABB(body)[1][2]
    grasp = WorldGrasp(position=np.array([xy[0], xy[1], top]), yaw=yaw, opening=opening)
    return body, execute_grasp(world, gripper, grasp, target_body=body)


def test_grasp_across_the_short_side_succeeds(world, gripper):
    body, attempt = grasp_box(world, gripper, yaw=np.pi / 2, opening=0.06)
    assert attempt.success and attempt.object == "box_small" and attempt.target == "box_small"
    assert not attempt.collision
    assert attempt.lift_height >= SUCCESS_LIFT_M
    assert attempt.final_opening == pytest.approx(BOX.size[1], abs=0.003)
    assert body not in world.objects and world.removed[-1].reason == "grasped"
    assert np.allclose(gripper.tcp_position(), PARK_POSITION_M, atol=0.01)


def test_grasp_narrower_than_the_object_fails(world, gripper):
    body, attempt = grasp_box(world, gripper, yaw=np.pi / 2, opening=0.02)
    assert not attempt.success and attempt.contact_stop
    assert body in world.objects


def test_grasp_across_the_long_side_too_wide_for_fingers_fails(world, gripper):
    long_box = ObjectSpec("too_wide", "box", (0.10, 0.10, 0.03))
    body = place_box(world, long_box)
    top = world.p.getAABB(body)[1][2]
    attempt = execute_grasp(
        world, gripper, WorldGrasp(np.array([0.0, 0.0, top]), 0.0, 0.2), target_body=body
    )
    assert attempt.opening == MAX_OPENING_M and not attempt.success


def test_grasp_on_empty_table_fails_and_reports_table_collision(world, gripper):
    place_box(world)
    attempt = execute_grasp(world, gripper, WorldGrasp(np.array([0.1, 0.1, 0.0]), 0.0, 0.06))
    assert not attempt.success and attempt.object is None
    assert attempt.collision and attempt.collided_with == ("table",)


def test_descent_goes_epsilon_below_the_grasp_point(world, gripper):
    # A grasp point 3 cm above an empty table: the fingertips close 1 cm below it, in the air.
    grasp = WorldGrasp(np.array([0.05, 0.05, 0.03]), 0.0, 0.05)
    attempt = execute_grasp(world, gripper, grasp)
    assert not attempt.contact_stop and not attempt.collision
    assert attempt.close_z == pytest.approx(0.03 - EPSILON_M, abs=0.002)
    # On the table the descent stops on the table top instead.
    attempt = execute_grasp(world, gripper, WorldGrasp(np.array([0.05, 0.05, 0.0]), 0.0, 0.05))
    assert attempt.contact_stop and attempt.close_z == pytest.approx(0.0, abs=0.003)


def test_same_scene_and_grasp_replay_identically():
    def run():
        world = World()
        gripper = Gripper(world.p)
        build_scene(world, PRIMITIVES, "pile", 4, np.random.default_rng(11))
        poses = {k: (tuple(v[0]), tuple(v[1])) for k, v in world.object_poses().items()}
        attempt = execute_grasp(world, gripper, WorldGrasp(np.array([0.0, 0.0, 0.03]), 0.4, 0.07))
        after = {k: (tuple(v[0]), tuple(v[1])) for k, v in world.object_poses().items()}
        world.close()
        return poses, attempt, after

    assert run() == run()


@pytest.mark.parametrize("kind,count", [("isolated", 1), ("pile", 3), ("packed", 3)])
def test_scenes_hold_objects_at_rest_in_the_workspace(world, kind, count):
    placed = build_scene(world, PRIMITIVES, kind, count, np.random.default_rng(5))
    assert 1 <= len(placed) <= count
    if kind == "pile":  # every dropped object is either in the scene or recorded as removed
        assert len(placed) + len(world.removed) == count
    for obj in placed:
        assert world.in_workspace(obj.position)
        body = next(b for b, o in world.objects.items() if o.index == obj.index)
        assert world.p.getContactPoints(bodyA=body)  # resting on the table or on an object
    assert world.objects_at_rest()


def test_unloadable_objects_name_the_file(world, tmp_path):
    missing = ObjectSpec("ghost", "mesh", mass=0.1, path=str(tmp_path / "ghost.obj"))
    with pytest.raises(ObjectLoadError, match="ghost.obj"):
        load_object(world.p, missing, (0, 0, 0.1))
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ObjectLoadError, match="broken.urdf"):
        load_object(world.p, ObjectSpec("broken", "urdf", path=str(broken)), (0, 0, 0.1))


@pytest.mark.parametrize("size", [(64, 64), (128, 128), (96, 64), (300, 300), (50, 81)])
def test_rendered_edges_match_projection(world, size):
    """Off-centre box tops: the covered pixel centres lie exactly inside the projected edges."""
    spec = ObjectSpec("box", "box", (0.05, 0.03, 0.04))
    camera = Camera(CameraIntrinsics.for_view(*size))
    for x, y in [(0.08, 0.05), (-0.06, 0.09), (0.02, -0.1)]:
        world.reset()
        body = load_object(world.p, spec, (x, y, 0.0201))
        world.add_object(body, "box")
        world.settle()
        top = world.p.getAABB(body)[1][2]
        mask = camera.render(world.p).depth < camera.position[2] - top + 0.0015
        cols, rows = np.flatnonzero(mask.any(axis=0)), np.flatnonzero(mask.any(axis=1))
        u, v, _ = camera.project(
            np.array([[x - 0.025, y - 0.015, top], [x + 0.025, y + 0.015, top]])
        )
        offsets = [cols[0] - u.min(), u.max() - cols[-1], rows[0] - v.min(), v.max() - rows[-1]]
        assert all(-0.15 < o < 1.15 for o in offsets), offsets


def test_fingers_landing_on_a_lying_rod_stop_the_descent(world, gripper):
    rod = find_object(PRIMITIVES, "rod")
    orientation = world.p.getQuaternionFromEuler((np.pi / 2, 0.0, 0.3))
    body = load_object(world.p, rod, (0.0, 0.0, rod.size[0] + 0.001), orientation)
    world.add_object(body, "rod")
    world.settle()
    z_before = world.p.getBasePositionAndOrientation(body)[0][2]
    top = world.p.getAABB(body)[1][2]
    # The rod's axis lies at yaw 0.3 - pi/2. Closing along it with a 5 cm opening puts
    # both fingers on the 12 cm rod.
    along = 0.3 - np.pi / 2
    attempt = execute_grasp(
        world, gripper, WorldGrasp(np.array([0.0, 0.0, top]), along, 0.05), target_body=body
    )
    assert attempt.contact_stop and not attempt.success
    assert attempt.close_z > z_before  # stopped on top, not pushed through it
    assert world.p.getBasePositionAndOrientation(body)[0][2] > z_before - 0.002


def test_pile_objects_never_start_inside_the_box_walls(world):
    from graspbench.sim import scenes

    calls = []
    original = scenes._place_above

    def spy(*args, **kwargs):
        body = original(*args, **kwargs)
        calls.append(body)
        return body

    scenes._place_above = spy
    try:
        build_scene(world, PRIMITIVES, "pile", 8, np.random.default_rng(2))
    finally:
        scenes._place_above = original
    assert len(calls) == 8
    assert len(world.objects) + len(world.removed) == 8
    assert not world.removed


def test_gripper_constants_match_its_urdf(world, gripper):
    from graspbench.sim.gripper import FINGER_LENGTH_M, FINGER_THICKNESS_M, FINGER_WIDTH_M

    p = world.p
    limits = [p.getJointInfo(gripper.body_id, j)[9] for j in gripper.finger_joints]
    assert sum(limits) == pytest.approx(MAX_OPENING_M)
    for link in gripper.finger_joints:
        (low, high) = p.getAABB(gripper.body_id, link)
        size = np.subtract(high, low)  # AABBs carry a few-millimetre collision margin
        assert size == pytest.approx(
            [FINGER_THICKNESS_M, FINGER_WIDTH_M, FINGER_LENGTH_M], abs=0.003
        )
