#!/usr/bin/env bash
# The Blender-side tests on the oldest supported bpy (4.2 LTS: legacy action.fcurves), in a venv of
# their own (.venv-bpy42; bpy 4.2 and 5.0 cannot share one). CI runs bpy 5.0.1 and the real Blender
# 4.3.2 binary; this is the once-recorded run for 4.2 (result in docs/BLENDER_VERSIONS.md).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv-bpy42"
[[ -x "$VENV/bin/python" ]] || python3.11 -m venv "$VENV"
"$VENV/bin/pip" install -q "bpy==4.2.0" "numpy==1.26.4" "pytest==9.2.0" 2> >(grep -v "is ignored" >&2)
cd "$ROOT"
PYTHONPATH="$ROOT" exec "$VENV/bin/python" -m pytest -q -p no:cacheprovider tests/test_blender_ops_keyframes.py \
    tests/test_blender_ops_armature.py tests/test_blender_ops_retarget.py tests/test_blender_ops_export.py "$@"
