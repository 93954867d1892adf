"""What every command group shares: exit codes, argument types, result files."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

EXIT_USER_ERROR = 2


EXIT_INTERRUPTED = 130


FAST_HELP = (
    "skip the reproducible mode: about 2x faster training, but the weights then depend on the CPU "
    "(see docs/reproducibility.md)"
)


class DefaultsHelp(argparse.ArgumentDefaultsHelpFormatter):
    """Help that shows each option's default, except where there is none to show."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default in (None, False, argparse.SUPPRESS):
            return action.help
        return super()._get_help_string(action)


def size_arg(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} must look like HxW, e.g. 64x80") from None
    if h < 1 or w < 1:
        raise argparse.ArgumentTypeError(f"size {text!r} must be positive")
    return h, w


def print_measurements(title: str, results: dict, console: Console, fmt: str = ",.0f") -> None:
    table = Table(title=title)
    for col in ("benchmark", "median", "range", "unit"):
        table.add_column(col)
    for m in results.values():
        # milliseconds need their decimal, ratios three
        f = ",.1f" if m.unit.startswith("ms") else ".3f" if m.unit == "ratio" else fmt
        table.add_row(m.name, f"{m.median:{f}}", f"{min(m.values):{f}}-{max(m.values):{f}}", m.unit)
    console.print(table)


def write_json(path: Path, record: dict) -> None:
    """A benchmark's JSON record at ``path`` (its folder made, written atomically, the day it
    was measured added) and its Markdown table beside it (``.md``)."""
    import datetime
    import json

    from rlnav.bench.tables import write_bench_markdown
    from rlnav.core.files import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    record = {
        **record,
        "machine": record.get("machine") or machine_text(),
        "date": record.get("date") or datetime.date.today().isoformat(),
    }
    atomic_write(path, json.dumps(record, indent=2).encode())
    write_bench_markdown(path)


def machine_text() -> str:
    """This machine as a benchmark record names it: CPU model, cores, architecture, Python."""
    import os
    import platform

    from rlnav.core.cpuinfo import cpu_info

    model = cpu_info()["model name"] or platform.processor() or "CPU"
    return (
        f"{model}, {os.cpu_count()} cores, {platform.machine()}, Python "
        f"{platform.python_version()}"
    )


def write_bench(path: Path, command: str, results: dict, extra: dict) -> None:
    record = {
        "command": command,
        "machine": machine_text(),
        "results": {
            m.name: {"median": m.median, "values": m.values, "unit": m.unit}
            for m in results.values()
        },
        **extra,
    }
    write_json(path, record)


def yaml_value(text: str) -> object:
    """A ``--set`` value as YAML reads it (3 -> int, true -> bool); otherwise the text."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if isinstance(value, str):  # YAML 1.1 reads 1e-3 (no dot) as text; a number was meant
        try:
            return float(value)
        except ValueError:
            return value
    return value



def _word(value: Any) -> str:
    if isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, int) for v in value):
        return f"{value[0]}x{value[1]}"  # an image size, as --size takes it
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def command_line(args: argparse.Namespace, **resolved: Any) -> str:
    """The ``rlnav`` command that gives ``args`` again, as a result records it: the subcommand's
    words, its positionals, then every option whose value differs from its default, as the
    parser reads it (shell-quoted). ``resolved`` replaces values the command worked out, e.g. a
    defaulted ``--out``, so that the line names where the result went."""
    parser: argparse.ArgumentParser = args._parser  # set on every subcommand by build_parser
    words = parser.prog.split()
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or action.dest in ("func", "_parser"):
            continue
        value = resolved.get(action.dest, getattr(args, action.dest, None))
        if not action.option_strings:
            words += [_word(v) for v in (value if isinstance(value, list) else [value])]
            continue
        if value is None or (value == action.default and action.dest not in resolved):
            continue
        longs = [o for o in action.option_strings if o.startswith("--")]
        flag = (longs or action.option_strings)[0]
        if isinstance(action, argparse._StoreTrueAction):
            words += [flag] if value else []
        elif isinstance(action, argparse._AppendAction):
            for v in value:
                words += [flag, _word(v)]
        elif isinstance(value, list):
            words += [flag, *(_word(v) for v in value)]
        else:
            words += [flag, _word(value)]
    return shlex.join(words)


def mark_subcommands(parser: argparse.ArgumentParser) -> None:
    """Give every subcommand's namespace its own parser (``args._parser``, which
    :func:`command_line` reads)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.set_defaults(_parser=sub)
                mark_subcommands(sub)
