"""Build the extension zip with Blender's own builder, bundling the wheels the manifest lists.

    uv run python scripts/build_extension.py [--platform linux-x64 ...] [--split-platforms] [--out DIR]
    uv run python scripts/build_extension.py --update-manifest   # rewrite `wheels` from uv.lock
    uv run python scripts/build_extension.py --check-manifest    # fail when `wheels` is not uv.lock's

Wheels are fetched from PyPI with pip (by the exact URL and sha256 that uv.lock records) into
`wheels/`, which caches them between runs. The builder takes every wheel the manifest names, so it
runs on a staging copy whose manifest lists only the chosen platforms and their wheels.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = ROOT / "blender_manifest.toml"
LOCK = ROOT / "uv.lock"
WHEELS = ROOT / "wheels"
PROJECT = "foot-contact-physics"

# Runtime dependencies (in uv.lock) the extension does not bundle, and why.
NOT_BUNDLED = {
    "numpy": "Blender ships its own numpy",
    "cmeel": "pin's build tool; addon/dependencies.py does what its cmeel.pth does",
    "setuptools": "osqp needs it only to compile generated code (osqp.codegen)",
    "joblib": "osqp needs it only for its PyTorch layers (osqp.nn)",
}

# Wheel platform tags each Blender platform runs. Linux: glibc only, Blender is not built on musl.
PLATFORM_TAGS = {
    "linux-x64": re.compile(r"manylinux\w*_x86_64"),
    "linux-arm64": re.compile(r"manylinux\w*_aarch64"),
    "macos-x64": re.compile(r"macosx_\d+_\d+_(x86_64|universal2)"),
    "macos-arm64": re.compile(r"macosx_\d+_\d+_(arm64|universal2)"),
    "windows-x64": re.compile(r"win_amd64"),
    "windows-arm64": re.compile(r"win_arm64"),
}
# Oldest glibc of the legacy manylinux names, to rank them with manylinux_X_Y.
LEGACY_GLIBC = {"manylinux1": (2, 5), "manylinux2010": (2, 12), "manylinux2014": (2, 17)}
PYTHON = (3, 11)


@dataclass(frozen=True)
class Wheel:
    """One wheel file of uv.lock, with the tags its filename carries."""

    package: str
    filename: str
    url: str
    sha256: str
    build: int
    python: frozenset[str]
    abi: frozenset[str]
    platform: frozenset[str]

    @classmethod
    def from_lock(cls, package: str, entry: dict) -> Wheel:
        filename = entry["url"].rsplit("/", 1)[1]
        parts = filename.removesuffix(".whl").split("-")
        build = int(re.match(r"\d*", parts[2]).group() or 0) if len(parts) == 6 else 0
        python, abi, platform = (frozenset(part.split(".")) for part in parts[-3:])
        sha256 = entry["hash"].removeprefix("sha256:")
        return cls(package, filename, entry["url"], sha256, build, python, abi, platform)

    def runs_on(self, platform: str) -> bool:
        """True if this wheel installs on the Blender `platform` (e.g. "linux-x64")."""
        return "any" in self.platform or any(PLATFORM_TAGS[platform].fullmatch(tag) for tag in self.platform)

    def python_rank(self) -> int | None:
        """How specific the wheel is to CPython 3.11 (higher is more), None if it does not run on it."""
        cp = f"cp{PYTHON[0]}{PYTHON[1]}"
        if cp in self.python and cp in self.abi:
            return 2
        stable = [int(tag[3:]) for tag in self.python if re.fullmatch(r"cp3\d+", tag)]
        if "abi3" in self.abi and any(minor <= PYTHON[1] for minor in stable):
            return 1
        if "none" in self.abi and self.python & {"py3", f"py{PYTHON[0]}{PYTHON[1]}"}:
            return 0
        return None

    def oldest_system(self) -> tuple[int, ...]:
        """The oldest glibc or macOS version the wheel asks for."""
        versions = []
        for tag in self.platform:
            if match := re.match(r"(?:manylinux|macosx)_(\d+)_(\d+)_", tag):
                versions.append((int(match[1]), int(match[2])))
            elif (legacy := tag.split("_")[0]) in LEGACY_GLIBC:
                versions.append(LEGACY_GLIBC[legacy])
        return min(versions, default=())


def lock_packages() -> dict[str, dict]:
    """uv.lock's packages by name (bpy, locked twice, only for its dependency groups, is left out)."""
    packages = tomllib.loads(LOCK.read_text())["package"]
    return {package["name"]: package for package in packages if package["name"] != "bpy"}


def bundled_packages(packages: dict[str, dict]) -> list[str]:
    """The project's runtime dependencies, all the way down, less NOT_BUNDLED."""
    found: set[str] = set()
    pending = [dep["name"] for dep in packages[PROJECT].get("dependencies", [])]
    while pending:
        name = pending.pop()
        if name in found or name in NOT_BUNDLED:
            continue
        found.add(name)
        pending += [dep["name"] for dep in packages[name].get("dependencies", [])]
    return sorted(found)


