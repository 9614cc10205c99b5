#!/usr/bin/env bash
# A test environment for one more Blender version beside .venv: .venv-bpyXY holds the bpy wheel of
# Blender X.Y on the Python that Blender embeds, numpy and pytest, exactly as requirements-bpyXY.lock
# says (no torch: the add-on's worker backend runs the model in .venv's Python, as for a user).
#
#   scripts/bpy_env.sh VERSION            create or refresh .venv-bpyXY (4.2, 4.5: Python 3.11; 5.3: 3.13)
#   scripts/bpy_env.sh VERSION --python   print that environment's python
#   scripts/bpy_env.sh VERSION --freeze   rewrite requirements-bpyXY.lock from the environment
#
# Idempotent: a stamp holding the lock's hash skips the install when nothing changed. bpy 5.0 is not
# here: it lives in .venv (scripts/bootstrap.sh). Exit status 3: cannot build here (no such Python).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VERSION="${1:-}"
case "$VERSION" in
  4.2|4.5) PYVER=3.11 ;;
  5.3) PYVER=3.13 ;;  # bpy 5.1+ wheels are built for Python 3.13 only
  *) echo "bpy_env: unknown Blender version '${VERSION}': use 4.2, 4.5 or 5.3 (5.0 is .venv)" >&2; exit 2 ;;
esac
TAG="${VERSION/./}"
VENV="$ROOT/.venv-bpy$TAG"
LOCK="$ROOT/requirements-bpy$TAG.lock"
STAMP="$VENV/.guidedmotion-lock.sha256"

case "${2:-}" in
  --python) echo "$VENV/bin/python"; exit 0 ;;
  --freeze)
    { echo "# Exact versions of the bpy-$TAG test environment (.venv-bpy$TAG), made by scripts/bpy_env.sh; regenerate with"
      echo "# scripts/bpy_env.sh $VERSION --freeze."
      "$VENV/bin/pip" freeze --disable-pip-version-check; } > "$LOCK.new" && mv "$LOCK.new" "$LOCK"
    exit 0 ;;
  "") ;;
  *) echo "bpy_env: unknown option $2 (expected --python or --freeze)" >&2; exit 2 ;;
esac

want="$(sha256sum "$LOCK" | cut -d' ' -f1)"
if [[ -x "$VENV/bin/python" && -f "$STAMP" && "$(cat "$STAMP")" == "$want" ]]; then
  exit 0
fi

# The interpreter: GM_PYTHON_3_13 (or _3_11), pythonX.Y on PATH, else the newest pyenv build of X.Y
# (pyenv's shims only answer for the selected versions, so look in its versions/ folder).
find_python() {
  local var="GM_PYTHON_${PYVER/./_}" c
  if [[ -n "${!var:-}" ]]; then [[ -x "${!var}" ]] && echo "${!var}"; return; fi
  if c="$(command -v "python$PYVER" 2>/dev/null)" && "$c" -c '' 2>/dev/null; then echo "$c"; return 0; fi
  local roots=("${PYENV_ROOT:-$HOME/.pyenv}")
  command -v pyenv >/dev/null && roots+=("$(pyenv root)")
  for c in $(ls -d "${roots[@]/%//versions/$PYVER}".* 2>/dev/null | sort -V -r); do
    [[ -x "$c/bin/python$PYVER" ]] && { echo "$c/bin/python$PYVER"; return 0; }
  done
  return 1
}
PY="$(find_python)" || {
  echo "bpy_env: Python $PYVER not found (bpy $VERSION needs it): install it (pyenv install $PYVER) or set GM_PYTHON_${PYVER/./_}" >&2
  exit 3
}

t0=$SECONDS
echo "bpy_env: installing bpy $VERSION into $VENV with $PY (about a minute, 1 GB, the first time)" >&2
[[ -x "$VENV/bin/python" ]] || "$PY" -m venv "$VENV"
"$VENV/bin/pip" install -q --disable-pip-version-check -r "$LOCK" 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
echo "$want" > "$STAMP"
echo "bpy_env: $VENV ready in $((SECONDS - t0)) s" >&2
