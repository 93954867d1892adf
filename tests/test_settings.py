"""One settings mechanism (rlnav.core.settings): family files, recipes, suite protocols and
NavEnv's arguments are declared with ``setting`` and checked by ``settings_from``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from rlnav.core.settings import ConfigError, bounds, drawn, setting, settings_from
from rlnav.sim.settings import TASKS, EnvSettings, env_settings


@dataclass(frozen=True)
class Toy:
    n: int = setting(3, 1, 10, "a count")
    x: float = setting(0.5, 0.0, 1.0, low_open=True)
    name: str = setting("a", choices=("a", "b"))
    maybe: int | None = setting(None, 1, 5)
    size: list[int] = setting([2, 3], 1, 9, length=2)
    keys: tuple[str, ...] = setting(("a",), choices=("a", "b"), length=(1, 2))
    span: tuple[float, float] = drawn((1, 2), 0, 4, "drawn per world", integer=True)


def toy(**raw):
    return settings_from(Toy, raw, lambda key: ("toy.yaml", key))


@pytest.mark.parametrize(
    ("raw", "said"),
    [
        ({"n": 0}, r"toy.yaml: key 'n' = 0 is out of range; expected int in \[1, 10\] \(a count\)"),
        ({"n": 2.0}, "key 'n' = 2.0 is not valid; expected int"),
        ({"n": True}, "key 'n' = True is not valid; expected int"),
        ({"x": 0.0}, r"key 'x' = 0.0 is out of range; expected float in \(0, 1\]"),
        ({"x": float("nan")}, "key 'x' = nan is out of range"),
        ({"name": "c"}, "key 'name' = 'c' is not valid; expected one of a, b"),
        ({"maybe": 6}, "key 'maybe' = 6 is out of range"),
        ({"size": [2]}, "key 'size' = \\[2\\] is not valid; expected a list of 2 int"),
        ({"size": [2, 10]}, r"key 'size' holds 10; expected a list of 2 int in \[1, 9\]"),
        ({"keys": ["a", "c"]}, "key 'keys' holds 'c'; expected a list of 1 to 2 str among a, b"),
        ({"keys": []}, "key 'keys' = \\[\\] is not valid; expected a list of 1 to 2 str"),
        ({"span": [3, 1]}, "key 'span' = \\[3, 1\\] has low > high"),
        ({"span": 1.5}, "key 'span' = 1.5 is not valid; expected a whole number or a"),
        ({"nn": 1}, "key 'nn' is not a setting of Toy \\(did you mean 'n'\\?\\)"),
    ],
)
def test_every_declared_bound_is_checked_in_one_line(raw, said) -> None:
    with pytest.raises(ConfigError, match=said) as err:
        toy(**raw)
    assert "\n" not in str(err.value)


def test_values_come_back_as_the_field_holds_them() -> None:
    got = toy(n=np.int64(4), x=1, maybe=None, size=(4, 5), keys=["b"], span=3)
    assert got == Toy(n=4, x=1.0, maybe=None, size=[4, 5], keys=("b",), span=(3.0, 3.0))
    assert type(got.n) is int and type(got.x) is float
    assert Toy().size is not Toy().size  # a list default is copied per instance


def test_a_family_file_a_recipe_and_the_env_refuse_alike(tmp_path) -> None:
    """The same checker names each source: a family file's key, a recipe's key, NavEnv's."""
    from rlnav.algos.ppo.config import load_config
    from rlnav.sim.env import NavEnv
    from rlnav.world.config import envs_dir, load_family

    family = tmp_path / "corridor.yaml"
    family.write_text((envs_dir() / "corridor.yaml").read_text().replace(
        "width_m: [1.2, 3.0]", "width_m: wide"
    ))
    with pytest.raises(ConfigError, match=rf"{family}: key 'params.width_m' = 'wide' is not"):
        load_family(family)
    recipe = tmp_path / "ppo.yaml"
    recipe.write_text("task: fly\n")
    with pytest.raises(ConfigError, match=rf"{recipe}: key 'task' = 'fly' is not valid; "
                       "expected one of route, roam"):
        load_config(recipe)
    with pytest.raises(ConfigError, match="NavEnv: key 'task' = 'fly' is not valid; "
                       "expected one of route, roam"):
        NavEnv("corridor", task="fly")


def test_a_recipe_hands_the_env_only_what_the_env_accepts(tmp_path) -> None:
    """PPO's env settings carry the env's own bounds: an image size the env refuses is refused
    when the recipe is read, not minutes later when the env is made."""
    from rlnav.algos.ppo.config import PPOConfig, load_config

    assert bounds(PPOConfig, "image_size") == bounds(EnvSettings, "size")
    assert bounds(PPOConfig, "max_steps")[1] == bounds(EnvSettings, "max_steps")[1]
    assert PPOConfig.__dataclass_fields__["task"].metadata["choices"] == TASKS
    with pytest.raises(ConfigError, match=r"--set: key 'image_size' holds 2000; expected a list "
                       r"of 2 int in \[8, 1024\]"):
        load_config(overrides={"image_size": [64, 2000]})


def test_env_settings_default_to_the_env_defaults() -> None:
    """NavEnv's signature and EnvSettings declare the same defaults."""
    import inspect

    from rlnav.sim.env import NavEnv

    params = inspect.signature(NavEnv.__init__).parameters
    declared = env_settings()
    for name, value in vars(declared).items():
        default = params[name].default
        if isinstance(default, tuple):
            default = list(default)
        if name == "obs_keys":
            default = [default]
        assert value == default, name


def test_a_suite_protocol_is_checked_by_the_same_declarations(tmp_path) -> None:
    from rlnav.suite.spec import load_suite

    path = tmp_path / "suite.yaml"
    path.write_text("references: [random]\nevaluate: {task: fly}\n")
    with pytest.raises(ConfigError, match=rf"{path}: key 'evaluate.task' = 'fly' is not valid; "
                       "expected one of route, roam"):
        load_suite(path)
    path.write_text("references: [random]\nevaluate: {families: [corridor, office], seed: 3}\n")
    protocol = load_suite(path).protocol
    assert protocol.families == ("corridor", "office") and protocol.seed == 3
