#!/usr/bin/env bash
# The extension side (tests/blender_ops/, tests/addon/, other bpy tests) under another
# Blender version's bpy wheel, each in its own environment (scripts/bpy_env.sh), against the model that the
# add-on's worker backend serves from .venv's Python (no torch in those environments, as in a user's
# Blender). bpy 5.0 runs in .venv itself (scripts/test.sh); CI runs 5.3 through
# tests/blender/test_bpy_versions.py; 4.2 and 4.5 are run by hand and recorded in docs/BLENDER_VERSIONS.md.
#
#   scripts/test_bpy.sh VERSION... [-- PYTEST ARGS]      e.g.  scripts/test_bpy.sh 4.2 4.5
#   scripts/test_bpy.sh 5.3 -- tests/addon/test_panel.py  (test paths replace the default set)
#
# Ends with one line per version: "test_bpy: bpy 4.5.17 (Python 3.11.7): 97 passed, 3 deselected in 301 s".
# Exit status: 1 when a run failed, 3 when an environment cannot be made here (no such Python), else 0.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
versions=()
while [[ $# -gt 0 && "$1" != "--" ]]; do versions+=("$1"); shift; done
[[ "${1:-}" == "--" ]] && shift
[[ ${#versions[@]} -gt 0 ]] || { sed -n '2,12p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 2; }

bash scripts/bootstrap.sh  # .venv: the worker's Python (torch + core)
# The extension side: tests/blender_ops/ and tests/addon/ and any other test module that needs bpy as a
# whole; not the real-binary ones (tests/blender/: they drive the chroot's Blender from .venv), nor the
# three blender_ops files on the model's side of the backends (core.worker and its client, the two
# backends' parity, blender_ops' import graph), which run from .venv only.
model_side=(tests/blender_ops/test_worker.py tests/blender_ops/test_backend_interface.py
            tests/blender_ops/test_backend_imports.py tests/blender_ops/test_backend_long_takes.py)
files=()
for f in tests/*/test_*.py tests/test_*.py; do
  grep -q 'mark\.blender_binary' "$f" && continue
  [[ " ${model_side[*]} " == *" $f "* ]] && continue
  case "$f" in
    tests/blender_ops/*|tests/addon/*) files+=("$f") ;;
    tests/blender/*) ;;
    *) grep -qE '^(bpy = )?pytest\.importorskip\("bpy"\)' "$f" && files+=("$f") ;;  # bpy module-wide
  esac
done
for a in "$@"; do [[ "$a" == tests/* ]] && files=(); done  # test paths after -- replace the default set
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 PYTHONHASHSEED=0
export GM_WORKER_PYTHON="${GM_WORKER_PYTHON:-${GM_VENV:-$ROOT/.venv}/bin/python}"

rc=0 summary=()
for v in "${versions[@]}"; do
  t0=$SECONDS
  set +e; bash scripts/bpy_env.sh "$v"; code=$?; set -e
  if [[ $code -ne 0 ]]; then
    summary+=("test_bpy: bpy $v: environment not made (scripts/bpy_env.sh $v: exit $code)")
    if [[ $code -ne 3 ]]; then rc=1; elif [[ $rc -eq 0 ]]; then rc=3; fi
    continue
  fi
  py="$(bash scripts/bpy_env.sh "$v" --python)"
  what="$("$py" -c 'import sys; from importlib.metadata import version; print("bpy", version("bpy"), "(Python", sys.version.split()[0] + ")")')"
  setup=$((SECONDS - t0)); t0=$SECONDS
  echo "test_bpy: running $what, the worker's Python: $GM_WORKER_PYTHON" >&2
  log="$(mktemp)"
  set +e
  PYTHONPATH="$ROOT" "$py" -m pytest -q -p no:cacheprovider "${files[@]}" "$@" 2>&1 | tee "$log"
  code=${PIPESTATUS[0]}
  set -e
  last="$(grep -E '^=*[ ]*[0-9]+ (passed|failed|error|skipped|deselected)' "$log" | tail -1 | sed -E 's/^=+ //; s/ =+$//; s/ in [0-9.]+s.*//')"
  rm -f "$log"
  summary+=("test_bpy: $what: ${last:-no summary (exit $code)} in $((SECONDS - t0)) s (set-up $setup s)")
  [[ $code -eq 0 ]] || rc=1
done
printf '%s\n' "${summary[@]}"
exit $rc
