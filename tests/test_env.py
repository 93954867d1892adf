import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

from rlnav.agents import PRIVILEGED_KEY, RouteFollower
from rlnav.sim.env import InvalidActionError, NavEnv
from rlnav.sim.primitives import Primitive
from rlnav.world import ConfigError

from .conftest import ENV_IDS

OBS_MODES = ["rgb", ["depth"], ["normal"], ["rgb", "depth", "normal"]]
SMALL = {"size": (24, 32)}


@pytest.mark.parametrize("obs_keys", OBS_MODES, ids=str)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_and_sb3_env_checkers(env_id, obs_keys) -> None:
    env = gym.make(env_id, obs_keys=obs_keys, **SMALL)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(gym.make(env_id, obs_keys=obs_keys, **SMALL).unwrapped, warn=False)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_200_step_rollout(env_id) -> None:
    def rollout() -> tuple[list, list]:
        env = gym.make(env_id, obs_keys=["rgb", "depth"], moving_obstacles=1, **SMALL)
        rng = np.random.default_rng(42)
        obs, _ = env.reset(seed=123)
        frames, rewards = [obs], []
        for _ in range(200):
            obs, r, term, trunc, _ = env.step(int(rng.integers(5)))
            frames.append(obs)
            rewards.append(r)
            if term or trunc:
                obs, _ = env.reset()
                frames.append(obs)
        return frames, rewards

    (fa, ra), (fb, rb) = rollout(), rollout()
    assert ra == rb
    assert len(fa) == len(fb)
    for a, b in zip(fa, fb, strict=True):
        np.testing.assert_array_equal(a["rgb"], b["rgb"])
        np.testing.assert_array_equal(a["depth"], b["depth"])


def test_different_seeds_different_worlds() -> None:
    env = NavEnv("office", **SMALL)
    seeds = {env.reset(seed=s)[1]["world_seed"] for s in range(5)}
    assert len(seeds) == 5


def test_async_vector_env() -> None:
    # "module:id" makes each worker import rlnav (Gymnasium has no plugin auto-loading)
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("rlnav:rlnav/Clutter-v0", **SMALL) for _ in range(2)],
        context="forkserver",
    )
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 24, 32, 3)
    for _ in range(5):
        obs, reward, *_ = envs.step(np.array([2, 1]))
    assert reward.shape == (2,)
    envs.close()


def test_sb3_subproc_vec_env() -> None:
    # "module:id" makes each worker import rlnav (Gymnasium has no plugin auto-loading)
    venv = make_vec_env(
        "rlnav:rlnav/Corridor-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv, env_kwargs=SMALL
    )
    obs = venv.reset()
    assert obs.shape == (2, 24, 32, 3)
    for _ in range(5):
        obs, _, _, infos = venv.step(np.array([2, 3]))
    assert len(infos) == 2 and "reward_terms" in infos[0]
    venv.close()


def test_driving_into_a_wall_collides_and_terminates() -> None:
    env = NavEnv("corridor", **SMALL)
    env.reset(seed=0, options={"world_seed": 0})
    route = env.world.route
    s = route.length / 2
    heading = route.heading_at(s) + np.pi / 2  # face the left wall, mid-route
    env._sim.reset(np.array([*route.point_at(s), heading]))
    env._s = s
    for _ in range(10):
        _, reward, term, _, info = env.step(Primitive.STRAIGHT)
        if term:
            break
    assert term and info["collided"] and not info["success"]
    assert info["reward_terms"]["collision"] == -10.0
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert info["clearance"] < 0.01


def test_reaching_the_end_is_success() -> None:
    env = NavEnv("corridor", **SMALL)
    env.reset(seed=0, options={"world_seed": 0})
    route = env.world.route
    follower = RouteFollower()
    for _ in range(200):  # the privileged follower knows the route
        action = follower.act(None, {PRIVILEGED_KEY: env.privileged_view()})
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert info["success"] and not info["collided"], info
    assert info["route_progress"] >= 1 - 0.4 / route.length - 1e-9


