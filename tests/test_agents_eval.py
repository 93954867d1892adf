"""The Policy protocol, load_policy, the expert, the tasks and ``rlnav eval``."""

import json
import math

import numpy as np
import pytest
from rich.console import Console

from rlnav.agents import REFERENCE_NAMES, Expert, Policy, reference_policy
from rlnav.algos.supervised.policy import ClassifierPolicy
from rlnav.cli import main
from rlnav.eval.closed_loop import EvalSpec, PolicyKey, evaluate_policy, spl
from rlnav.eval.summary import summarise
from rlnav.runs import RunError, load_policy, read_record
from rlnav.sim.env import GOAL_AHEAD_M, NavEnv

QUIET = Console(quiet=True)
TIMING = ("latency_ms_median", "latency_ms_p95", "latencies_ms")


@pytest.fixture(scope="module")
def tiny_supervised_run(tmp_path_factory):
    from rlnav.algos.supervised.config import load_config
    from rlnav.algos.supervised.train import train_supervised
    from rlnav.data.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("sup")
    collect(CollectConfig("corridor", "train", 48, 0), root / "train", console=QUIET)
    collect(CollectConfig("corridor", "val", 16, 1), root / "val", console=QUIET)
    cfg = load_config(
        overrides={
            "epochs": 1,
            "batch_size": 16,
            "features_dim": 16,
            "train_data": str(root / "train"),
            "val_data": str(root / "val"),
            "reproducible": False,
        }
    )
    return train_supervised("direct-rgb", 3, root / "run", cfg, console=QUIET)


def test_every_policy_kind_follows_the_protocol(tiny_supervised_run) -> None:
    policies = [reference_policy(n) for n in REFERENCE_NAMES] + [load_policy(tiny_supervised_run)]
    assert isinstance(policies[-1], ClassifierPolicy)
    env = NavEnv("corridor", split="test", obs_keys=["rgb"])
    for policy in policies:
        assert isinstance(policy, Policy)
        assert policy.n_obs_steps == 1
        assert policy.privileged == (policy.name in ("route-follower", "expert"))
        records = evaluate_policy(policy, PolicyKey(policy.name), EvalSpec("corridor", episodes=1),
                                  env=env)
        assert records[0].steps >= 1


def test_run_record_has_the_shared_schema(tiny_supervised_run) -> None:
    record = read_record(tiny_supervised_run)
    for key in ("algo", "backbone", "fusion", "frames", "seed", "recipe", "datasets",
                "versions", "git_commit", "machine", "env", "command"):
        assert key in record, key
    assert (record["algo"], record["backbone"], record["fusion"], record["seed"]) == (
        "supervised", "direct-rgb", "none", 3
    )


def _acts_as_its_network(run) -> None:
    """The run's policy, loaded, picks on a test frame the primitive its network ranks first."""
    import torch

    policy = load_policy(run)
    env = NavEnv("corridor", split="test", obs_keys=["rgb"])
    obs, info = env.reset(seed=0)
    x = {"rgb": torch.from_numpy(obs["rgb"][None].astype(np.float32) / 255.0)}
    with torch.inference_mode():
        expected = int(policy.model(x).argmax(1)[0])
    assert policy.act(obs, info) == expected


def test_classifier_policy_acts_as_the_network_on_the_same_frame(tiny_supervised_run) -> None:
    _acts_as_its_network(tiny_supervised_run)


def test_a_direct_rgb_aux_run_trains_its_geometry_head_and_flies_as_direct_rgb(tmp_path) -> None:
    """The auxiliary head learns only from the depth and normal losses, so its weights leave
    their initialisation only if training added them; the run loads through ``load_policy``
    and decides as its network does."""
    import torch
    from safetensors.torch import load_file

    from rlnav.algos.supervised.config import load_config
    from rlnav.algos.supervised.model import build_model
    from rlnav.algos.supervised.train import train_supervised
    from rlnav.data.collect import CollectConfig, collect

    collect(CollectConfig("corridor", "train", 32, 0), tmp_path / "train", console=QUIET)
    collect(CollectConfig("corridor", "val", 16, 1), tmp_path / "val", console=QUIET)
    cfg = load_config(
        overrides={
            "epochs": 1, "batch_size": 16, "features_dim": 16, "reproducible": False,
            "train_data": str(tmp_path / "train"), "val_data": str(tmp_path / "val"),
        }
    )
    run = train_supervised("direct-rgb-aux", 0, tmp_path / "run", cfg, console=QUIET)
    torch.manual_seed(0)  # as the run built its model
    start = build_model("direct-rgb-aux", 16, 64, 80, cfg.goal, cfg.fusion, cfg.frames)
    trained = load_file(run / "model.safetensors")
    heads = [k for k in trained if ".geometry." in k]
    assert heads and all(
        not torch.equal(trained[k], start.state_dict()[k]) for k in heads if k.endswith("weight")
    )
    _acts_as_its_network(run)


