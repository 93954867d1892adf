"""Run folders: one schema for every algo and ``load_policy`` to fly any of them."""

from rlnav.runs.load import load_classifier, load_policy
from rlnav.runs.schema import RunError, base_record, read_record

__all__ = ["RunError", "base_record", "load_classifier", "load_policy", "read_record"]