def test_info_carries_pose_progress_clearance_and_true_images() -> None:
    env = NavEnv("clutter", info_images=["depth", "normal"], **SMALL)
    _, info = env.reset(seed=3)
    for key in ("pose", "s", "route_progress", "clearance", "world_seed", "reward_terms"):
        assert key in info
    assert info["depth"].shape == (24, 32) and info["normal"].shape == (24, 32, 3)
    _, reward, *_, info = env.step(2)
    assert set(info["reward_terms"]) == {"progress", "collision", "time"}
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert 0.3 < info["reward_terms"]["progress"] <= 0.5 + 1e-6


def test_render_rgb_array_top_down() -> None:
    env = gym.make("rlnav/Office-v0", render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    env.step(2)
    img = env.render()
    assert img.dtype == np.uint8 and img.shape == (240, 320, 3)
    assert (img == np.array([220, 40, 40], np.uint8)).all(-1).any()  # chosen primitive in red


@pytest.mark.parametrize("family", ["corridor", "office", "clutter", "mixed"])
def test_render_size_is_fixed_across_worlds(family) -> None:
    """Video recorders (gymnasium's RecordVideo, rl-zoo3) need one frame size per env."""
    env = NavEnv(family, render_mode="rgb_array", render_size=(120, 200), **SMALL)
    shapes = set()
    for seed in range(4):
        env.reset(seed=seed)
        shapes.add(env.render().shape)
    assert shapes == {(120, 200, 3)}


def test_camera_view_is_the_robots_rgb_scaled() -> None:
    env = NavEnv("office", render_mode="rgb_array", render_view="camera", render_size=(48, 64),
                 **SMALL)
    env.reset(seed=0)
    img = env.render()
    rgb = env.frame.rgb  # 24 x 32: exactly 2x in each direction, nearest neighbour
    np.testing.assert_array_equal(img[::2, ::2], rgb)
    both = env.view("both")
    assert both.shape == (48, 64, 3)


@pytest.mark.parametrize("action", [7, -1, 2.5, "left", [1, 2]])
def test_invalid_action_is_a_clear_error(action) -> None:
    env = NavEnv("corridor", **SMALL)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=r"invalid action.*Discrete\(5\)"):
        env.step(action)


def test_numpy_integer_actions_are_accepted() -> None:
    env = NavEnv("corridor", **SMALL)
    env.reset(seed=0)
    env.step(np.int64(1))
    env.step(np.array(3))
    env.step(np.array([2]))


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"family": "kitchen"}, "unknown world family 'kitchen'.*known: building, clutter"),
        ({"split": "dev"}, "key 'split' = 'dev' is not valid; expected one of train, val, test"),
        ({"obs_keys": ["rgb", "semantic"]}, "semantic"),
        ({"textures": "shiny"}, "random, textureless"),
        ({"commit_length": 5.0}, "commit_length"),
        ({"prefetch_worlds": -1}, r"'prefetch_worlds' = -1 is out of range; expected int in \[0"),
        ({"prefetch_worlds": 1.5}, "'prefetch_worlds' = 1.5 is not valid; expected int"),
        ({"size": [16, 5000]}, r"key 'size' holds 5000; expected a list of 2 int in \[8, 1024\]"),
        ({"num_worlds": 100_001, "split": "val"}, r"'num_worlds' = 100001 .*\[1, 100000\]"),
        ({"primitives": 4}, "'primitives' = 4 is not valid; expected an odd number"),
    ],
)
def test_bad_env_kwargs(kwargs, pattern) -> None:
    with pytest.raises(ConfigError, match=pattern):
        NavEnv(**kwargs)


def test_world_seed_outside_split() -> None:
    env = NavEnv("corridor", split="test", **SMALL)
    with pytest.raises(ConfigError, match="outside the test split"):
        env.reset(options={"world_seed": 5})