@pytest.mark.parametrize("family", ["corridor", "office", "clutter", "mixed"])
def test_expert_reaches_the_end_of_nearly_every_route(family) -> None:
    records = evaluate_policy(Expert(), PolicyKey("expert"), EvalSpec(family, episodes=10))
    assert sum(r.success for r in records) >= 9, [(r.world_seed, r.route_progress) for r in records]


def test_one_expert_flies_mixed_worlds_as_a_fresh_one_after_their_members_twins() -> None:
    """A known answer (issue 24): the expert cached distance fields by (family, seed), and a
    mixed world carries its member family's name and a seed that world of that family also
    has; after corridor's 6 test episodes, mixed episode 5 (world 1100005) was planned on the
    corridor world's map and collided at 29% progress. Fields are now kept per world object."""
    key = PolicyKey("expert")
    expert = Expert()
    corridor = evaluate_policy(expert, key, EvalSpec("corridor", episodes=6))
    shared = evaluate_policy(expert, key, EvalSpec("mixed", episodes=6))
    alone = evaluate_policy(Expert(), key, EvalSpec("mixed", episodes=6))
    twins = {r.world_seed for r in corridor} & {r.world_seed for r in shared}
    assert twins, "no mixed world shares a seed with a corridor world: the test tests nothing"

    def strip(records):
        return [{k: v for k, v in r.to_json().items() if k not in TIMING} for r in records]

    assert strip(shared) == strip(alone)


def test_expert_avoids_a_wall_the_route_follower_hits() -> None:
    """A known answer: the follower aims at the route and ignores obstacles; in clutter it
    collides on some test worlds where the expert, which reads the map, does not."""
    spec = EvalSpec("clutter", episodes=12)
    follower = evaluate_policy(reference_policy("route-follower"), PolicyKey("rf"), spec)
    expert = evaluate_policy(Expert(), PolicyKey("expert"), spec)
    hit = [i for i, r in enumerate(follower) if r.collided]
    assert hit and not any(expert[i].collided for i in hit)


def test_eval_twice_gives_identical_results() -> None:
    spec = EvalSpec("clutter", episodes=3, seed=5)
    a = evaluate_policy(reference_policy("random"), PolicyKey("random"), spec)
    b = evaluate_policy(reference_policy("random"), PolicyKey("random"), spec)
    strip = [{k: v for k, v in r.to_json().items() if k not in TIMING} for r in a]
    assert strip == [{k: v for k, v in r.to_json().items() if k not in TIMING} for r in b]
    assert len({r.world_seed for r in a}) == 3


def test_every_policy_flies_the_same_episodes() -> None:
    spec = EvalSpec("office", episodes=3, seed=2)
    a = evaluate_policy(reference_policy("straight"), PolicyKey("straight"), spec)
    b = evaluate_policy(reference_policy("expert"), PolicyKey("expert"), spec)
    assert [(r.world_seed, r.start_seed) for r in a] == [(r.world_seed, r.start_seed) for r in b]
    assert [r.trajectory[0] for r in a] == [r.trajectory[0] for r in b]  # same jittered start


def test_summary_intervals_match_a_direct_computation() -> None:
    records = evaluate_policy(reference_policy("straight"), PolicyKey("straight"),
                              EvalSpec("corridor", episodes=6))
    row = summarise(records)[0]
    progress = np.array([r.route_progress for r in records])
    assert row["route_progress"][0] == pytest.approx(progress.mean())
    assert row["route_progress"][1] <= progress.mean() <= row["route_progress"][2]
    collided = sum(r.collided for r in records)
    assert row["collisions_per_100m"][0] == pytest.approx(
        100 * collided / sum(r.distance_m for r in records)
    )


def test_spl_known_answers() -> None:
    assert spl(False, 10.0, 10.0) == 0.0
    assert spl(True, 10.0, 12.5) == pytest.approx(0.8)
    assert spl(True, 10.0, 9.0) == 1.0  # cutting a corner cannot beat the route


def test_goal_points_at_the_route_two_metres_ahead() -> None:
    env = NavEnv("corridor", split="test", obs_keys=["rgb"], goal=True)
    obs, _ = env.reset(seed=0)
    dist, bearing = obs["goal"]
    x, y, heading = env.pose
    target = env.world.route.point_at(env.route_s + GOAL_AHEAD_M)
    assert dist == pytest.approx(math.hypot(target[0] - x, target[1] - y), abs=1e-5)
    direction = heading + bearing
    unit = (target - np.array([x, y])) / dist
    assert np.allclose([math.cos(direction), math.sin(direction)], unit, atol=1e-5)
    assert env.observation_space["goal"].contains(obs["goal"])


