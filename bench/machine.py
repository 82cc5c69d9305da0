"""The line every benchmark prints first: which machine and which numerical libraries it ran on.

A figure compares only with one from the same line (`addon.dependencies.software`, which the
cleaning reports carry too).
"""

from __future__ import annotations

from foot_contact_physics.addon.dependencies import software


def machine_line() -> str:
    """'machine: <platform>, <n> CPUs, <cpu>; python X, numpy Y, ...' for a benchmark's header."""
    found = software()
    machine = found.pop("machine")
    return f"machine: {machine}; " + ", ".join(f"{name} {version}" for name, version in found.items())
