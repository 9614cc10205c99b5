#!/usr/bin/env bash
# The whole test suite on a fresh machine. Set-up first, each step idempotent and cached:
#   .venv         Python 3.11, torch, bpy 5.0.1 (scripts/bootstrap.sh)
#   .venv-bpy53   Python 3.13, bpy 5.3.1, no torch (scripts/bpy_env.sh 5.3; pyenv's 3.13 on a fresh machine)
#   the dataset   .cache/datasets/bandai built from ../shared/data/bandai-namco (python -m core.data build-bandai)
#   the chroot    Debian trixie's Blender 4.3.2 binary (scripts/blender_chroot.sh build; as root: installs
#                 debootstrap with apt-get; cached in /var/cache/guidedmotion/trixie)
# then pytest in .venv; tests/blender/test_bpy_versions.py runs the extension side under bpy 5.3 from there.
# With CI=true (.ci/run sets it) a failed set-up step stops here, and a real-Blender test that cannot
# run fails instead of skipping; without it those tests skip and say why.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
ci=false
[[ "${CI:-}" =~ ^(1|true|yes|TRUE|True)$ ]] && ci=true

t0=$SECONDS
bash scripts/bootstrap.sh
setup() {  # setup CMD...: one set-up step; under CI its failure ends the run
  local t=$SECONDS
  if "$@"; then echo "test.sh: $* ($((SECONDS - t)) s)" >&2; return 0; fi
  $ci && { echo "test.sh: set-up step '$*' failed; CI=true needs it (real-Blender tests may not skip)" >&2; exit 1; }
  echo "test.sh: set-up step '$*' failed; the tests that need it skip with the reason" >&2
}
setup bash scripts/bpy_env.sh 5.3
# The built Bandai-Namco dataset (real clips for the probes', alignment and rig tests); skipped when up to date.
setup env HF_HUB_OFFLINE=1 .venv/bin/python -m core.data build-bandai --src "${GM_BANDAI_SRC:-$ROOT/../shared/data/bandai-namco}" \
  --out "$ROOT/.cache/datasets/bandai"
setup bash scripts/blender_chroot.sh build
echo "test.sh: set-up done in $((SECONDS - t0)) s" >&2

export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 PYTHONHASHSEED=0
exec .venv/bin/python -m pytest -q "$@"
