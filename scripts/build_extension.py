#!/usr/bin/env python3
"""Build the installable GuidedMotion extension zip with Blender's own extension builder, then validate it.

The zip holds everything but the runtime (Python + torch): the add-on at its top, `core/` and
`blender_ops/` as subpackages of the extension, and the default model in `models/default/` (its
LICENSE included), where `blender_ops.backend_base.default_model_dir()` finds it:

    guidedmotion/__init__.py, panels.py, ...     the add-on (guidedmotion_addon/)
    guidedmotion/blender_ops/                    imported as bl_ext.<repo>.guidedmotion.blender_ops
    guidedmotion/core/                           ...guidedmotion.core; the worker runs `-m core.worker` here
    guidedmotion/models/default/                 config.json, *.safetensors, LICENSE, ...

In the checkout `core` and `blender_ops` are top-level packages and import each other absolutely; the
staged copy gets those imports rewritten into relative ones, so that inside Blender nothing of ours is
a top-level module and nothing is added to sys.path (Blender's "Policy violation" warnings). The
build fails when the staged tree still has an absolute import of ours (check_staged).

    .venv/bin/python scripts/build_extension.py [--out dist] [--blender /path/to/blender]

Without --blender it runs the builder script the bpy wheel ships (bl_pkg/cli/blender_ext.py), the
same code as `blender --command extension build`.
"""
from __future__ import annotations

import argparse
import ast
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path, PurePosixPath

ROOT = Path(__file__).resolve().parents[1]
OURS = ("core", "blender_ops")  # top-level packages in the checkout, subpackages of the extension in the zip
# Training, evaluation and dataset building need the datasets and the checkout; neither the add-on nor
# the worker imports them (check_staged fails the build if a shipped module does). The batch script runs
# from a checkout, with blender_ops and core top-level.
LEFT_OUT = ("core/train", "core/eval", "core/data", "blender_ops/batch.py")
MODEL = ROOT / "models" / "default"
MODEL_REQUIRED = ("config.json", "LICENSE")
MAX_ZIP_BYTES = 100 * 1000 * 1000
SKIP = ("__pycache__", "*.pyc", ".*", "tests")


class BuildError(SystemExit):
    def __init__(self, message: str):
        super().__init__(f"build_extension: {message}")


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
    raise BuildError("Blender's extension builder not found: install the bpy wheel (pip install bpy) "
                     "or pass --blender /path/to/blender")


# ------------------------------------------------------------------------------------- imports

def _is_ours(module: str | None) -> bool:
    return bool(module) and module.split(".")[0] in OURS


def relative_module(module: str, package: tuple[str, ...]) -> str:
    """`module` (absolute, one of ours) as seen from a module of the staged `package` (its folder's
    parts below the extension root): relative to its own top package when it imports from it (core
    stays importable top-level, as the worker runs it), else relative to the extension root."""
    top, _, rest = module.partition(".")
    if package and package[0] == top:
        return "." * len(package) + rest
    return "." * (len(package) + 1) + module


def rewrite_imports(source: str, rel: PurePosixPath) -> str:
    """`source` of the staged file `rel` (relative to the extension root) with every `from core...` /
    `from blender_ops...` import made relative; line numbers stay as they were."""
    package = tuple(rel.parent.parts)
    edits: dict[int, list[tuple[int, str, str]]] = {}
    for node in ast.walk(ast.parse(source, str(rel))):
        if isinstance(node, ast.Import) and any(_is_ours(a.name) for a in node.names):
            name = next(a.name for a in node.names if _is_ours(a.name))
            parent, _, leaf = name.rpartition(".")
            hint = f"`from {parent} import {leaf}`" if parent else f"`from {name} import ...`"
            raise BuildError(f"{rel}:{node.lineno}: `import {name}` cannot be made relative for the zip; "
                             f"write it as {hint}")
        if isinstance(node, ast.ImportFrom) and node.level == 0 and _is_ours(node.module):
            edits.setdefault(node.lineno, []).append((node.col_offset, node.module,
                                                      relative_module(node.module, package)))
    if not edits:
        return source
    lines = source.splitlines(keepends=True)
    for lineno, items in edits.items():
        raw = lines[lineno - 1].encode("utf-8")  # col_offset counts UTF-8 bytes
        for col, module, new in sorted(items, reverse=True):
            m = re.compile(rb"from\s+" + re.escape(module.encode()) + rb"(?![\w.])").match(raw, col)
            if m is None:
                raise BuildError(f"{rel}:{lineno}: cannot rewrite the import of {module}; write it as "
                                 f"`from {module} import ...` with the module name on the `from` line")
            raw = raw[:col] + b"from " + new.encode() + raw[m.end():]
        lines[lineno - 1] = raw.decode("utf-8")
    return "".join(lines)


def _module_exists(root: Path, parts: tuple[str, ...]) -> bool:
    path = root.joinpath(*parts)
    return (path / "__init__.py").is_file() or path.with_suffix(".py").is_file()


def _sys_path_changes(tree: ast.AST) -> list[int]:
    """Lines that change sys.path: sys.path.insert/append/extend/... calls, assignments to it."""
    def is_sys_path(n):
        return (isinstance(n, ast.Attribute) and n.attr == "path" and isinstance(n.value, ast.Name)
                and n.value.id == "sys")

    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and is_sys_path(node.func.value)
                and node.func.attr in ("insert", "append", "extend", "remove", "pop", "clear")):
            found.append(node.lineno)
        elif isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if is_sys_path(t) or (isinstance(t, ast.Subscript) and is_sys_path(t.value)):
                    found.append(node.lineno)
    return found


