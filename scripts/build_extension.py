#!/usr/bin/env python3
"""Build the installable GuidedMotion extension zip with Blender's own extension builder, then validate it.

The package is self-contained: the add-on at its top, `core/` and `blender_ops/` under `vendor/`
(the worker backend runs `python -m core.worker` from the user's venv with that folder on its path).

    .venv/bin/python scripts/build_extension.py [--out dist] [--blender /path/to/blender]

Without --blender it runs the builder script the bpy wheel ships (bl_pkg/cli/blender_ext.py), the
same code as `blender --command extension build`.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENDORED = ("core", "blender_ops")
SKIP = shutil.ignore_patterns("__pycache__", "*.pyc", ".*", "tests")


def find_builder() -> Path:
    """blender_ext.py inside an installed bpy wheel (any Blender version folder)."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    roots = [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []
    if spec and spec.origin and not roots:
        roots = [Path(spec.origin).parent]
    for root in roots:
        hits = sorted(root.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if hits:
            return hits[-1]
    raise SystemExit("build_extension: Blender's extension builder not found: install the bpy wheel "
                     "(pip install bpy) or pass --blender /path/to/blender")


def stage(dest: Path) -> Path:
    """The package folder: manifest, licence, add-on files, vendored core + blender_ops."""
    pkg = dest / "guidedmotion"
    shutil.copytree(ROOT / "guidedmotion_addon", pkg, ignore=SKIP)
    shutil.copy2(ROOT / "blender_manifest.toml", pkg / "blender_manifest.toml")
    shutil.copy2(ROOT / "LICENSE", pkg / "LICENSE")
    for name in VENDORED:
        if not (ROOT / name / "__init__.py").is_file():
            raise SystemExit(f"build_extension: {ROOT / name} is missing; run from a full checkout")
        shutil.copytree(ROOT / name, pkg / "vendor" / name, ignore=SKIP)
    return pkg


def builder_command(blender: str | None) -> list[str]:
    if blender:
        return [blender, "--factory-startup", "--command", "extension"]
    return [sys.executable, str(find_builder())]


def build(out_dir: Path, blender: str | None = None) -> Path:
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    out_dir.mkdir(parents=True, exist_ok=True)
    zip_path = out_dir / f"{manifest['id']}-{manifest['version']}.zip"
    cmd = builder_command(blender)
    with tempfile.TemporaryDirectory(prefix="gm-ext-") as tmp:
        pkg = stage(Path(tmp))
        run(cmd + ["build", "--source-dir", str(pkg), "--output-filepath", str(zip_path)])
    run(cmd + ["validate", str(zip_path)])
    return zip_path


def run(cmd: list[str]):
    proc = subprocess.run(cmd, capture_output=True, text=True)
    sys.stdout.write(proc.stdout)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"build_extension: {' '.join(cmd[-3:])} failed (exit {proc.returncode})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "dist", help="output folder (default dist/)")
    ap.add_argument("--blender", help="a Blender binary to build with instead of the bpy wheel's builder")
    args = ap.parse_args(argv)
    print(build(args.out, args.blender))


if __name__ == "__main__":
    main()