def test_roam_flies_a_fixed_number_of_steps() -> None:
    env = NavEnv("office", split="test", task="roam", max_steps=6)
    records = evaluate_policy(Expert(), PolicyKey("expert"), EvalSpec("office", "roam", episodes=2),
                              env=env)
    for r in records:
        assert (r.steps == 6 and r.success and not r.collided) or r.collided
    env.reset(seed=0)
    *_, info = env.step(2)
    assert info["reward_terms"]["progress"] == pytest.approx(info["distance"])


def test_num_worlds_limits_training_worlds() -> None:
    env = NavEnv("clutter", num_worlds=2, size=(16, 20))
    seen = {env.reset(seed=s)[1]["world_seed"] for s in range(20)}
    assert seen == {env.seeds.start, env.seeds.start + 1}
    with pytest.raises(Exception, match="num_worlds"):
        NavEnv("clutter", num_worlds=0)


def test_is_success_is_reported_for_sb3_and_rl_zoo() -> None:
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(NavEnv("corridor", split="test", obs_keys=["rgb"], goal=False),
                  info_keywords=("is_success",))
    env.reset(seed=0)
    expert = Expert()
    inner = env.unwrapped
    while True:
        a = expert.act(None, {"privileged": inner.privileged_view()})
        *_, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert info["is_success"] is True and info["episode"]["is_success"] is True


def test_cli_eval_writes_results_and_a_playable_video(tmp_path) -> None:
    import imageio_ffmpeg

    out = tmp_path / "ev"
    code = main(["eval", "straight", "expert", "--family", "office", "--episodes", "2",
                 "--out", str(out), "--video", str(tmp_path / "v.mp4"), "--fast"])
    assert code == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 4 and json.loads(lines[0])["family"] == "office"
    summary = json.loads((out / "summary.json").read_text())["summary"]
    assert {r["policy"] for r in summary} == {"straight", "expert"}
    assert (out / "trajectories.png").stat().st_size > 0
    assert (out / "success.png").stat().st_size > 0
    assert not (tmp_path / "v.mp4").exists()  # two policies: a video each, named for it
    counts = {}
    for name in ("straight", "expert"):
        reader = imageio_ffmpeg.read_frames(str(tmp_path / f"v-{name}.mp4"))
        meta = next(reader)
        assert meta["codec"].startswith("h264") and "yuv420p" in meta["pix_fmt"]
        assert meta["size"] == (640, 240 + 24)  # the caption bar above the two views
        counts[name] = sum(1 for _ in reader)
    first = [json.loads(x) for x in lines if json.loads(x)["episode"] == 0]
    steps = {r["policy"]: r["steps"] for r in first}
    # one frame per step and the reset, then the last held 4 frames with the outcome
    assert counts == {name: steps[name] + 1 + 4 for name in counts}, (counts, steps)


def test_eval_in_worker_processes_gives_the_single_process_numbers(
    tiny_supervised_run, tmp_path
) -> None:
    """Episodes spread over 2 spawned workers (chunks of 4, out of order) come back in order
    with the numbers one process gives, for a learned and two reference policies."""
    targets = [str(tiny_supervised_run), "random", "expert"]
    args = ["--family", "office", "--episodes", "6", "--fast"]
    assert main(["eval", *targets, *args, "--out", str(tmp_path / "one")]) == 0
    assert main(["eval", *targets, *args, "--workers", "2", "--out", str(tmp_path / "two")]) == 0

    def records(folder: str) -> list[dict]:
        lines = (tmp_path / folder / "episodes.jsonl").read_text().splitlines()
        return [{k: v for k, v in json.loads(x).items() if k not in TIMING} for x in lines]

    one, two = records("one"), records("two")
    assert len(one) == 18 and one == two
    assert main(["eval", "straight", "--episodes", "1", "--workers", "0"]) == 2