def lock_wheels(packages: dict[str, dict]) -> dict[str, Wheel]:
    """Every wheel of uv.lock by filename."""
    wheels = {}
    for name, package in packages.items():
        for entry in package.get("wheels", []):
            wheel = Wheel.from_lock(name, entry)
            wheels[wheel.filename] = wheel
    return wheels


def best_wheel(candidates: list[Wheel], platform: str) -> Wheel | None:
    """The wheel pip would take for Blender's Python on `platform`, on the oldest system it can."""
    usable = [w for w in candidates if w.runs_on(platform) and w.python_rank() is not None]
    return max(
        usable,
        key=lambda w: (
            w.build,
            w.python_rank(),
            "universal2" not in w.platform,
            [-v for v in w.oldest_system()],
        ),
        default=None,
    )


def manifest_wheels_from_lock(platforms: list[str]) -> list[str]:
    """The manifest's `wheels`: one wheel per bundled package and platform, as uv.lock has them."""
    packages = lock_packages()
    wheels = list(lock_wheels(packages).values())
    chosen, missing = set(), []
    for name in bundled_packages(packages):
        for platform in platforms:
            wheel = best_wheel([w for w in wheels if w.package == name], platform)
            if wheel is None:
                missing.append(f"{name} on {platform}")
            else:
                chosen.add(wheel.filename)
    if missing:
        sys.exit("uv.lock has no wheel for: " + ", ".join(missing))
    return [f"./wheels/{filename}" for filename in sorted(chosen)]


def manifest_with(text: str, platforms: list[str], wheels: list[str]) -> str:
    """The manifest text with its `platforms` and `wheels` replaced."""
    listed = "".join(f'  "{wheel}",\n' for wheel in wheels)
    text = re.sub(r"(?ms)^wheels = \[.*?^\]", lambda _: f"wheels = [\n{listed}]", text, count=1)
    names = ", ".join(f'"{platform}"' for platform in platforms)
    return re.sub(r"(?m)^platforms = \[.*\]$", lambda _: f"platforms = [{names}]", text, count=1)


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as file:
        while chunk := file.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()


def pip_command() -> list[str]:
    """A pip to run: this interpreter's, else that of the Python it was made from (uv's venvs have none)."""
    for python in dict.fromkeys(
        [sys.executable, getattr(sys, "_base_executable", ""), shutil.which("python3.11")]
    ):
        if python and subprocess.run([python, "-m", "pip", "--version"], capture_output=True).returncode == 0:
            return [python, "-m", "pip"]
    sys.exit("pip is needed to download the wheels: install it (python3.11 -m ensurepip) and rerun")


def fetch(wheels: list[Wheel], platform: str) -> None:
    """Download the wheels missing from WHEELS with pip, checked against uv.lock's sha256."""
    missing = [
        w for w in wheels if not (WHEELS / w.filename).exists() or sha256(WHEELS / w.filename) != w.sha256
    ]
    if not missing:
        return
    WHEELS.mkdir(exist_ok=True)
    for wheel in missing:
        (WHEELS / wheel.filename).unlink(missing_ok=True)
    # pip checks a URL's wheel against the target interpreter, so name the tags of these wheels.
    tags = sorted({tag for w in missing for tag in w.platform} - {"any"})
    with tempfile.NamedTemporaryFile("w", suffix=".txt") as requirements:
        requirements.writelines(f"{w.package} @ {w.url} --hash=sha256:{w.sha256}\n" for w in missing)
        requirements.flush()
        command = [
            *pip_command(), "download", "--quiet", "--no-deps", "--only-binary=:all:", "--dest", str(WHEELS),
            "--python-version", f"{PYTHON[0]}.{PYTHON[1]}", "--implementation", "cp",
            "--abi", f"cp{PYTHON[0]}{PYTHON[1]}", "--abi", "abi3", "--abi", "none",
            *(arg for tag in tags for arg in ("--platform", tag)),
            "-r", requirements.name,
        ]  # fmt: skip
        print(f"fetching {len(missing)} wheel(s) for {platform}")
        subprocess.run(command, check=True)


