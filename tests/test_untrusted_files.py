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
        ("recipe.fusion", "bogus", r"key 'recipe.fusion' = 'bogus' is not valid"),
        ("recipe.goal", "yes", r"key 'recipe.goal' = 'yes' is not valid; expected bool"),
        ("recipe", [1], r"key 'recipe' = \[1\]; expected a mapping"),
        ("image_size", [0, 0], r"key 'image_size' = \[0, 0\]; expected \[H, W\]"),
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
