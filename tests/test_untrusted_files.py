"""Files rlnav reads name no code it runs: a run's backbone is never imported from its files."""

import json
import subprocess
import sys
import textwrap

import pytest
from rich.console import Console

from rlnav.perception.registry import (
    TRUSTED_ENV,
    UntrustedBackboneError,
    get_backbone,
    names_from_files,
)
from rlnav.runs import RunError, load_policy

QUIET = Console(quiet=True)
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


def test_a_run_naming_a_module_is_refused_and_the_module_never_runs(tmp_path) -> None:
    """The outside probe's case: ``"backbone": "this:Zen"`` printed the Zen of Python."""
    from rlnav.algos.supervised import load_config, train_supervised
    from rlnav.data.collect import CollectConfig, collect

    for split, n, seed in (("train", 16, 0), ("val", 8, 1)):
        collect(
            CollectConfig("corridor", split, n, seed, height=32, width=40),
            tmp_path / split,
            console=QUIET,
        )
    cfg = load_config(
        overrides={
            "epochs": 1,
            "batch_size": 8,
            "features_dim": 8,
            "train_data": str(tmp_path / "train"),
            "val_data": str(tmp_path / "val"),
            "reproducible": False,
        }
    )
    run = train_supervised("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
    record = json.loads((run / "config.json").read_text())
    record["backbone"] = "this:Zen"
    (run / "config.json").write_text(json.dumps(record))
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
            str(tmp_path / "val"),
            "--split",
            "val",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0 and "Beautiful is better" not in out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "this:Zen" in lines[0], out.stderr