def test_other_primitive_set_sizes() -> None:
    env = NavEnv("clutter", primitives=7, **SMALL)
    assert env.action_space.n == 7
    env.reset(seed=0)
    env.step(6)


def test_moving_obstacles_move_in_the_image() -> None:
    env = NavEnv("corridor", moving_obstacles=3, obs_keys=["depth"], **SMALL)
    env.reset(seed=0, options={"world_seed": 2})
    scene, pose = env._scene, env._sim.pose
    a = env.camera.render(scene, pose).depth.copy()
    scene.set_time(1.7)
    b = env.camera.render(scene, pose).depth.copy()
    assert len(env.world.moving) == 3
    assert not np.array_equal(a, b)


def test_gymnasium_record_video_works_across_worlds(tmp_path) -> None:
    """RecordVideo (moviepy, the `video` extra) needs one frame size for every episode."""
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        gym.make("rlnav/Clutter-v0", render_mode="rgb_array", render_view="both", **SMALL),
        str(tmp_path), episode_trigger=lambda e: True,
    )
    for seed in range(2):  # two worlds of different sizes
        env.reset(seed=seed)
        done = False
        while not done:
            *_, term, trunc, _ = env.step(2)
            done = term or trunc
    env.close()
    assert len(list(tmp_path.glob("*.mp4"))) == 2


def test_worlds_made_ahead_are_the_same_worlds_in_the_same_order() -> None:
    """With ``prefetch_worlds`` the env flies exactly the episodes it flies without (the seeds
    are read off a copy of its generator), the worlds are made by the background thread while
    the env idles, and a reset with a new seed or a chosen world still gets the right world."""
    import threading
    import time

    def idle(env: NavEnv, longest_s: float = 10.0) -> None:
        # Idle until the thread has made the worlds it was asked for: it runs at nice 19, so
        # on a busy machine a fixed pause (80 ms) left it too little time (8 of 19 worlds).
        pre, end = env._prefetcher, time.perf_counter() + longest_s
        while pre is not None and time.perf_counter() < end:
            with pre._cv:
                if pre._next() is None and pre._making is None:
                    return
            time.sleep(0.01)

    def fly(prefetch: int) -> tuple[list, list[str]]:
        env = NavEnv("corridor", prefetch_worlds=prefetch, **SMALL)
        makers: list[str] = []
        generate = env._generate

        def counted(seed: int):
            makers.append(threading.current_thread().name)
            return generate(seed)

        env._generate = counted  # type: ignore[method-assign]
        rng, trace = np.random.default_rng(0), []
        env.reset(seed=4)
        for i in range(100):
            obs, reward, term, trunc, info = env.step(int(rng.integers(5)))
            trace.append((float(obs.sum()), reward, info["world_seed"], tuple(info["pose"])))
            if term or trunc:
                if prefetch:
                    idle(env)  # the learner's turn
                seed = 9 if 40 <= i < 48 else None  # a new stream mid-way
                options = {"world_seed": 7} if 70 <= i < 78 else None
                env.reset(seed=seed, options=options)
        env.close()
        return trace, makers

    plain, plain_makers = fly(0)
    ahead, ahead_makers = fly(8)
    assert ahead == plain
    assert set(plain_makers) == {"MainThread"}
    assert ahead_makers.count("rlnav-worlds") > len(ahead_makers) / 2


def test_bench_soak_samples_memory_and_plots_it(tmp_path) -> None:
    import json

    from rlnav.cli import main

    out = tmp_path / "soak.json"
    args = ["bench", "soak", "--envs", "2", "--steps", "400", "--every", "100", "--family"]
    assert main([*args, "corridor", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["steps"][0] == 2 and record["steps"][-1] >= 400 and len(record["steps"]) >= 5
    assert all(m > 50 for m in record["rss_mib"])  # this process and its two workers
    assert abs(record["growth_after_warmup"]) < 1.0
    assert out.with_suffix(".png").stat().st_size > 0