def test_cli_eval_rejects_a_corrupt_checkpoint_in_one_line(tiny_supervised_run, tmp_path,
                                                          capsys) -> None:
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(tiny_supervised_run, bad)
    data = (bad / "model.safetensors").read_bytes()
    (bad / "model.safetensors").write_bytes(data[: len(data) // 2])
    assert main(["eval", str(bad), "--family", "corridor", "--episodes", "1",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "model.safetensors" in err[0] and "Traceback" not in err[0]
    with pytest.raises(RunError, match="no such run folder"):
        load_policy(tmp_path / "missing")


def test_the_same_policy_twice_is_refused(tiny_supervised_run, tmp_path, capsys) -> None:
    """A known answer (issue 24): ``rlnav eval random random`` wrote one row of "6 episodes"
    computed over 3 (the second policy's cells overwrote the first's)."""
    for targets in (["random", "random"], [str(tiny_supervised_run)] * 2):
        code = main(["eval", *targets, "--family", "corridor", "--episodes", "1",
                     "--out", str(tmp_path / "e")])
        err = capsys.readouterr().err
        assert code == 2 and "are the same policy" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "e" / "summary.json").exists()


def test_summaries_refuse_a_cell_flown_twice() -> None:
    records = evaluate_policy(reference_policy("straight"), PolicyKey("straight"),
                              EvalSpec("corridor", episodes=2))
    assert summarise(records)[0]["episodes"] == 2
    with pytest.raises(ValueError, match="two episodes of training seed -1 in world"):
        summarise(records + records[:1])
    other = [type(r)(**{**r.to_json(), "recipe": "abc"}) for r in records]
    with pytest.raises(ValueError, match="other recipes"):
        summarise(records + other)


def test_runs_of_other_recipes_get_their_own_rows(tiny_supervised_run, tmp_path) -> None:
    """Two supervised direct-RGB runs of seed 3, one trained 1 epoch and one 2: they pooled
    into one row under one label. Now each keeps its row, its label tagged with its recipe."""
    from rlnav.algos.supervised.config import load_config
    from rlnav.algos.supervised.train import train_supervised
    from rlnav.eval.run import resolve_all

    recipe = read_record(tiny_supervised_run)["recipe"]
    cfg = load_config(overrides={**recipe, "epochs": 2})
    other = train_supervised("direct-rgb", 3, tmp_path / "other", cfg, console=QUIET)
    keys = [k for k, _ in resolve_all([str(tiny_supervised_run), str(other)])]
    assert keys[0].recipe != keys[1].recipe and keys[0].tag and keys[1].tag
    assert keys[0].label == f"supervised direct-rgb [{keys[0].recipe}]"
    records = [r for k, (_, p) in zip(keys, resolve_all([str(tiny_supervised_run), str(other)]),
                                      strict=True)
               for r in evaluate_policy(p, k, EvalSpec("corridor", episodes=2))]
    rows = summarise(records)
    assert len(rows) == 2 and all(r["episodes"] == 2 for r in rows)
    alone = resolve_all([str(tiny_supervised_run), "random"])[0][0]
    assert alone.tag == "" and alone.label == "supervised direct-rgb"  # labels as before


def test_the_rl_zoo3_files_ask_the_monitor_for_success() -> None:
    """Issue 25: the committed hyperparameter files set no ``monitor_kwargs``, so rl-zoo3's
    monitor files had no success column and ``plot_train -y success`` said "No data
    available". rl-zoo3 evaluates the string as Python (rl_zoo3.exp_manager); here the same
    expression, for every env of both files, must give the Monitor above its keyword."""
    import yaml

    from rlnav.runs.recipe import recipes_dir

    for name in ("ppo-backbone.yml", "ppo-cnn.yml"):
        hyper = yaml.safe_load((recipes_dir("policies") / "rl-zoo3" / name).read_text())
        assert set(hyper) == set(rlnav_env_ids())
        for env_id, params in hyper.items():
            kwargs = eval(params["monitor_kwargs"], {})  # as rl-zoo3 reads the file
            assert kwargs == {"info_keywords": ("is_success",)}, (name, env_id)


def rlnav_env_ids() -> list[str]:
    import rlnav

    return list(rlnav.ENV_IDS.values())


def test_policies_flying_one_path_stay_visible_in_the_trajectory_figure(tmp_path) -> None:
    """Issue 25: in trajectories.png policies that flew the same path hid each other (bc and
    ppo invisible under straight, though the legend listed them). Two policies with one
    trajectory: both colours must be on the panel."""
    import cv2

    from rlnav.eval.figures import trajectories_figure

    records = evaluate_policy(reference_policy("straight"), PolicyKey("straight"),
                              EvalSpec("corridor", episodes=1))
    twin = type(records[0])(**{**records[0].to_json(), "policy": "twin"})
    path = trajectories_figure([*records, twin], tmp_path / "t.png")
    img = cv2.imread(str(path))[:, :, ::-1].astype(int)
    panel = img[: int(img.shape[0] * 0.85)]  # above the legend
    for rgb in ((31, 119, 180), (255, 127, 14)):  # tab10's first two colours
        near = (abs(panel - np.array(rgb)).sum(axis=2) < 40).sum()
        assert near > 30, (rgb, near)
