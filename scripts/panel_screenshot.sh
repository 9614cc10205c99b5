#!/usr/bin/env bash
# docs/panel.png: the real Blender window (Debian trixie's 4.3.2 in scripts/blender_chroot.sh's chroot)
# under Xvfb, with the GuidedMotion extension installed from its built zip, a parsed prompt's actions
# and λ sliders, and one take generated through the worker backend.
#
#   scripts/panel_screenshot.sh [OUT.png]       (default docs/panel.png; needs root, Xvfb, xwd)
#
# The model: models/default when it is there, else a random-weight "tiny" model (GM_MODEL=DIR picks one).
# Also a check of `blender --command extension install-file` (exit 1 when the install fails).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="$(realpath -m "${1:-$ROOT/docs/panel.png}")"
PY="$ROOT/.venv/bin/python"
DISPLAY_NUM="${GM_DISPLAY:-:93}"
command -v Xvfb >/dev/null || { echo "panel_screenshot: Xvfb missing: apt-get install xvfb" >&2; exit 3; }
command -v xwd >/dev/null || { echo "panel_screenshot: xwd missing: apt-get install x11-apps" >&2; exit 3; }
cd "$ROOT"

T="$(mktemp -d /tmp/gm-panel.XXXXXX)"
XVFB_PID=""
BLENDER_PID=""
cleanup() {
  [[ -n "$BLENDER_PID" ]] && kill "$BLENDER_PID" 2>/dev/null || true
  [[ -n "$XVFB_PID" ]] && kill "$XVFB_PID" 2>/dev/null || true
  rm -rf "$T"
}
trap cleanup EXIT

"$PY" scripts/build_extension.py --out "$T/dist" >/dev/null
ZIP="$(ls "$T"/dist/guidedmotion-*.zip)"
MODEL="${GM_MODEL:-$ROOT/models/default}"
if [[ ! -f "$MODEL/config.json" ]]; then
  MODEL="$T/model"
  "$PY" -c "import sys; from core.models import save_random_model; save_random_model(sys.argv[1], preset='tiny')" "$MODEL"
fi

CH=(bash "$ROOT/scripts/blender_chroot.sh" run --bind "$T" --bind /tmp/.X11-unix --)
USERDIR=(env BLENDER_USER_RESOURCES="$T/user")
echo "panel_screenshot: blender --command extension install-file $ZIP" >&2
"${CH[@]}" "${USERDIR[@]}" blender --command extension install-file -r user_default -e "$ZIP"
"${CH[@]}" "${USERDIR[@]}" blender -b --python-expr \
  "import bpy; bpy.context.preferences.view.show_splash = False; bpy.ops.wm.save_userpref()" >/dev/null

Xvfb "$DISPLAY_NUM" -screen 0 1920x1080x24 -nolisten tcp >"$T/xvfb.log" 2>&1 &
XVFB_PID=$!
sleep 2
"${CH[@]}" "${USERDIR[@]}" DISPLAY="$DISPLAY_NUM" blender --python "$ROOT/scripts/panel_screenshot_scene.py" -- \
  --model "$MODEL" --python "$PY" --signal "$T" >"$T/blender.log" 2>&1 &
BLENDER_PID=$!

for _ in $(seq 420); do
  [[ -f "$T/ready" || -f "$T/failed" ]] && break
  kill -0 "$BLENDER_PID" 2>/dev/null || break
  sleep 1
done
if [[ ! -f "$T/ready" ]]; then
  echo "panel_screenshot: Blender did not get the panel ready: $(cat "$T/failed" 2>/dev/null || echo 'timed out')" >&2
  tail -20 "$T/blender.log" >&2
  exit 1
fi
sleep 3  # let the last redraw land
xwd -root -display "$DISPLAY_NUM" -silent -out "$T/screen.xwd"
touch "$T/done"
wait "$BLENDER_PID" || true
BLENDER_PID=""
"$PY" scripts/xwd_to_png.py "$T/screen.xwd" "$OUT"
echo "panel_screenshot: timings $(tr -d '\n' <"$T/stats.json")"
