import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import graspbench
from graspbench.envs import PlanarGraspEnv
from graspbench.grasp import WorldGrasp, world_to_grasp

SIZE = 64
# check_env recommends a [-1, 1] action Box; graspbench's actions are the paper's pixel and
# radian grasps by design, so that single recommendation is the one warning tolerated.
NORMALISED_BOX_ADVICE = "symmetric and normalized space"


def make(**kwargs):
    kwargs.setdefault("image_size", SIZE)
    kwargs.setdefault("objects", "primitives")
    return gym.make(graspbench.ENV_ID, **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"render_mode": "rgb_array", "observation_keys": ("depth", "rgb", "segmentation")},
        {"scene": "packed", "num_objects": 2, "noise": True},
    ],
)
def test_check_env_passes_without_warnings(kwargs):
    env = make(**kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    messages = [str(w.message) for w in caught if NORMALISED_BOX_ADVICE not in str(w.message)]
    assert messages == []


def test_spaces_and_info():
    env = make()
    obs, info = env.reset(seed=0)
    assert set(obs) == {"depth"} and obs["depth"].shape == (SIZE, SIZE)
    assert obs["depth"].dtype == np.float32
    assert env.action_space.shape == (4,)
    assert env.action_space.high[2] == pytest.approx(math.pi / 2)
    assert info["intrinsics"]["width"] == SIZE and info["intrinsics"]["fx"] > 0
    assert len(info["objects"]) == 1
    env.close()


def rollout(seed, actions, **kwargs):
    env = make(**kwargs)
    obs, info = env.reset(seed=seed)
    out = [(obs["depth"].copy(), info)]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs["depth"].copy(), (reward, terminated, truncated, info)))
        if terminated or truncated:
            break
    env.close()
    return out


def assert_same(a, b):
    assert len(a) == len(b)
    for (depth_a, rest_a), (depth_b, rest_b) in zip(a, b, strict=True):
        assert np.array_equal(depth_a, depth_b)
        assert repr(rest_a) == repr(rest_b)


@pytest.mark.parametrize("scene,n", [("isolated", 1), ("pile", 3)])
def test_same_seed_same_depth_and_same_outcomes(scene, n):
    actions = (
        np.random.default_rng(1)
        .uniform([20, 20, -1.5, 10], [44, 44, 1.5, 40], size=(3, 4))
        .astype(np.float32)
    )
    first = rollout(7, actions, scene=scene, num_objects=n, noise=True)
    second = rollout(7, actions, scene=scene, num_objects=n, noise=True)
    assert_same(first, second)
    other = rollout(8, actions[:0], scene=scene, num_objects=n, noise=True)
    assert not np.array_equal(first[0][0], other[0][0])


def test_seeded_reset_is_independent_of_history():
    action = np.array([30, 34, 0.4, 25], dtype=np.float32)
    env = make(scene="pile", num_objects=2)
    env.reset(seed=3)
    env.step(env.action_space.sample())
    env.reset(seed=99)
    after_history = [env.reset(seed=3), env.step(action)]
    env.close()
    fresh = make(scene="pile", num_objects=2)
    from_fresh = [fresh.reset(seed=3), fresh.step(action)]
    fresh.close()
    for (obs_a, *rest_a), (obs_b, *rest_b) in zip(after_history, from_fresh, strict=True):
        assert np.array_equal(obs_a["depth"], obs_b["depth"])
        assert repr(rest_a) == repr(rest_b)


def cube_grasp(env, info, opening):
    """An image-space grasp across the cube's faces, from its pose and the camera."""
    obj = info["objects"][0]
    rotation = np.asarray(
        env.unwrapped.world.p.getMatrixFromQuaternion(obj["orientation"])
    ).reshape(3, 3)
    horizontal = rotation[:, np.argmin(np.abs(rotation[2]))]
    top = np.array(obj["position"]) + [0, 0, 0.0225]
    world = WorldGrasp(top, math.atan2(horizontal[1], horizontal[0]), opening)
    grasp = world_to_grasp(world, env.unwrapped.camera)
    return np.array([grasp.u, grasp.v, grasp.angle, grasp.width], dtype=np.float32)


def test_scripted_top_down_grasp_of_a_cube_succeeds_and_ends_the_episode():
    env = make(render_mode="rgb_array")
    obs, info = env.reset(seed=4, options={"object": "cube"})
    obs, reward, terminated, truncated, info = env.step(cube_grasp(env, info, 0.07))
    assert reward == 1.0 and info["success"] and info["object"] == "cube"
    assert terminated and not truncated and not info["collision"]
    assert info["removed"][0]["reason"] == "grasped"
    assert obs["depth"].min() > 0.49  # the table is empty now
    frame = env.render()
    assert frame.shape == (SIZE, SIZE, 3) and frame.dtype == np.uint8
    assert (frame[..., 1] > 150).any()  # the green rectangle of a success
    env.close()


