"""Add-on preferences: the versions of the bundled solvers, and a button that checks they run."""

from __future__ import annotations

import bpy
import numpy as np

from . import dependencies

# The add-on's module name, e.g. bl_ext.user_default.foot_contact_physics, which Blender keys it by.
ADDON = __package__.rpartition(".")[0]


class CheckSolvers(bpy.types.Operator):
    """Import Pinocchio, OSQP and SciPy and solve a small problem with a known answer on each"""

    bl_idname = "footcontact.check_solvers"
    bl_label = "Check Solvers"

    def execute(self, context: bpy.types.Context) -> set[str]:
        checks = dependencies.check_solvers()
        for check in checks:
            if check.error is None:
                self.report({"INFO"}, f"{check.module} {check.version}: OK, from {check.location}")
            else:
                self.report({"ERROR"}, f"{check.module} {check.version}: {check.error}")
        return {"FINISHED"} if all(check.error is None for check in checks) else {"CANCELLED"}


class Preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    def draw(self, context: bpy.types.Context) -> None:
        column = self.layout.column(align=True)
        for module, distribution in dependencies.SOLVERS.items():
            column.label(text=f"{module}: {dependencies.installed_version(distribution) or 'not installed'}")
        column.label(text=f"numpy: {np.__version__} (Blender's)")
        self.layout.operator(CheckSolvers.bl_idname, icon="CHECKMARK")


CLASSES = (CheckSolvers, Preferences)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
