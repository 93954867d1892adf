"""Checks on a LeRobot ``pretrained_model`` folder before LeRobot reads it.

LeRobot's processor pipelines are JSON files whose steps name the class to build: a registered
step (``"registry_name": "normalizer_processor"``) or any importable one (``"class":
"os.system"``), which LeRobot imports and calls. A shared checkpoint could therefore run code on
the machine that evaluates it. rlnav's ``rlnav_bc`` checkpoints hold LeRobot's default steps
only, so :func:`check_pretrained_folder` accepts exactly those, with plain JSON values and state
files inside the folder, and refuses anything else before LeRobot imports or calls anything.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from rlnav.core.files import read_json
from rlnav.runs.schema import RunError

PROCESSOR_FILES = ("policy_preprocessor.json", "policy_postprocessor.json")
# The registered steps LeRobot's default pipelines (rlnav_bc's) are made of.
ALLOWED_STEPS = frozenset(
    {
        "rename_observations_processor",
        "to_batch_processor",
        "device_processor",
        "normalizer_processor",
        "unnormalizer_processor",
    }
)
MAX_STEPS = 16
_STATE_FILE = re.compile(r"^[A-Za-z0-9_]+\.safetensors$")


def check_processor_file(path: Path) -> dict[str, Any]:
    """The processor pipeline record of ``path``, checked: a JSON object ``{"name": str, "steps":
    [...]}`` whose steps are registered steps of :data:`ALLOWED_STEPS` with an object
    ``config`` and, optionally, a ``state_file`` that is a ``.safetensors`` file beside it.

    Raises:
        RunError: one line naming the file, the step and what was expected.
    """
    path = Path(path)
    record = read_json(path, RunError, max_bytes=1 << 20)
    if not isinstance(record, dict) or set(record) - {"name", "steps"}:
        raise RunError(f"{path}: expected an object with keys 'name' and 'steps'")
    if not isinstance(record.get("name"), str):
        raise RunError(f"{path}: key 'name' must be a string")
    steps = record.get("steps")
    if not isinstance(steps, list) or not 0 < len(steps) <= MAX_STEPS:
        raise RunError(f"{path}: key 'steps' must be a list of 1 to {MAX_STEPS} steps")
    for i, step in enumerate(steps):
        where = f"{path}: step {i}"
        if not isinstance(step, dict):
            raise RunError(f"{where}: expected an object")
        extra = sorted(set(step) - {"registry_name", "config", "state_file"})
        if extra:
            raise RunError(
                f"{where}: key {extra[0]!r} is not allowed (a rlnav_bc checkpoint names its steps "
                "by 'registry_name' only; a 'class' would be imported)"
            )
        name = step.get("registry_name")
        if not isinstance(name, str) or name not in ALLOWED_STEPS:
            raise RunError(
                f"{where}: 'registry_name' = {name!r} is not one of the steps a rlnav_bc "
                f"checkpoint holds ({', '.join(sorted(ALLOWED_STEPS))})"
            )
        if not isinstance(step.get("config", {}), dict):
            raise RunError(f"{where}: key 'config' must be an object")
        if "state_file" in step:
            state = step["state_file"]
            if not isinstance(state, str) or not _STATE_FILE.match(state):
                raise RunError(
                    f"{where}: 'state_file' must be a .safetensors file name in {path.parent}, "
                    f"not {state!r}"
                )
            target = path.parent / state
            if target.is_symlink() or not target.is_file():
                raise RunError(f"{where}: 'state_file' {state} is not a file in {path.parent}")
    return record


def check_pretrained_folder(folder: Path) -> None:
    """Check what LeRobot would read from a ``pretrained_model`` folder: its ``config.json`` is
    a ``rlnav_bc`` policy config and both processor files pass :func:`check_processor_file`."""
    folder = Path(folder)
    config = read_json(folder / "config.json", RunError, max_bytes=1 << 20)
    if not isinstance(config, dict) or config.get("type") != "rlnav_bc":
        got = config.get("type") if isinstance(config, dict) else type(config).__name__
        raise RunError(f"{folder / 'config.json'}: key 'type' must be 'rlnav_bc', not {got!r}")
    for name in PROCESSOR_FILES:
        check_processor_file(folder / name)
