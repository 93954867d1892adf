"""Run folders: one schema for every algo and ``load_policy`` to fly any of them."""

from typing import TYPE_CHECKING, Any

from rlnav.runs.schema import RunError, base_record, read_record

if TYPE_CHECKING:
    from rlnav.runs.load import load_policy

__all__ = ["RunError", "base_record", "load_policy", "read_record"]


def __getattr__(name: str) -> Any:
    # The loader imports torch; the schema (and RunError) do not, so the command's start-up
    # and its error handling stay torch-free until a command loads a run.
    if name == "load_policy":
        from rlnav.runs import load

        return load.load_policy
    raise AttributeError(f"module 'rlnav.runs' has no attribute {name!r}")
