import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from rlnav.cli import main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rlnav.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_env_list(capsys) -> None:
    assert main(["env", "list"]) == 0
    out = capsys.readouterr().out
    for env_id in ("rlnav/Corridor-v0", "rlnav/Office-v0", "rlnav/Clutter-v0", "rlnav/Mixed-v0"):
        assert env_id in out


def test_env_show_writes_a_sheet(tmp_path) -> None:
    out = tmp_path / "sheet.png"
    assert (
        main(["env", "show", "clutter", "--seed", "3", "--out", str(out), "--size", "48x64"]) == 0
    )
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > 560 and img.std() > 10


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        (["env", "show", "kitchen", "--out", "x.png"], "unknown world family 'kitchen'"),
        (
            ["env", "show", "office", "--seed", "5", "--split", "test", "--out", "x.png"],
            "outside the test split",
        ),
        (["env", "show", "missing.yaml", "--out", "x.png"], "missing.yaml: no such family file"),
    ],
)
def test_user_errors_are_one_line_exit_2_no_traceback(args, pattern, tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "rlnav.cli", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and pattern in lines[0]
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize(
    ("flags", "pattern"),
    [
        (["--size", "4x4"], r"--size must be a whole number in \[8, 1024\], got 4"),
        (["--size", "5000x80"], r"--size must be a whole number in \[8, 1024\], got 5000"),
        (["--moving-obstacles", "1000"], r"--moving-obstacles must be a whole number in \[0, 64\]"),
    ],
)
def test_env_show_refuses_what_the_env_refuses(flags, pattern, tmp_path, capsys) -> None:
    """`rlnav env show` drew 5000x80 cameras and 1000 moving obstacles that NavEnv refuses."""
    import re

    out = tmp_path / "x.png"
    assert main(["env", "show", "corridor", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and re.search(pattern, err), err
    assert not out.exists()


def test_bad_yaml_key_from_the_command_line(tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "family: corridor\nsplits: {train: [0, 5], val: [5, 9], test: [9, 12]}\n"
        "params: {segment_lenght_m: 3.0}\n"
    )
    proc = run_cli("env", "show", str(bad), "--out", str(tmp_path / "x.png"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "params.segment_lenght_m" in proc.stderr and "segment_length_m" in proc.stderr


def test_env_gallery_draws_one_sheet_per_family_as_env_show_does(tmp_path, capsys) -> None:
    from rlnav.sim.viz import world_sheet
    from rlnav.world.config import load_family
    from rlnav.world.families import generate_world

    out = tmp_path / "gallery.png"
    assert main(["env", "gallery", "--families", "corridor,building", "--out", str(out)]) == 0
    image = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    sheets = []
    for family in ("corridor", "building"):
        config = load_family(family)
        world = generate_world(config, config.splits["test"].start)
        sheets.append(world_sheet(world, title=f"{family}: test world {world.seed}"))
    # the two sheets, 8 white rows apart, each exactly as world_sheet draws it
    corridor, building = sheets
    assert image.shape[0] == corridor.shape[0] + 8 + building.shape[0]
    assert (image[: corridor.shape[0], : corridor.shape[1]] == corridor).all()
    assert (image[-building.shape[0]:, : building.shape[1]] == building).all()
    assert main(["env", "gallery", "--families", "corridor,atrium", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "atrium" in err[0]


def test_bench_env_smoke(capsys) -> None:
    assert main(["bench", "env", "--repeats", "1", "--seconds", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "render 64x80" in out and "env step" in out


def test_nested_median_interval_brackets_the_median_and_narrows_with_more_pairs() -> None:
    from rlnav.bench.stages import nested_median_interval

    rng = np.random.default_rng(1)
    few, many = rng.normal(1.0, 0.05, 8), rng.normal(1.0, 0.05, 400)
    low, high = nested_median_interval(few, 8)  # one group: the ordinary bootstrap
    assert low <= np.median(few) <= high
    low_many, high_many = nested_median_interval(many, 8)
    assert low_many < 1.0 < high_many and high_many - low_many < (high - low) / 2
    assert nested_median_interval([0.97] * 16, 8) == (0.97, 0.97)
    assert nested_median_interval(few, 8) == (low, high)  # seeded: the same interval every time
    with pytest.raises(ValueError, match="12 values do not make groups of 8"):
        nested_median_interval(many[:12], 8)


def test_nested_median_interval_widens_with_what_differs_between_groups() -> None:
    """Ten processes whose pairs agree closely within each but whose levels differ: the
    interval over processes and pairs is over twice the one that takes the 80 pairs as
    independent (one group), and it still brackets the median."""
    from rlnav.bench.stages import nested_median_interval

    rng = np.random.default_rng(2)
    levels = rng.normal(1.0, 0.03, 10)
    values = (levels[:, None] + rng.normal(0.0, 0.002, (10, 8))).ravel()
    low, high = nested_median_interval(values, 8)
    low_iid, high_iid = nested_median_interval(values, 80)
    assert low <= np.median(values) <= high
    assert high - low > 2 * (high_iid - low_iid)


def test_in_fresh_process_runs_in_a_new_interpreter_each_time() -> None:
    import os

    from rlnav.bench.render import in_fresh_process

    pids = {in_fresh_process(os.getpid) for _ in range(2)}
    assert len(pids) == 2 and os.getpid() not in pids
    assert in_fresh_process(divmod, 7, 2) == (3, 1)


def test_a_bench_record_is_written_with_its_markdown_table(tmp_path, capsys) -> None:
    """``--out NAME.json`` writes NAME.md beside it, holding the JSON's medians and passes
    (what the docs include); ``rlnav bench table`` rewrites it from the JSON alone."""
    out = tmp_path / "env.json"
    assert main(["bench", "env", "--repeats", "2", "--seconds", "0.05", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["date"] and "cores" in record["machine"]
    table = (tmp_path / "env.md").read_text()
    m = record["results"]["render 64x80 (rgb+depth+normal)"]
    lo, hi = sorted(m["values"])
    assert (f"| render 64x80 (rgb+depth+normal) | {m['median']:,.0f} | {lo:,.0f} to {hi:,.0f} "
            "| frames/s |") in table
    assert f"`{record['command']}`" in table
    # the camera's cost against the world's size: a default and an 8 x 8-room building
    edges = {
        name.split(", ")[1].split(" (")[0]: int(name.split("(")[1].split(" edges")[0])
        for name in record["results"]
        if name.startswith("render 64x80, ")
    }
    assert set(edges) == {"corridor worlds", "building worlds", "8x8-room building worlds"}
    assert edges["8x8-room building worlds"] > 4 * edges["building worlds"]
    assert edges["building worlds"] > 4 * edges["corridor worlds"]
    # a building frame's rate against a corridor frame's, from pairs of passes: two fresh
    # processes of 8 pairs a repeat, the median inside its bootstrap interval, both in the table
    paired = record["results"]["building / corridor worlds frame rate, 64x80 (paired passes)"]
    assert len(paired["values"]) == 32 and paired["unit"] == "ratio"
    ratio = record["ratio_render_building_vs_corridor"]
    assert ratio["processes"] == 4
    assert ratio["median"] == paired["median"] and ratio["low"] <= ratio["median"] <= ratio["high"]
    assert min(paired["values"]) <= ratio["low"] and ratio["high"] <= max(paired["values"])
    assert f"| ratio render building vs corridor: median | {paired['median']:.3g} |" in table
    (tmp_path / "env.md").unlink()
    assert main(["bench", "table", str(out)]) == 0
    assert (tmp_path / "env.md").read_text() == table
    (tmp_path / "x.json").write_text("{}")
    capsys.readouterr()
    assert main(["bench", "table", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"rlnav: error: {tmp_path / 'x.json'}: key 'command' missing; not a "
                   "benchmark record"]


def test_bench_number_formats_by_size_and_unit() -> None:
    from rlnav.bench.tables import number

    assert [number(16869.5), number(42.26), number(3.417), number(0.0049, "share"),
            number(0.002226)] == ["16,870", "42.3", "3.42", "0.5%", "0.00223"]
    assert [number(0.0326, "growth"), number(-0.304, "growth")] == ["+3.3%", "-30.4%"]


def test_data_collect_and_stats(tmp_path, capsys) -> None:
    out = tmp_path / "ds"
    assert (
        main(
            [
                "data",
                "collect",
                "--family",
                "corridor",
                "--split",
                "val",
                "--frames",
                "20",
                "--seed",
                "1",
                "--out",
                str(out),
                "--frames-per-shard",
                "8",
            ]
        )
        == 0
    )
    assert main(["data", "stats", str(out)]) == 0
    text = capsys.readouterr().out
    assert "NYUv2 (authors)" in text and "22.15" in text
    assert (out / "label_distribution.png").stat().st_size > 0
    stats = json.loads((out / "label_distribution.json").read_text())
    assert stats["frames"] == 20
    # collecting again into the same folder without --resume is a user error
    proc = run_cli(
        "data",
        "collect",
        "--family",
        "corridor",
        "--split",
        "val",
        "--frames",
        "20",
        "--seed",
        "1",
        "--out",
        str(out),
        "--frames-per-shard",
        "8",
    )
    assert proc.returncode == 2 and "--resume" in proc.stderr and "Traceback" not in proc.stderr


def test_set_values_are_read_as_yaml_numbers_included() -> None:
    from rlnav.cli.common import yaml_value

    assert yaml_value("1e-3") == pytest.approx(1e-3)  # YAML 1.1 alone reads this as text
    assert yaml_value("3") == 3 and yaml_value("true") is True
    assert yaml_value("two-stage") == "two-stage"


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--algo", "ppo", "--backbone", "direct-rgb", "--set", "learning_rate=0.001",
         "--set", "image_size=[32, 40]", "--fast"],
        ["eval", "random", "straight", "--family", "corridor", "--family", "mixed",
         "--episodes", "3", "--out", "out dir"],
        ["bench", "env", "--seconds", "0.5", "--out", "b.json"],
        ["data", "collect", "--family", "corridor", "--split", "val", "--frames", "8",
         "--size", "32x40", "--out", "d"],
        ["select-checkpoint", "outputs/bc", "--episodes", "4"],
    ],
)
def test_a_recorded_command_parses_back_to_the_same_arguments(argv) -> None:
    import shlex

    from rlnav.cli.common import command_line
    from rlnav.cli.main import build_parser

    parser = build_parser()
    args = parser.parse_args(argv)
    line = command_line(args)
    words = shlex.split(line)
    assert words[0] == "rlnav"
    again = parser.parse_args(words[1:])
    assert {k: v for k, v in vars(again).items() if k != "_parser"} == {
        k: v for k, v in vars(args).items() if k != "_parser"
    }, line
    # a value the command worked out replaces the parsed one (e.g. a defaulted --out)
    resolved = command_line(parser.parse_args(["eval", "random"]), family=["corridor"])
    assert resolved == "rlnav eval random --family corridor"


def test_a_run_records_the_command_that_trains_it_again(tmp_path) -> None:
    """The command in config.json carries every setting that differs from the packaged recipe
    (before: only algo, backbone, seed and out, so a run trained with --set did not come back)."""
    import shlex

    from rlnav.algos.ppo.config import PPOConfig, load_config
    from rlnav.cli.main import build_parser
    from rlnav.cli.train import train_overrides
    from rlnav.runs.recipe import train_command

    cfg = load_config(overrides={"learning_rate": 1e-3, "image_size": [32, 40], "goal": False,
                                 "policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}},
                                 "family": "my family.yaml", "reproducible": False})
    line = train_command("ppo", "direct-rgb", 4, tmp_path / "run", cfg, load_config())
    args = build_parser().parse_args(shlex.split(line)[1:])
    assert (args.algo, args.backbone, args.seed, args.out) == (
        "ppo", "direct-rgb", 4, str(tmp_path / "run"))
    assert load_config(overrides=train_overrides(args)) == cfg
    assert isinstance(cfg, PPOConfig) and "--set" not in train_command(
        "ppo", "direct-rgb", 0, tmp_path, load_config(), load_config())


def test_rlnav_zoo_needs_rl_zoo3_and_says_so_in_one_line() -> None:
    """``python -m rlnav.zoo`` runs rl-zoo3's scripts with rlnav's envs (results/zoo/run.sh runs
    it in the zoo's own venv); where rl_zoo3 is not installed, as in rlnav's, it says where the
    list is instead of a traceback."""
    import importlib.util

    if importlib.util.find_spec("rl_zoo3") is not None:
        pytest.skip("rl_zoo3 is installed here; results/zoo/run.sh covers the zoo")
    for args in (["record_video", "--algo", "ppo"], []):
        done = subprocess.run([sys.executable, "-m", "rlnav.zoo", *args], capture_output=True,
                              text=True, timeout=120)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr
    assert "policies/rl-zoo3/requirements.txt" in subprocess.run(
        [sys.executable, "-m", "rlnav.zoo", "record_video"], capture_output=True, text=True,
        timeout=120).stderr
