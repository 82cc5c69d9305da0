"""The line every benchmark prints first: which machine and which numerical libraries it ran on.

A chaotic clip (the kick) cleans differently on another CPU or library build (round-off decides a
fall), so a figure is only comparable with one from the same line.
"""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

LIBRARIES = ("numpy", "scipy", "pin", "daqp", "osqp")


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux; what `platform` says elsewhere)."""
    info = Path("/proc/cpuinfo")
    if info.exists():
        for line in info.read_text(errors="replace").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine() or "cpu ?"


def machine_line() -> str:
    """'machine: <platform>, <n> CPUs, <cpu>; python X, numpy Y, ...' for a benchmark's header."""
    versions = []
    for name in LIBRARIES:
        try:
            versions.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            continue
    return (
        f"machine: {platform.platform()}, {os.cpu_count()} CPUs, {cpu_model()}; "
        f"python {platform.python_version()}, {', '.join(versions)}"
    )