def check_staged(pkg: Path) -> list[str]:
    """What in the staged extension `pkg` would break inside Blender or draw a policy warning: an
    absolute import of ours (a top-level `core` / `blender_ops`), a relative import that does not
    resolve in the staged tree, core importing outside itself, a string import of ours, a change of
    sys.path, or a top-level name that shadows the standard library on the worker's PYTHONPATH."""
    problems = []
    for path in sorted(pkg.rglob("*.py")):
        rel = path.relative_to(pkg)
        package = tuple(rel.parent.parts)
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"), str(rel))
        except SyntaxError as exc:
            problems.append(f"{rel}:{exc.lineno}: does not parse: {exc.msg}")
            continue
        for node in ast.walk(tree):
            where = f"{rel}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.Import):
                problems += [f"{where}: absolute `import {a.name}`" for a in node.names if _is_ours(a.name)]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                if _is_ours(node.module):
                    problems.append(f"{where}: absolute `from {node.module} import`")
            elif isinstance(node, ast.ImportFrom):
                if node.level - 1 > len(package):
                    problems.append(f"{where}: relative import above the extension root")
                    continue
                base = package[:len(package) - (node.level - 1)]
                if package[:1] == ("core",) and base[:1] != ("core",):
                    problems.append(f"{where}: core imports from outside core (the worker runs core top-level)")
                target = base + tuple(node.module.split(".") if node.module else ())
                if not _module_exists(pkg, target):
                    problems.append(f"{where}: `{'.' * node.level}{node.module or ''}` is not in the zip "
                                    f"({'/'.join(target) or '.'}: left out or missing)")
            elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
                  and isinstance(node.args[0].value, str) and _is_ours(node.args[0].value)
                  and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("import_module", "__import__")):
                problems.append(f"{where}: imports {node.args[0].value!r} by name (top-level inside Blender)")
        problems += [f"{rel}:{n}: changes sys.path" for n in _sys_path_changes(tree)]
    # The worker has the extension folder on its PYTHONPATH, ahead of the standard library.
    for entry in sorted(pkg.iterdir()):
        name = entry.stem if entry.suffix == ".py" else entry.name
        if name in sys.stdlib_module_names:
            problems.append(f"{entry.name}: shadows the standard library's {name} in the worker")
    return problems


# --------------------------------------------------------------------------------------- staging

def _ignore():
    """shutil.copytree's ignore for the checkout's packages: SKIP everywhere, LEFT_OUT by path."""
    patterns = shutil.ignore_patterns(*SKIP)

    def ignore(folder, names):
        rel = Path(folder).relative_to(ROOT)
        left = {n for n in names if (rel / n).as_posix() in LEFT_OUT}
        return set(patterns(folder, names)) | left

    return ignore


def stage(dest: Path) -> Path:
    """The package folder: manifest, licence, add-on files, core + blender_ops as subpackages with
    relative imports, and the default model. Fails (BuildError) on anything check_staged finds."""
    pkg = dest / "guidedmotion"
    shutil.copytree(ROOT / "guidedmotion_addon", pkg, ignore=shutil.ignore_patterns(*SKIP))
    shutil.copy2(ROOT / "blender_manifest.toml", pkg / "blender_manifest.toml")
    shutil.copy2(ROOT / "LICENSE", pkg / "LICENSE")
    for name in OURS:
        if not (ROOT / name / "__init__.py").is_file():
            raise BuildError(f"{ROOT / name} is missing; run from a full checkout")
        if (pkg / name).exists():
            raise BuildError(f"guidedmotion_addon/{name} would clash with the {name} package in the zip; rename it")
        shutil.copytree(ROOT / name, pkg / name, ignore=_ignore())
    for path in sorted(pkg.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        new = rewrite_imports(text, PurePosixPath(path.relative_to(pkg).as_posix()))
        if new != text:
            path.write_text(new, encoding="utf-8")
    missing = [f for f in MODEL_REQUIRED if not (MODEL / f).is_file()]
    if missing:
        raise BuildError(f"the default model {MODEL} lacks {', '.join(missing)}; the zip ships it with its "
                         "licence: restore models/default from the repository (git restore models/default)")
    shutil.copytree(MODEL, pkg / "models" / "default", ignore=shutil.ignore_patterns(*SKIP))
    problems = check_staged(pkg)
    if problems:
        raise BuildError("the staged extension would break in Blender or draw a policy warning:\n  "
                         + "\n  ".join(problems))
    return pkg


# ---------------------------------------------------------------------------------------- build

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
    size = zip_path.stat().st_size
    print(f"build_extension: {zip_path.name}: {size / 1e6:.1f} MB")
    if size > MAX_ZIP_BYTES:
        raise BuildError(f"{zip_path} is {size / 1e6:.1f} MB, over the {MAX_ZIP_BYTES / 1e6:.0f} MB limit for "
                         "the zip: make the default model smaller (fp16 weights) or leave files out (LEFT_OUT)")
    return zip_path


def run(cmd: list[str]):
    proc = subprocess.run(cmd, capture_output=True, text=True)
    sys.stdout.write(proc.stdout)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise BuildError(f"{' '.join(cmd[-3:])} failed (exit {proc.returncode})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "dist", help="output folder (default dist/)")
    ap.add_argument("--blender", help="a Blender binary to build with instead of the bpy wheel's builder")
    args = ap.parse_args(argv)
    print(build(args.out, args.blender))


if __name__ == "__main__":
    main()
