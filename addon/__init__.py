"""Blender side: everything that imports bpy. `register()` registers the modules of `MODULES`."""

from __future__ import annotations

import importlib

from . import dependencies

# Submodules with register() and unregister(), registered in this order and unregistered in reverse.
# Imported only in register(), once Pinocchio's cmeel prefix is on sys.path.
MODULES = ("preferences", "properties", "presets_menu", "contact_strip", "overlay", "operators", "panels")


def register() -> None:
    dependencies.add_cmeel_prefix()
    for name in MODULES:
        importlib.import_module(f".{name}", __package__).register()


def unregister() -> None:
    for name in reversed(MODULES):
        importlib.import_module(f".{name}", __package__).unregister()
