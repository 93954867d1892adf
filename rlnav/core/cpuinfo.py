"""What /proc/cpuinfo says of this machine's CPU (no torch, no numpy)."""

from __future__ import annotations

import platform


def cpu_info() -> dict[str, str]:
    """``vendor_id``, ``model name`` and ``flags`` of the first CPU in /proc/cpuinfo (the
    vendor falls back to ``platform.processor()``, the others to empty strings)."""
    found: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                found.setdefault(key.strip(), value.strip())
                if "flags" in found:
                    break
    except OSError:
        pass
    return {
        "vendor_id": found.get("vendor_id", platform.processor()),
        "model name": found.get("model name", ""),
        "flags": found.get("flags", ""),
    }