def builder() -> tuple[Path, ModuleType]:
    """Blender's extension builder (blender_ext.py) from the installed bpy: its path and the module."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        sys.exit("bpy is not installed: run this with `uv run python`")
    bpy_dir = Path(spec.submodule_search_locations[0])
    found = sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        sys.exit(f"blender_ext.py not found under {bpy_dir}")
    module_spec = importlib.util.spec_from_file_location("blender_ext", found[-1])
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return found[-1], module


def run_builder(path: Path, *args: str) -> None:
    subprocess.run([sys.executable, str(path), *args], check=True)


def copy_sources(dest: Path, exclude: list[str], blender_ext: ModuleType) -> None:
    """Copy what the builder would take from the source tree, judged by the builder's own matcher."""
    excluded = blender_ext.PathPatternMatch(exclude)

    def ignore(directory: str, names: list[str]) -> list[str]:
        relative = Path(directory).relative_to(ROOT)
        skipped = []
        for name in names:
            path = (relative / name).as_posix() + (
                "/" if os.path.isdir(os.path.join(directory, name)) else ""
            )
            if excluded.test_path(path) or path == MANIFEST.name:
                skipped.append(name)
        return skipped

    shutil.copytree(ROOT, dest, ignore=ignore, symlinks=True, dirs_exist_ok=True)


def stage(dest: Path, platforms: list[str], wheels: list[Wheel], blender_ext: ModuleType) -> None:
    """Fill `dest` with the sources, the chosen wheels and a manifest naming only those."""
    text = MANIFEST.read_text()
    copy_sources(dest, tomllib.loads(text)["build"]["paths_exclude_pattern"], blender_ext)
    (dest / "wheels").mkdir()
    for wheel in wheels:
        try:
            os.link(WHEELS / wheel.filename, dest / "wheels" / wheel.filename)
        except OSError:  # another file system
            shutil.copy2(WHEELS / wheel.filename, dest / "wheels" / wheel.filename)
    wheel_paths = [f"./wheels/{w.filename}" for w in wheels]
    (dest / MANIFEST.name).write_text(manifest_with(text, platforms, wheel_paths))


def check_zip(path: Path) -> None:
    """Fail unless every wheel the zip's manifest names is inside the zip."""
    with zipfile.ZipFile(path) as archive:
        manifest = tomllib.loads(archive.read(MANIFEST.name).decode())
        wheels = manifest.get("build", {}).get("generated", {}).get("wheels", manifest.get("wheels", []))
        absent = [w for w in wheels if w.removeprefix("./") not in archive.NameToInfo]
    if absent:
        sys.exit(f"{path} lacks the wheels its manifest names: {absent}")


def build(platforms: list[str], split: bool, out: Path) -> list[Path]:
    """Fetch, stage, build and validate; returns the zip(s)."""
    manifest = tomllib.loads(MANIFEST.read_text())
    unknown = sorted(set(platforms) - set(manifest["platforms"]))
    if unknown:
        sys.exit(f"not a platform of the manifest: {unknown} (it has {manifest['platforms']})")
    locked = lock_wheels(lock_packages())
    stale = [path for path in manifest["wheels"] if path.removeprefix("./wheels/") not in locked]
    if stale:
        sys.exit(f"manifest wheels not in uv.lock: {stale}; run with --update-manifest")
    wheels = [locked[path.removeprefix("./wheels/")] for path in manifest["wheels"]]
    chosen = []
    for platform in platforms:
        for_platform = [w for w in wheels if w.runs_on(platform)]
        fetch(for_platform, platform)
        chosen += [w for w in for_platform if w not in chosen]

    builder_path, blender_ext = builder()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="foot_contact_physics-") as staging:
        stage(Path(staging), platforms, chosen, blender_ext)
        split_args = ["--split-platforms"] if split else []
        run_builder(builder_path, "build", "--source-dir", staging, "--output-dir", str(out), *split_args)

    stem = f"{manifest['id']}-{manifest['version']}"
    names = [f"{stem}-{p.replace('-', '_')}.zip" for p in platforms] if split else [f"{stem}.zip"]
    zips = [out / name for name in names]
    for path in zips:
        run_builder(builder_path, "validate", str(path))
        check_zip(path)
    return zips


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--platform", action="append", dest="platforms", help="Blender platform (default linux-x64)"
    )
    parser.add_argument("--split-platforms", action="store_true", help="one zip per platform")
    parser.add_argument("--out", type=Path, default=ROOT / "dist", help="output folder (default dist/)")
    parser.add_argument(
        "--update-manifest", action="store_true", help="rewrite the manifest's wheels from uv.lock"
    )
    parser.add_argument(
        "--check-manifest", action="store_true", help="fail if the manifest's wheels are stale"
    )
    args = parser.parse_args()

    text = MANIFEST.read_text()
    platforms = tomllib.loads(text)["platforms"]
    if args.update_manifest or args.check_manifest:
        expected = manifest_with(text, platforms, manifest_wheels_from_lock(platforms))
        if args.update_manifest:
            MANIFEST.write_text(expected)
            print(f"updated {MANIFEST}")
        elif expected != text:
            sys.exit(f"{MANIFEST.name}: wheels differ from uv.lock; run with --update-manifest")
        return
    for path in build(args.platforms or ["linux-x64"], args.split_platforms, args.out):
        print(f"built {path.resolve()} ({path.stat().st_size / 1e6:.0f} MB)")


if __name__ == "__main__":
    main()
