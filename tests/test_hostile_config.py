"""Hostile recipe and family files: a correct config or a one-line ConfigError, never a
traceback, a hang or an expanded alias (property-based, hypothesis)."""

import dataclasses
import math
import resource
import time

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from rlnav.algos.ppo.config import PPOConfig
from rlnav.algos.ppo.config import load_config as ppo_config
from rlnav.cli import main
from rlnav.runs import RunError
from rlnav.runs.recipe import load_recipe
from rlnav.world.config import ConfigError, read_yaml
from tests.reliability import tally

# JSON-like values with the hostile corners: NaN, infinities, huge ints, long text, nesting.
leaves = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**30), max_value=10**30)
    | st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=False)
    | st.text(max_size=200)
)
values = st.recursive(
    leaves,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
PPO_KEYS = [f.name for f in dataclasses.fields(PPOConfig)]


def mostly(fine: st.SearchStrategy, hostile: st.SearchStrategy) -> st.SearchStrategy:
    """``fine`` seven times in eight, else ``hostile`` (not at 0: hypothesis favours it), so
    that the accepting path is exercised as well as the refusing one."""
    return st.integers(0, 7).flatmap(lambda i: hostile if i == 5 else fine)
SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _dump(path, mapping) -> None:
    path.write_text(yaml.safe_dump(mapping, allow_unicode=True))


# a recipe as a user writes one (a few settings in range) or random keys and values
USER_RECIPES = st.fixed_dictionaries(
    {},
    optional={
        "learning_rate": st.floats(1e-5, 1e-2, allow_subnormal=False),
        "n_steps": st.integers(16, 512),
        "gamma": st.floats(0.9, 0.999, allow_subnormal=False),
        "ent_coef": st.floats(0.0, 0.1, allow_subnormal=False),
        "n_envs": st.integers(1, 4),
        "fusion": st.sampled_from(["none", "stack", "late"]),
    },
)


@SETTINGS
@given(
    st.one_of(
        USER_RECIPES,
        st.dictionaries(st.sampled_from(PPO_KEYS) | st.text(max_size=10), values, max_size=6),
    )
)
def test_a_recipe_of_random_values_loads_correctly_or_is_one_clear_error(tmp_path, mapping) -> None:
    path = tmp_path / "recipe.yaml"
    _dump(path, mapping)
    case = "recipe files (a user's settings, random keys and values)"
    tally("inputs", case, "tried")
    try:
        cfg = ppo_config(path)
    except (ConfigError, RunError) as exc:
        msg = str(exc)
        assert "\n" not in msg and str(path) in msg and len(msg) < 2000
        tally("inputs", case, "refused")
        return
    # accepted: every value given is the one in the config, of the declared type and range
    for f in dataclasses.fields(PPOConfig):
        got = getattr(cfg, f.name)
        if f.name in mapping:
            assert got == mapping[f.name] or (
                isinstance(got, float) and got == float(mapping[f.name])
            )
        if isinstance(got, float):
            assert math.isfinite(got)
        low, high = f.metadata.get("low"), f.metadata.get("high")
        if low is not None:  # a list's bounds hold for each element
            assert all(low <= v <= high for v in (got if isinstance(got, list) else [got]))
    tally("inputs", case, "accepted")


@SETTINGS
@given(st.binary(max_size=400))
def test_random_bytes_as_a_recipe_are_one_clear_error(tmp_path, data) -> None:
    path = tmp_path / "recipe.yaml"
    path.write_bytes(data)
    tally("inputs", "recipe files (random bytes)", "tried")
    try:
        load_recipe(PPOConfig, path)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        tally("inputs", "recipe files (random bytes)", "refused")
        return
    tally("inputs", "recipe files (random bytes)", "accepted")  # bytes that are a valid recipe


@pytest.mark.parametrize("where", ["recipe", "family"])
def test_nested_aliases_are_refused_without_expanding_them(tmp_path, where) -> None:
    """The outside probe's case: nine levels of nine aliases, 2.6 GB once expanded."""
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]
    body = "\n".join("  " + line for line in lines)
    path = tmp_path / f"{where}.yaml"
    if where == "recipe":
        path.write_text("policy_kwargs:\n" + body + "\n")
    else:
        path.write_text("family: corridor\nsplits: {train: [0, 9]}\nparams:\n" + body + "\n")
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="aliases"):
        read_yaml(path)
    code = (
        main(
            [
                "data",
                "collect",
                "--family",
                str(path),
                "--split",
                "train",
                "--frames",
                "2",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        if where == "family"
        else main(
            [
                "train",
                "--algo",
                "ppo",
                "--backbone",
                "direct-rgb",
                "--recipe",
                str(path),
                "--out",
                str(tmp_path / "run"),
            ]
        )
    )
    assert code == 2 and time.perf_counter() - t0 < 10
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000  # KiB
    tally("inputs", "YAML alias bombs (recipe, family file)", "tried")
    tally("inputs", "YAML alias bombs (recipe, family file)", "refused")


def test_deep_long_and_binary_files_are_one_line_errors(tmp_path) -> None:
    deep = tmp_path / "deep.yaml"
    deep.write_text("a: " + "[" * 5000 + "]" * 5000)
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    big = tmp_path / "big.yaml"
    big.write_text("a: " + "x" * (2 << 20))
    for path, match in ((deep, "nested"), (binary, "not a text file"), (big, "under 1 MiB")):
        with pytest.raises(ConfigError, match=match):
            read_yaml(path)
    long = tmp_path / "long.yaml"
    long.write_text("n_envs: " + "y" * 100_000 + "\n")
    with pytest.raises(ConfigError) as exc:
        ppo_config(long)
    assert len(str(exc.value)) < 300  # the value is cut, not echoed
    tally("inputs", "deep, huge, binary and long-valued YAML", "tried", 4)
    tally("inputs", "deep, huge, binary and long-valued YAML", "refused", 4)


def test_set_errors_name_set_and_read_exponents_as_numbers(tmp_path, capsys) -> None:
    args = ["train", "--algo", "ppo", "--backbone", "direct-rgb", "--out", str(tmp_path / "r")]
    assert main([*args, "--set", "learning_rate=abc"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rlnav: error: --set: key 'learning_rate'") and "ppo.yaml" not in err
    assert ppo_config(overrides={"learning_rate": 1e-3}).learning_rate == 1e-3
    from rlnav.cli.common import yaml_value

    assert yaml_value("1e-3") == 1e-3  # YAML 1.1 reads it as text


FAMILY_KEYS = st.sampled_from(["family", "splits", "params"]) | st.text(max_size=6)
_count = iter(range(10**9))


# a family file as a user writes one (its own splits, some parameters) or random keys and values
SPLITS = st.integers(0, 10**6).map(
    lambda a: {"train": [a, a + 50], "val": [a + 50, a + 60], "test": [a + 60, a + 70]}
)
PARAMS = st.fixed_dictionaries(
    {},
    optional={
        "width_m": st.floats(1.2, 3.0, allow_subnormal=False),
        "bends": st.integers(0, 3),
        "ceiling_height_m": st.tuples(st.just(2.4), st.floats(2.5, 3.2)).map(list),
    },
)
FAMILY_FILES = st.one_of(
    st.fixed_dictionaries({}, optional={"splits": SPLITS, "params": PARAMS}),
    st.dictionaries(FAMILY_KEYS, values, max_size=4),
)


@SETTINGS
@given(FAMILY_FILES, st.sampled_from(["corridor", "office"]))
def test_a_family_file_of_random_values_loads_or_is_one_clear_error(
    tmp_path, mapping, base
) -> None:
    from rlnav.world.config import load_family

    mapping.setdefault("family", base)
    path = tmp_path / f"family-{next(_count)}.yaml"
    _dump(path, mapping)
    case = "world family files (a user's, random keys and values)"
    tally("inputs", case, "tried")
    try:
        config = load_family(path)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc) and len(str(exc)) < 2000
        tally("inputs", case, "refused")
        return
    # accepted: what the file says is what the config holds
    for split, (first, last) in mapping.get("splits", {}).items():
        assert (config.splits[split].start, config.splits[split].stop) == (first, last)
    for key, value in mapping.get("params", {}).items():
        got = getattr(config.params, key)
        # a number is held as the range [v, v]
        assert set(np.atleast_1d(got).tolist()) == set(np.atleast_1d(value).tolist()), key
    tally("inputs", case, "accepted")


numbers = st.integers(-(10**7), 10**7) | st.floats(
    allow_nan=True, allow_infinity=True, allow_subnormal=False
)


@settings(max_examples=60, deadline=None)
@given(
    moving=mostly(st.integers(0, 8), st.integers(-3, 10**6) | st.just(True)),
    size=mostly(
        st.tuples(st.integers(8, 96), st.integers(8, 96)).map(list),
        st.lists(st.integers(-4, 1100), min_size=1, max_size=3),
    ),
    fov=mostly(st.floats(30, 120, allow_subnormal=False), numbers),
    max_steps=mostly(st.none() | st.integers(1, 200), st.integers(-3, 10**7)),
    penalty=mostly(st.floats(-10, 0, allow_subnormal=False), numbers),
    primitives=mostly(st.sampled_from([3, 5, 7]), st.integers(-2, 100)),
)
def test_env_constructor_serves_every_setting_in_range_or_says_which_is_not(
    moving, size, fov, max_steps, penalty, primitives
) -> None:
    from rlnav.sim.env import NavEnv

    kw = dict(
        moving_obstacles=moving,
        size=size,
        fov=fov,
        max_steps=max_steps,
        collision_penalty=penalty,
        primitives=primitives,
    )
    case = "NavEnv settings (random, NaN, inf, huge)"
    tally("inputs", case, "tried")
    try:
        env = NavEnv("corridor", **kw)
    except ConfigError as exc:
        assert str(exc).startswith("NavEnv: ") and "\n" not in str(exc)
        tally("inputs", case, "refused")
        return
    obs, _ = env.reset(seed=0)  # a machine-sized world: it resets and steps at once
    assert obs.shape == (size[0], size[1], 3)
    t0 = time.perf_counter()
    env.step(0)
    assert time.perf_counter() - t0 < 5.0
    env.close()
    tally("inputs", case, "accepted")


@settings(max_examples=100, deadline=None)
@given(values)
def test_results_are_strict_json_whatever_they_hold(value) -> None:
    """eval_test.json held NaN and Infinity (not JSON); finite_json writes null for them."""
    import json

    from rlnav.sim.viz import finite_json

    def refuse(name):
        raise AssertionError(f"{name} in the output")

    tally("inputs", "values written as results JSON (NaN, inf, nesting)", "tried")
    back = json.loads(finite_json(value), parse_constant=refuse)
    if isinstance(value, float) and math.isfinite(value):
        assert back == value
    tally("inputs", "values written as results JSON (NaN, inf, nesting)", "accepted")


@settings(max_examples=25, deadline=None)
@given(
    st.integers(1, 3)
    .flatmap(lambda n: st.tuples(st.just(n), st.integers(1, 24), st.integers(1, 24)))
    .flatmap(
        lambda shape: hnp.arrays(
            np.float32,
            shape,
            elements=st.floats(-1e6, 1e6, width=32, allow_subnormal=False)
            | st.sampled_from([np.nan, np.inf, -np.inf, 0.0]),
        )
    )
)
def test_the_labeller_gives_finite_costs_and_a_valid_label_for_any_depth(depth) -> None:
    """Unknown pixels (NaN, inf, <= 0, beyond range) give no point; any depth image, however
    hostile, is labelled with finite costs and a label that names a primitive."""
    from rlnav.data.labels import CostParams, Intrinsics, Labeller
    from rlnav.sim.camera import CameraSpec

    tally("inputs", "depth images to the labeller (NaN, inf, negative)", "tried")
    h, w = depth.shape[1:]
    spec = CameraSpec(height=max(h, 8), width=max(w, 8))
    labeller = Labeller(Intrinsics.from_matrix(spec.intrinsics), CostParams.named("authors"))
    out = labeller(depth)
    assert np.isfinite(out.costs).all() and out.costs.shape == (len(depth), 5)
    assert ((out.label >= 0) & (out.label < 5)).all()
    assert np.array_equal(out.label, out.costs.argmin(axis=1))
    tally("inputs", "depth images to the labeller (NaN, inf, negative)", "accepted")


@pytest.mark.parametrize("where", ["recipe", "family"])
def test_a_key_written_twice_is_refused(tmp_path, where) -> None:
    """PyYAML keeps the last of two equal keys: a family file's first `length` was dropped."""
    path = tmp_path / f"{where}.yaml"
    if where == "recipe":
        path.write_text("lr: 0.001\nbatch_size: 8\nlr: 0.1\n")
    else:
        path.write_text("family: corridor\nsplits: {train: [0, 9]}\nparams:\n"
                        "  bends: 1\n  bends: 3\n")
    tally("inputs", "YAML keys written twice (recipe, family file)", "tried")
    with pytest.raises(ConfigError, match=r"not valid YAML .*key .(lr|bends). appears twice"):
        read_yaml(path)
    tally("inputs", "YAML keys written twice (recipe, family file)", "refused")


def test_a_mixed_weight_given_as_a_range_is_refused(tmp_path) -> None:
    """A known answer (issue 24): ``corridor_weight: [0, 10]`` was accepted and only its low
    end used, so 300 worlds held no corridor; a weight is one number."""
    from rlnav.world.config import envs_dir, load_family

    text = (envs_dir() / "mixed.yaml").read_text()
    path = tmp_path / "mixed.yaml"
    path.write_text(text.replace("corridor_weight: 1.0", "corridor_weight: [0, 10]"))
    said = r"weight' = \[0, 10\] is not valid; expected float .*one number"
    with pytest.raises(ConfigError, match=said):
        load_family(str(path))
    path.write_text(text.replace("corridor_weight: 1.0", "corridor_weight: 10"))
    assert load_family(str(path)).params.corridor_weight == 10.0
