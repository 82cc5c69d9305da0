"""The extension zip installs into a Blender without Pinocchio, registers, and its solvers compute.

Blender runs in a subprocess with the python of a bare environment (bpy and its own dependencies,
no Pinocchio/OSQP/SciPy; made by `scripts/sync_bare_env.sh`) and a fresh BLENDER_USER_RESOURCES.
This file is also that subprocess's script: `python test_extension_install.py MODE ZIP REPORT`.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "scripts" / "build_extension.py"
ADDON = "bl_ext.user_default.foot_contact_physics"
SOLVERS = ("pinocchio", "osqp", "daqp", "scipy")
# Where Blender puts the wheels of the extensions, under its extensions folder.
SITE_PACKAGES = os.path.join("lib", "python{}.{}".format(*sys.version_info[:2]), "site-packages")
# Blender version -> bare environment.
BARE_ENVS = {"5.0": ROOT / ".venv-bare", "4.2": ROOT / ".venv-bare-blender42"}


def _wheel_distribution(path: str) -> str:
    return Path(path).name.split("-")[0]


@pytest.fixture(scope="module")
def extension_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The linux-x64 zip, built by scripts/build_extension.py (wheels cached in wheels/)."""
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, str(BUILD), "--out", str(out)], check=True)
    (built,) = out.glob("*.zip")
    return built


def test_manifest_wheels_are_the_locked_ones() -> None:
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    locked = {
        entry["url"].rsplit("/", 1)[1]
        for package in tomllib.loads((ROOT / "uv.lock").read_text())["package"]
        for entry in package.get("wheels", [])
    }
    wheels = [w.removeprefix("./wheels/") for w in manifest["wheels"]]
    assert set(wheels) <= locked, "manifest wheels not in uv.lock: run build_extension.py --update-manifest"
    distributions = {_wheel_distribution(w) for w in wheels}
    assert {"pin", "osqp", "daqp", "scipy", "eigenpy", "coal"} <= distributions
    assert "numpy" not in distributions, "Blender ships numpy; a second one would shadow or clash"
    assert subprocess.run([sys.executable, str(BUILD), "--check-manifest"]).returncode == 0


def test_zip_holds_the_package_and_only_linux_wheels(extension_zip: Path) -> None:
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    with zipfile.ZipFile(extension_zip) as archive:
        names = archive.namelist()
        zipped_manifest = tomllib.loads(archive.read("blender_manifest.toml").decode())
    package = {"__init__.py", "addon/__init__.py", "addon/dependencies.py", "blender_manifest.toml"}
    presets = {path.relative_to(ROOT).as_posix() for path in (ROOT / "presets").rglob("*.toml")}
    assert package | presets <= set(names)
    top_level = {name.split("/")[0] for name in names}
    assert not top_level & {"tests", "scripts", "bench", "uv.lock", "pyproject.toml", ".venv"}
    assert not [name for name in names if "__pycache__" in name or name.endswith(".pyc")]
    wheels = [name for name in names if name.endswith(".whl")]
    assert all(re.search(r"manylinux\w*_x86_64|-any\.whl$", wheel) for wheel in wheels), wheels
    # One linux wheel for every distribution the manifest bundles, and the zip's manifest says so.
    bundled = {_wheel_distribution(w) for w in manifest["wheels"]}
    assert sorted(map(_wheel_distribution, wheels)) == sorted(bundled)
    assert zipped_manifest["platforms"] == ["linux-x64"]
    assert sorted(w.removeprefix("./") for w in zipped_manifest["wheels"]) == sorted(wheels)


def _bare_python(blender: str) -> Path:
    python = BARE_ENVS[blender] / "bin" / "python"
    if not python.exists():
        pytest.fail(f"no bare environment {BARE_ENVS[blender].name}: run `bash scripts/sync_bare_env.sh`")
    return python


def _run_in_blender(python: Path, mode: str, extension_zip: Path, user_dir: Path, report: Path) -> dict:
    # -I: neither PYTHONPATH nor the user's site-packages may lend the solvers.
    command = [str(python), "-I", __file__, mode, str(extension_zip), str(report)]
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(user_dir)}
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"Blender {mode} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return json.loads(report.read_text())


