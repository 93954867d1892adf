"""A benchmark's JSON record as a Markdown table (``NAME.md`` beside ``NAME.json``).

Every ``rlnav bench ... --out NAME.json`` writes both; ``rlnav bench table NAME.json ...``
writes the table of a record already on disk. The documentation includes these files rather
than numbers copied from them, so a page cannot show a measurement its JSON does not hold.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rlnav.core.files import atomic_write, read_json
from rlnav.core.settings import ConfigError


def number(value: float, unit: str = "") -> str:
    """``value`` with as many digits as a benchmark's spread warrants: shares as percentages,
    growths as signed ones, large rates with thousands separators, small values with two
    decimals."""
    if unit == "share":
        return f"{value:.1%}"
    if unit == "growth":
        return f"{value:+.1%}"
    size = abs(value)
    if size >= 100:
        return f"{value:,.0f}"
    if size >= 10:
        return f"{value:.1f}"
    if size >= 1 or size == 0:
        return f"{value:.2f}"
    return f"{value:.3g}"


def _flat(prefix: str, value: Any) -> list[tuple[str, str]]:
    """(name, shown value) pairs of a record's other keys: numbers as they are, mappings
    flattened (``training: stage1 ...``), lists by their length (a soak's samples)."""
    if isinstance(value, bool) or value is None:
        return [(prefix, str(value).lower())]
    if isinstance(value, int):
        return [(prefix, f"{value:,}")]
    if isinstance(value, float):
        kind = "share" if "share" in prefix else "growth" if "growth" in prefix else ""
        return [(prefix, number(value, kind))]
    if isinstance(value, dict):
        out: list[tuple[str, str]] = []
        for key, inner in value.items():
            out += _flat(f"{prefix}: {key}" if prefix else str(key), inner)
        return out
    if isinstance(value, list):
        return [(prefix, f"{len(value)} values")]
    return [(prefix, str(value))]


def bench_markdown(record: dict[str, Any], source: str) -> str:
    """The Markdown of a benchmark record read from ``source`` (named in the text): the
    command and machine, one row per measurement (median, the passes' range, unit), then
    the record's ratios and other values."""
    if not isinstance(record, dict) or "command" not in record:
        raise ConfigError(f"{source}: key 'command' missing; not a benchmark record")
    when = f", {record['date']}" if record.get("date") else ""
    lines = [f"`{record['command']}` ({record.get('machine') or 'machine not recorded'}{when};"
             f" from `{source}`)", ""]
    results = record.get("results") or {}
    if results:
        lines += ["| benchmark | median | passes | unit |", "|---|---|---|---|"]
        for name, m in results.items():
            unit = str(m.get("unit", ""))
            values = [float(v) for v in m.get("values", [m["median"]])]
            spread = (
                f"{number(min(values), unit)} to {number(max(values), unit)}"
                if len(values) > 1
                else "1 pass"
            )
            lines.append(f"| {name} | {number(float(m['median']), unit)} | {spread} | {unit} |")
        lines.append("")
    other = [
        pair
        for key, value in record.items()
        if key not in ("command", "machine", "date", "results")
        for pair in _flat(key.replace("_", " "), value)
    ]
    if other:
        lines += ["| also recorded | value |", "|---|---|"]
        lines += [f"| {name} | {shown} |" for name, shown in other]
        lines.append("")
    return "\n".join(lines)


def write_bench_markdown(path: Path) -> Path:
    """``path``'s record (a benchmark's JSON) as ``path`` with the suffix ``.md``."""
    path = Path(path)
    record = read_json(path, ConfigError)
    out = path.with_suffix(".md")
    atomic_write(out, bench_markdown(record, path.as_posix()).encode())
    return out
