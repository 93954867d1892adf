"""Files rlnav reads name no code it runs: a run's backbone is never imported from its files."""

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rlnav.perception.registry import (
    TRUSTED_ENV,
    UntrustedBackboneError,
    get_backbone,
    names_from_files,
)
from rlnav.runs import RunError, load_policy
from tests.reliability import tally

MODULE = textwrap.dedent("""
    import pathlib
    pathlib.Path(__file__).with_name("imported.txt").write_text("ran")
    from rlnav.perception.registry import DirectRGBBackbone

    class Mine(DirectRGBBackbone):
        pass
""")


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A user's backbone module on sys.path that records being imported."""
    (tmp_path / "rlnav_user_bb.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("rlnav_user_bb", None)


def test_a_name_from_a_file_imports_nothing_unless_trusted(user_module, monkeypatch) -> None:
    name = "rlnav_user_bb:Mine"
    with names_from_files(user_module / "config.json"):
        with pytest.raises(UntrustedBackboneError, match=r"config.json: key 'backbone'"):
            get_backbone(name)
        assert not (user_module / "imported.txt").exists()
        monkeypatch.setenv(TRUSTED_ENV, f"other:X, {name}")
        assert get_backbone(name).__name__ == "Mine"  # listed: imported
    assert (user_module / "imported.txt").exists()
    monkeypatch.delenv(TRUSTED_ENV)
    with names_from_files(user_module / "config.json"):
        assert get_backbone(name).__name__ == "Mine"  # already imported: nothing runs
    # from the command line (outside names_from_files) a module is imported as before
    sys.modules.pop("rlnav_user_bb")
    (user_module / "imported.txt").unlink()
    assert get_backbone(name).__name__ == "Mine" and (user_module / "imported.txt").exists()


def _copy(run, tmp_path):
    return Path(shutil.copytree(run, tmp_path / "run", ignore=shutil.ignore_patterns("tb")))


def test_a_run_naming_a_module_is_refused_and_the_module_never_runs(
    direct_rgb_run, tmp_path
) -> None:
    """The outside probe's case: ``"backbone": "this:Zen"`` printed the Zen of Python."""
    run = _copy(direct_rgb_run, tmp_path)
    record = json.loads((run / "config.json").read_text())
    record["backbone"] = "this:Zen"
    (run / "config.json").write_text(json.dumps(record))
    tally("files", "a run whose config.json names a module to import", "tried")
    assert "this" not in sys.modules
    with pytest.raises(RunError, match=r"config.json: key 'backbone' = 'this:Zen'"):
        load_policy(run)
    assert "this" not in sys.modules
    # and through the command: one line, no Zen
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "rlnav.cli",
            "eval-offline",
            str(run),
            "--data",
            str(direct_rgb_run.parent / "val"),
            "--split",
            "val",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0 and "Beautiful is better" not in out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "this:Zen" in lines[0], out.stderr
    tally("files", "a run whose config.json names a module to import", "refused")


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("recipe.features_dim", "x", r"key 'recipe.features_dim' = 'x' is not valid; expected int"),
        ("recipe.features_dim", -4, r"key 'recipe.features_dim' = -4 is out of range"),
        ("recipe.fusion", "bogus", r"key 'fusion' = 'none' but the recipe trained with 'bogus'"),
        ("recipe.goal", "yes", r"key 'recipe.goal' = 'yes' is not valid; expected bool"),
        ("recipe", [1], r"key 'recipe' must be a JSON object"),
        ("image_size", [0, 0], r"key 'image_size' = \[0, 0\]; expected \[H, W\]"),
        ("image_size", [8, 8], r"direct-rgb cannot be built for 8x8 images"),
        ("backbone", ["direct-rgb"], r"key 'backbone' must be a string"),
        ("backbone", 3, r"key 'backbone' must be a string"),
        ("seed", "0", r"key 'seed' must be a whole number"),
        ("finished", "false", r"key 'finished' must be true or false"),
    ],
)
def test_a_runs_recorded_settings_are_checked_as_a_recipes_are(
    direct_rgb_run, tmp_path, key, value, match
) -> None:
    """Wrong types and ranges in a run's config.json were tracebacks (TypeError,
    AssertionError, a convolution's RuntimeError)."""
    from rlnav.world.config import ConfigError

    run = _copy(direct_rgb_run, tmp_path)
    record = json.loads((run / "config.json").read_text())
    head, _, tail = key.partition(".")
    (record[head] if tail else record)[tail or head] = value
    (run / "config.json").write_text(json.dumps(record))
    tally("files", "a run whose config.json holds wrong types or ranges", "tried")
    with pytest.raises((ConfigError, RunError), match=r"config.json: " + match):
        load_policy(run)
    tally("files", "a run whose config.json holds wrong types or ranges", "refused")


def test_a_network_too_large_to_build_is_refused_before_it_is_allocated(tmp_path) -> None:
    from rlnav.algos.supervised.model import build_model_checked
    from rlnav.runs.load import MAX_PARAMETERS

    where = tmp_path / "config.json"
    with pytest.raises(RunError, match=f"at most {MAX_PARAMETERS:,} are built"):
        build_model_checked(where, "direct-rgb", 65536, 1024, 1024)
    assert build_model_checked(where, "direct-rgb", 16, 32, 40) is not None


def test_a_config_nested_too_deeply_is_one_line(direct_rgb_run, tmp_path) -> None:
    run = _copy(direct_rgb_run, tmp_path)
    (run / "config.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(RunError, match=r"config\.json: nested too deeply"):
        load_policy(run)


def test_weights_holding_nan_are_refused(direct_rgb_run, tmp_path) -> None:
    """A run whose weights are NaN flew episodes and wrote a summary (exit 0): NaN logits."""
    import torch
    from safetensors.torch import load_file, save_file

    run = _copy(direct_rgb_run, tmp_path)
    weights = load_file(str(run / "model.safetensors"))
    name = sorted(k for k, t in weights.items() if torch.is_floating_point(t))[0]
    weights[name] = torch.full_like(weights[name], float("nan"))
    save_file(weights, str(run / "model.safetensors"))
    tally("files", "a run whose weights hold NaN", "tried")
    with pytest.raises(RunError, match=f"tensor '{name}' holds NaN or inf"):
        load_policy(run)
    tally("files", "a run whose weights hold NaN", "refused")
