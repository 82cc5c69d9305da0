"""The bundled solvers (Pinocchio, DAQP, OSQP, SciPy): making them importable in Blender, checking
them, and naming the versions that produced a result (`software`, for the reports).

Blender installs an extension's wheels into a site-packages folder that it appends to `sys.path`
without reading `.pth` files. Pinocchio's wheels (cmeel) put their Python packages under
`<site-packages>/cmeel.prefix/lib/pythonX.Y/site-packages` and rely on `cmeel.pth` to add that folder,
so inside Blender `add_cmeel_prefix` must do it. No bpy here: the CLI and the tests use it too.
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

CMEEL_SITE_PACKAGES = os.path.join(
    "cmeel.prefix", "lib", "python{}.{}".format(*sys.version_info[:2]), "site-packages"
)

# Import name -> distribution name of each bundled solver.
SOLVERS = {"pinocchio": "pin", "osqp": "osqp", "daqp": "daqp", "scipy": "scipy"}
MANIFEST = Path(__file__).resolve().parents[1] / "blender_manifest.toml"


def add_cmeel_prefix() -> list[str]:
    """Append to `sys.path` the cmeel prefix folder of every `sys.path` entry that has one.

    Idempotent, and a no-op where `cmeel.pth` already ran (a pip or uv install). Returns the folders added.
    """
    added = []
    for entry in list(sys.path):
        folder = os.path.join(entry, CMEEL_SITE_PACKAGES)
        if entry and folder not in sys.path and os.path.isdir(folder):
            sys.path.append(folder)
            added.append(folder)
    if added:
        importlib.invalidate_caches()
    return added


def installed_version(distribution: str) -> str | None:
    """The installed version of `distribution` (read from its metadata, without importing it)."""
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux; what `platform` says elsewhere)."""
    info = Path("/proc/cpuinfo")
    if info.exists():
        for line in info.read_text(errors="replace").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine() or "cpu ?"


def software(blender: str | None = None) -> dict[str, str]:
    """What produced a result, for its report: this extension's version (its manifest), Blender's
    (when given), Python's, numpy's and each bundled solver's, and the machine (platform, CPUs,
    model). Two results compare only when these agree: numpy picks its BLAS kernels by CPU."""
    found = {"foot_contact_physics": tomllib.loads(MANIFEST.read_text())["version"]}
    if blender:
        found["blender"] = blender
    found["python"] = platform.python_version()
    for distribution in ("numpy", *SOLVERS.values()):
        found[distribution] = installed_version(distribution) or "-"
    found["machine"] = f"{platform.platform()}, {os.cpu_count()} CPUs, {cpu_model()}"
    return found


@dataclass(frozen=True)
class SolverCheck:
    """The outcome of importing one solver and running a small problem on it."""

    module: str
    version: str
    location: str
    error: str | None


def _pinocchio_error(pinocchio) -> str | None:
    # Standing still, inverse dynamics holds the free-flyer up against gravity: vertical force = m g.
    import numpy as np

    model = pinocchio.buildSampleModelHumanoid()
    data = model.createData()
    zero = np.zeros(model.nv)
    tau = pinocchio.rnea(model, data, pinocchio.neutral(model), zero, zero)
    weight = pinocchio.computeTotalMass(model) * -model.gravity.linear[2]
    return None if abs(tau[2] - weight) < 1e-9 * weight else f"rnea lift {tau[2]} != m g {weight}"


def _osqp_error(osqp) -> str | None:
    # OSQP's own demo problem, whose optimum is x = (0.3, 0.7).
    import numpy as np
    from scipy import sparse

    solver = osqp.OSQP()
    solver.setup(
        P=sparse.csc_matrix([[4.0, 1.0], [1.0, 2.0]]),
        q=np.array([1.0, 1.0]),
        A=sparse.csc_matrix([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]),
        l=np.array([1.0, 0.0, 0.0]),
        u=np.array([1.0, 0.7, 0.7]),
        eps_abs=1e-9,
        eps_rel=1e-9,
        polishing=True,
        verbose=False,
    )
    result = solver.solve(raise_error=False)
    if result.info.status != "solved" or not np.allclose(result.x, [0.3, 0.7], atol=1e-6):
        return f"status {result.info.status}, x = {result.x}"
    return None


def _daqp_error(daqp) -> str | None:
    # OSQP's demo problem again (its first row an equality), whose optimum is x = (0.3, 0.7).
    import numpy as np

    x, _, flag, _ = daqp.solve(
        np.array([[4.0, 1.0], [1.0, 2.0]]),
        np.array([1.0, 1.0]),
        np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]),
        np.array([1.0, 0.7, 0.7]),
        np.array([1.0, 0.0, 0.0]),
        np.array([5, 0, 0], dtype=np.int32),
    )
    if flag != 1 or not np.allclose(x, [0.3, 0.7], atol=1e-9):
        return f"exit flag {flag}, x = {x}"
    return None


def _scipy_error(scipy) -> str | None:
    # The LQR Riccati solution of a double integrator must zero the Riccati residual.
    import numpy as np
    from scipy import linalg

    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    x = linalg.solve_continuous_are(a, b, np.eye(2), np.eye(1))
    residual = a.T @ x + x @ a - x @ b @ b.T @ x + np.eye(2)
    return None if np.abs(residual).max() < 1e-9 else f"Riccati residual {np.abs(residual).max()}"


_PROBLEMS: dict[str, Callable[[object], str | None]] = {
    "pinocchio": _pinocchio_error,
    "osqp": _osqp_error,
    "daqp": _daqp_error,
    "scipy": _scipy_error,
}


def check_solvers() -> list[SolverCheck]:
    """Import each solver and solve a small problem with a known answer on it."""
    add_cmeel_prefix()
    checks = []
    for name in SOLVERS:
        try:
            module = importlib.import_module(name)
            error = _PROBLEMS[name](module)
        except Exception as exc:  # a missing or broken install: report it, the caller shows it
            checks.append(
                SolverCheck(name, installed_version(SOLVERS[name]) or "-", "", f"{type(exc).__name__}: {exc}")
            )
            continue
        # the folder the module was found in: a package's parent, a single-file module's own (daqp)
        folder = os.path.dirname(module.__file__)
        location = (
            os.path.dirname(folder) if os.path.basename(module.__file__).startswith("__init__.") else folder
        )
        version = getattr(module, "__version__", None) or installed_version(SOLVERS[name]) or "-"
        checks.append(SolverCheck(name, version, location, error))
    return checks