@pytest.mark.parametrize("blender", sorted(BARE_ENVS))
def test_installs_registers_and_solves(blender: str, extension_zip: Path, tmp_path: Path) -> None:
    python = _bare_python(blender)
    probe = f"import importlib.util as u; print([m for m in {SOLVERS!r} if u.find_spec(m)])"
    found = subprocess.run([str(python), "-I", "-c", probe], capture_output=True, text=True, check=True)
    assert found.stdout.strip() == "[]", f"the bare env must not have the solvers, has {found.stdout}"

    user_dir = tmp_path / "blender_user"
    for mode in ("install", "enable"):
        report = _run_in_blender(python, mode, extension_zip, user_dir, tmp_path / f"{mode}.json")
        assert report["blender"].startswith(blender)
        assert report["enabled"], f"{mode}: {ADDON} not among the enabled add-ons"
        assert report["preferences"] == "Preferences"
        assert report["operator"] and not report["operator_after_disable"]
        assert report["check_solvers"] == ["FINISHED"]
        # Blender's sys.path alone does not reach pinocchio: the add-on's cmeel entry does.
        assert not report["pinocchio_without_cmeel_entry"]
        site_packages = os.path.realpath(report["site_packages"])
        assert site_packages.startswith(os.path.realpath(user_dir) + os.sep)
        files = {module: os.path.realpath(path) for module, path in report["files"].items()}
        assert all(files[module].startswith(site_packages + os.sep) for module in SOLVERS), files
        assert files["numpy"].startswith(os.path.realpath(BARE_ENVS[blender]) + os.sep), (
            "numpy: Blender's own"
        )

        tau, mass_matrix_dynamics = np.array(report["rnea"])
        assert np.abs(tau - mass_matrix_dynamics).max() < 1e-8 * np.abs(tau).max()
        assert report["osqp_status"] == "solved"
        assert report["osqp_x"] == pytest.approx(report["osqp_expected"], abs=1e-6)
        assert report["daqp_flag"] == 1
        assert report["daqp_x"] == pytest.approx(report["osqp_expected"], abs=1e-12)
        assert report["care_residual"] < 1e-9


def _inside_blender(mode: str, extension_zip: str) -> dict:
    """Install the extension (`install`) or enable the installed one (`enable`); probe what it brings."""
    import importlib.machinery

    import bpy

    if mode == "install":
        bpy.ops.extensions.package_install_files(
            filepath=extension_zip, repo="user_default", enable_on_install=True
        )
    else:  # a later session: enable what is installed (wm.read_userpref crashes the bpy 4.2 module)
        bpy.ops.preferences.addon_enable(module=ADDON)
    addon = bpy.context.preferences.addons.get(ADDON)
    without_cmeel = [entry for entry in sys.path if "cmeel.prefix" not in entry]
    report = {
        "blender": bpy.app.version_string,
        "enabled": addon is not None,
        "preferences": type(addon.preferences).__name__ if addon else None,
        "operator": hasattr(bpy.types, "FOOTCONTACT_OT_check_solvers"),
        "pinocchio_without_cmeel_entry": bool(
            importlib.machinery.PathFinder.find_spec("pinocchio", without_cmeel)
        ),
        "site_packages": os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local", SITE_PACKAGES),
    }

    import daqp
    import osqp
    import pinocchio
    import scipy
    from scipy import linalg, sparse

    report["files"] = {module.__name__: module.__file__ for module in (pinocchio, osqp, daqp, scipy, np)}
    rng = np.random.default_rng(7)

    # Inverse dynamics equals M(q) a + h(q, v) at a random state of Pinocchio's sample humanoid.
    model = pinocchio.buildSampleModelHumanoid()
    data = model.createData()
    q = pinocchio.integrate(model, pinocchio.neutral(model), 0.3 * rng.standard_normal(model.nv))
    v, a = rng.standard_normal(model.nv), rng.standard_normal(model.nv)
    tau = pinocchio.rnea(model, data, q, v, a).copy()
    mass = np.triu(pinocchio.crba(model, data, q))
    mass = mass + np.triu(mass, 1).T
    report["rnea"] = [tau.tolist(), (mass @ a + pinocchio.nonLinearEffects(model, data, q, v)).tolist()]

    # The closest point of a box is the clipped target: min |x - c|^2 s.t. lo <= x <= hi.
    target, lo, hi = np.array([2.0, -3.0, 0.25]), -np.ones(3), np.ones(3)
    solver = osqp.OSQP()
    solver.setup(
        P=sparse.identity(3, format="csc"), q=-target, A=sparse.identity(3, format="csc"), l=lo, u=hi,
        eps_abs=1e-10, eps_rel=1e-10, verbose=False,
    )  # fmt: skip
    result = solver.solve(raise_error=False)
    report.update(osqp_status=result.info.status, osqp_x=result.x.tolist())
    report["osqp_expected"] = np.clip(target, lo, hi).tolist()
    x, _, flag, _ = daqp.solve(np.eye(3), -target, np.zeros((0, 3)), hi, lo)  # the same box as bounds
    report.update(daqp_flag=int(flag), daqp_x=np.asarray(x).tolist())

    # The LQR Riccati solution of a cart-pole-like system zeroes the Riccati residual.
    a_matrix = np.array(
        [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 20.0, 0.0]]
    )
    b_matrix = np.array([[0.0], [1.0], [0.0], [-2.0]])
    x = linalg.solve_continuous_are(a_matrix, b_matrix, np.eye(4), np.eye(1))
    residual = a_matrix.T @ x + x @ a_matrix - x @ b_matrix @ b_matrix.T @ x + np.eye(4)
    report["care_residual"] = float(np.abs(residual).max() / np.abs(x).max())

    report["check_solvers"] = sorted(bpy.ops.footcontact.check_solvers())
    bpy.ops.preferences.addon_disable(module=ADDON)
    report["operator_after_disable"] = hasattr(bpy.types, "FOOTCONTACT_OT_check_solvers")
    return report


if __name__ == "__main__":
    mode, zip_path, report_path = sys.argv[1:]
    Path(report_path).write_text(json.dumps(_inside_blender(mode, zip_path)))
