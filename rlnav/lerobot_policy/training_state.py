"""A LeRobot checkpoint's ``training_state/`` checked against the optimizer and scheduler a BC
resume loads it into, before LeRobot reads it.

LeRobot's ``load_training_state`` trusts its files: torch's ``Optimizer.load_state_dict`` takes
any param-group values (``"betas": "x"`` fails only at the next step, a traceback mid-training)
and state tensors of any shape, and a scheduler state of other keys is merged in. Here each JSON
file must have the structure and JSON types of the live object's own state (numbers finite and
>= 0, the same parameter indices), the step a whole number, and the safetensors files
must hold exactly the tensor names, dtypes and shapes the optimizer and LeRobot's RNG state
have, all finite. Each failure is one :class:`~rlnav.runs.schema.RunError` naming the file and
the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rlnav.core.files import read_json
from rlnav.core.json_values import is_whole
from rlnav.runs.optimizer_state import same_structure
from rlnav.runs.schema import RunError


def _check_tensors(path: Path, expected: dict[str, tuple[str, tuple[int, ...]]]) -> None:
    """``path`` must hold exactly ``expected`` (name -> (safetensors dtype, shape)), finite."""
    import torch
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), "pt") as f:
            names = list(f.keys())
            got = {
                k: (f.get_slice(k).get_dtype(), tuple(f.get_slice(k).get_shape())) for k in names
            }
            if got != expected:
                wrong = sorted(set(got) ^ set(expected)) or sorted(
                    k for k in got if got[k] != expected[k]
                )
                k = wrong[0]
                raise RunError(
                    f"{path}: tensor {k!r} is {got.get(k)}; expected {expected.get(k)} "
                    "(the optimizer's and LeRobot's own state)"
                )
            for k in names:
                t = f.get_tensor(k)
                if torch.is_floating_point(t) and not bool(torch.isfinite(t).all()):
                    raise RunError(f"{path}: tensor {k!r} holds NaN or inf")
    except (SafetensorError, OSError, ValueError) as exc:
        if isinstance(exc, RunError):
            raise
        raise RunError(f"{path}: not a readable safetensors file ({exc})") from None



_DTYPES = {"float32": "F32", "int64": "I64", "uint8": "U8", "float64": "F64", "int32": "I32"}


def check_training_state(checkpoint: Path, optimizer: Any, scheduler: Any) -> None:
    """Check ``checkpoint/training_state`` (LeRobot's layout) against the live ``optimizer``
    and ``scheduler`` (see module doc)."""
    from lerobot.utils.random_utils import serialize_rng_state

    folder = Path(checkpoint) / "training_state"
    path = folder / "training_step.json"
    saved = read_json(path, RunError)
    # rlnav's own state in the same folder must name this step (checked by the BC resume)
    step_ok = isinstance(saved, dict) and is_whole(saved.get("step"), 0, 2**63)
    if not step_ok or set(saved) != {"step"}:
        raise RunError(f"{path}: expected {{'step': a whole number >= 0}}, got {saved!r}")
    live = optimizer.state_dict()
    groups = [{k: v for k, v in g.items()} for g in live["param_groups"]]
    path = folder / "optimizer_param_groups.json"
    saved_groups = read_json(path, RunError)
    same_structure(path, saved_groups, groups)
    for i, g in enumerate(groups):
        if saved_groups[i]["params"] != list(g["params"]):
            raise RunError(f"{path}: key '{i}.params' names other parameters than the optimizer's")
    if scheduler is not None:
        path = folder / "scheduler_state.json"
        same_structure(path, read_json(path, RunError), scheduler.state_dict())
    params = [p for group in optimizer.param_groups for p in group["params"]]
    expected: dict[str, tuple[str, tuple[int, ...]]] = {}
    for i, p in enumerate(params):
        if not p.requires_grad:
            continue
        shape = tuple(p.shape)
        expected |= {
            f"state/{i}/exp_avg": ("F32", shape),
            f"state/{i}/exp_avg_sq": ("F32", shape),
            f"state/{i}/step": ("F32", ()),
        }
    _check_tensors(folder / "optimizer_state.safetensors", expected)
    rng = {
        k: (_DTYPES.get(str(v.dtype).removeprefix("torch."), "?"), tuple(v.shape))
        for k, v in serialize_rng_state().items()
    }
    _check_tensors(folder / "rng_state.safetensors", rng)
