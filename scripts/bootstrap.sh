#!/usr/bin/env bash
# Creates (or refreshes) the project's virtual environment in .venv from requirements.lock.
# Idempotent: a stamp holding the lock file's hash skips the install when nothing changed.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${GM_VENV:-$ROOT/.venv}"
PY="${GM_PYTHON:-python3.11}"
LOCK="$ROOT/requirements.lock"
STAMP="$VENV/.guidedmotion-lock.sha256"
want="$(sha256sum "$LOCK" | cut -d' ' -f1)"

if [[ "${1:-}" == "--freeze" ]]; then
  "$VENV/bin/pip" freeze --exclude-editable | grep -v '^-e' > "$LOCK.new" && mv "$LOCK.new" "$LOCK"; exit 0
fi
if [[ -x "$VENV/bin/python" && -f "$STAMP" && "$(cat "$STAMP")" == "$want" ]]; then
  exit 0
fi
command -v "$PY" >/dev/null || { echo "bootstrap: $PY not found; Python 3.11 is needed (Blender 4.2-5.0 run 3.11)" >&2; exit 1; }
echo "bootstrap: installing the environment into $VENV (a few minutes the first time)" >&2
[[ -x "$VENV/bin/python" ]] || "$PY" -m venv "$VENV"
# torch 2.13.0 is the CPU build lying on this machine's disk; a plain 'torch' would pull a CUDA build.
"$VENV/bin/pip" install -q --disable-pip-version-check -r "$LOCK" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
"$VENV/bin/pip" install -q --disable-pip-version-check --no-deps -e "$ROOT" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
echo "$want" > "$STAMP"