def test_narrow_grasp_fails_and_failure_limit_truncates():
    env = make(max_consecutive_failures=2)
    _, info = env.reset(seed=4, options={"object": "cube"})
    action = cube_grasp(env, info, 0.03)
    _, reward, terminated, truncated, info = env.step(action)
    assert reward == 0.0 and not terminated and not truncated
    assert info["target"] == "cube" and info["consecutive_failures"] == 1
    _, reward, terminated, truncated, _ = env.step(action)
    assert reward == 0.0 and truncated and not terminated
    env.close()


def test_grasp_on_empty_table_fails():
    env = make()
    env.reset(seed=4, options={"object": "cube"})
    _, reward, _, _, info = env.step(np.array([2, 2, 0.0, 20], dtype=np.float32))
    assert reward == 0.0 and info["target"] is None and info["collided_with"] == ("table",)
    env.close()


def test_segmentation_indexes_scene_objects():
    env = make(scene="packed", num_objects=3, observation_keys=("depth", "segmentation"))
    obs, info = env.reset(seed=2)
    labels = set(np.unique(obs["segmentation"]).tolist())
    assert labels == {0} | set(range(1, len(info["objects"]) + 1))
    assert (obs["depth"][obs["segmentation"] > 0] < 0.5).all()
    env.close()


def test_close_twice_and_two_envs_coexist():
    a, b = make(), make()
    obs_a, _ = a.reset(seed=5)
    obs_b, _ = b.reset(seed=5)
    action = np.array([32, 32, 0.5, 30], dtype=np.float32)
    result_a = a.step(action)
    result_b = b.step(action)
    assert np.array_equal(obs_a["depth"], obs_b["depth"])
    assert repr(result_a[1:]) == repr(result_b[1:])
    a.close()
    a.close()
    b.step(action)  # the other client is unaffected
    b.close()
    with pytest.raises(RuntimeError, match="closed"):
        a.unwrapped.reset(seed=1)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"scene": "heap"}, "valid scenes are isolated, pile, packed"),
        ({"objects": "nope"}, "unknown object set 'nope'"),
        ({"num_objects": 0}, "num_objects"),
        ({"observation_keys": ("depth", "normals")}, "observation_keys"),
    ],
)
def test_bad_options_are_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlanarGraspEnv(**kwargs)


def test_bad_action_is_a_clear_error():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="4 finite numbers"):
        env.step([1.0, np.nan, 0.0, 3.0])
    env.close()


def test_no_depth_reading_fails_without_executing():
    from graspbench.sim.camera import DepthNoise

    env = make(noise=DepthNoise(sigma_m=0.0, dropout=0.2, inpaint=False))
    obs, _ = env.reset(seed=0)
    row, col = np.argwhere(obs["depth"] == 0)[0]
    _, reward, _, _, info = env.step(np.array([col, row, 0.0, 20], dtype=np.float32))
    assert reward == 0.0 and info["no_depth"] and info["steps"] == 0
    env.close()


def test_non_square_images_see_the_whole_workspace():
    env = make(image_size=(48, 80))
    obs, info = env.reset(seed=0)
    assert obs["depth"].shape == (48, 80)
    camera = env.unwrapped.camera
    u, v, _ = camera.project(np.array([[0.15, 0.15, 0.0], [-0.15, -0.15, 0.0]]))
    assert (0 <= u).all() and (u <= 79).all() and (0 <= v).all() and (v <= 47).all()
    env.close()


def test_default_camera_is_128_px_and_300_px_works():
    env = gym.make(graspbench.ENV_ID)
    assert env.observation_space["depth"].shape == (128, 128)
    env.close()
    env = make(image_size=300)
    obs, _ = env.reset(seed=0)
    assert obs["depth"].shape == (300, 300)
    env.close()


EPISODE_DIGEST = """
import hashlib, gymnasium as gym, numpy as np, graspbench
env = gym.make(graspbench.ENV_ID, image_size=64, scene="pile", num_objects=3, noise=True)
obs, info = env.reset(seed=21)
digest = hashlib.sha256(obs["depth"].tobytes() + repr(info).encode())
for action in np.random.default_rng(0).uniform([16, 16, -1.5, 10], [48, 48, 1.5, 40], (3, 4)):
    obs, *rest = env.step(action.astype(np.float32))
    digest.update(obs["depth"].tobytes() + repr(rest).encode())
print(digest.hexdigest())
"""


def test_episodes_replay_identically_across_processes():
    import subprocess
    import sys

    digests = {
        subprocess.run(
            [sys.executable, "-c", EPISODE_DIGEST], capture_output=True, text=True, check=True
        ).stdout.strip()
        for _ in range(2)
    }
    assert len(digests) == 1 and len(digests.pop()) == 64
