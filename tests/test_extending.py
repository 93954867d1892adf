"""The routes of docs/extending.md that need no code: a world family of one's own is a YAML file
(the algorithm route is tests/test_algo_registry.py, the backbone route
tests/test_perception.py::test_entry_point_and_module_path_backbones)."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from rlnav.cli import main
from rlnav.sim.env import NavEnv
from rlnav.world.config import envs_dir


def test_a_family_file_of_ones_own_is_flown_like_a_built_in_one(tmp_path: Path) -> None:
    spec = yaml.safe_load((envs_dir() / "corridor.yaml").read_text())
    spec["params"]["width_m"] = [2.4, 2.6]  # only wide corridors
    spec["params"]["bends"] = 0
    family = tmp_path / "wide-corridors.yaml"
    family.write_text(yaml.safe_dump(spec))
    env = NavEnv(family=str(family), split="test")
    for i in range(3):
        env.reset(seed=i, options={"world_seed": spec["splits"]["test"][0] + i})
        assert env.world is not None and len(env.world.route.points) == 2  # no bend: straight
    env.close()
    out = tmp_path / "ev"
    args = ["eval", "expert", "--family", str(family), "--episodes", "2", "--out", str(out)]
    assert main([*args, "--fast"]) == 0
    rows = json.loads((out / "summary.json").read_text())["summary"]
    assert [r["policy"] for r in rows] == ["expert"] and rows[0]["episodes"] == 2
