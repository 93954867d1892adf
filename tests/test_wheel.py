"""The built wheel carries everything an installed ``rlnav`` reads: envs, recipes, baselines."""

import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.expensive
def test_wheel_installs_and_reads_its_recipes(tmp_path) -> None:
    found = os.environ.get("UV") or shutil.which("uv")  # `uv run` sets UV to its own binary
    assert found, "uv is needed to build the wheel (python3 -m pip install uv)"
    uv = [found]
    subprocess.run(
        [*uv, "build", "--wheel", "--out-dir", str(tmp_path / "dist"), str(ROOT)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    wheel = next((tmp_path / "dist").glob("rlnav-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for folder in ("envs", "policies", "baselines"):
        assert any(n.startswith(f"rlnav/_data/{folder}/") for n in names), folder
    assert "rlnav/repro/goldens.json" in names  # what `rlnav doctor` compares with

    # A fresh venv with the wheel; its dependencies come from this environment's site-packages
    # through a .pth file (whose own .pth files, this checkout's editable rlnav among them, are
    # not processed there), so only the wheel's rlnav can be imported.
    venv = tmp_path / "venv"
    subprocess.run(
        [*uv, "venv", "--python", sys.executable, str(venv)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    python = venv / "bin" / "python"
    subprocess.run(
        [*uv, "pip", "install", "--python", str(python), "--no-deps", str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    Path(purelib, "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()

    where = subprocess.run(
        [str(python), "-c", "import rlnav; print(rlnav.__file__)"],
        cwd=work,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    assert str(venv) in where
    golden = subprocess.run(
        [str(python), "-m", "rlnav.repro.goldens", "--layers", "worlds,labels"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert golden.returncode == 0 and golden.stdout.count(" ok") == 2, golden.stdout + golden.stderr

    proc = subprocess.run(
        [
            str(python),
            "-m",
            "rlnav.cli",
            "train",
            "--algo",
            "supervised",
            "--backbone",
            "direct-rgb",
            "--set",
            "epocs=1",
        ],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--set: key 'epocs'" in proc.stderr and "did you mean 'epochs'" in proc.stderr
    read = subprocess.run(  # the installed package reads its own packaged recipe
        [
            str(python),
            "-c",
            "from rlnav.algos.supervised import load_config; from rlnav.runs.recipe import "
            "recipes_dir; print(recipes_dir('policies')); print(load_config().epochs)",
        ],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    folder, epochs = read.stdout.split()
    assert str(venv) in folder and folder.endswith("_data/policies") and int(epochs) >= 1
    listing = subprocess.run(
        [str(python), "-m", "rlnav.cli", "env", "list"],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert listing.returncode == 0 and "corridor" in listing.stdout
    shutil.rmtree(venv)


def test_the_build_names_a_wrong_python_before_anything_else() -> None:
    """Issue 25: under Python 3.11 pip stopped at "No matching distribution found for lerobot";
    the build backend (the first of rlnav's code pip runs, under the target interpreter) now
    says that rlnav needs 3.12, in one line."""
    import importlib.util
    import tomllib

    build = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]
    assert build["build-backend"] == "rlnav_build" and build["backend-path"] == ["build_backend"]
    assert "check_python()" in (ROOT / "build_backend" / "rlnav_build.py").read_text()
    path = ROOT / "build_backend" / "rlnav_python_check.py"
    spec = importlib.util.spec_from_file_location("rlnav_python_check", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.check_python((3, 12, 1))  # the Python rlnav is locked to passes
    for wrong in ((3, 11, 7), (3, 13, 0)):
        with pytest.raises(SystemExit) as caught:
            module.check_python(wrong)
        said = str(caught.value)
        assert said.startswith("rlnav needs Python 3.12") and ".".join(map(str, wrong)) in said
        assert "\n" not in said
