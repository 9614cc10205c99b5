#!/usr/bin/env bash
# A real Blender binary for tests on a machine without one: Debian trixie's `blender` (4.3.2) inside a
# debootstrap chroot, built once and cached outside the repo (default /var/cache/guidedmotion/trixie).
#
#   scripts/blender_chroot.sh build                 build the chroot unless a finished one is cached
#   scripts/blender_chroot.sh run [--bind DIR]... [--bind-ro DIR]... -- CMD [ARGS...]
#                                                   run CMD inside it (e.g. `blender -b ...`), with the repo,
#                                                   its .venv, the Python the venv links to, ../shared and
#                                                   every --bind DIR (--bind-ro: read-only) mounted at their
#                                                   own paths
#   scripts/blender_chroot.sh path                  print the chroot folder
#   scripts/blender_chroot.sh unmount               remove any mount left below the chroot (after a kill -9)
#   scripts/blender_chroot.sh remove                unmount, then delete the cached chroot
#
# Needs root and a Debian mirror (GM_DEBIAN_MIRROR); `build` installs debootstrap with apt-get when it
# is missing. Exit status 3 means "cannot build here" (not root, no debootstrap and no apt-get): tests
# skip on it, or fail with CI=true.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CHROOT="${GM_CHROOT:-/var/cache/guidedmotion/trixie}"
MIRROR="${GM_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
READY="$CHROOT/.guidedmotion-ready"
# python3-numpy: Blender's FBX/glTF exporters and blender_ops need it (Debian only recommends it).
PACKAGES="blender python3-numpy"
LOCK="$CHROOT.lock"

die() { echo "blender_chroot: $*" >&2; exit "${2:-1}"; }

# Mount points below $CHROOT, deepest first, read from the kernel (the truth after a crash).
mounts_below() {
  awk -v c="$CHROOT/" '{ gsub(/\\040/, " ", $2); if (index($2 "/", c) == 1) print $2 }' /proc/self/mounts | sort -r
}

unmount_all() {
  local m
  for m in $(mounts_below); do
    umount "$m" 2>/dev/null || umount -l "$m" || echo "blender_chroot: could not unmount $m" >&2
  done
}

need_root() {
  [[ "$(id -u)" == 0 ]] || die "needs root (debootstrap, chroot and mount --bind)" 3
}

build() {
  need_root
  if [[ -f "$READY" ]]; then
    grep -qxF "packages: $PACKAGES" "$READY" || install_into "$CHROOT" "$READY"
    echo "blender_chroot: reusing $CHROOT ($(head -1 "$READY"))"
    return 0
  fi
  command -v debootstrap >/dev/null || install_debootstrap
  local t0=$SECONDS tmp="$CHROOT.partial"
  mkdir -p "$(dirname "$CHROOT")"
  # A half-built tree from an interrupted run: make sure nothing is mounted in it before deleting.
  if [[ -d "$tmp" ]]; then
    CHROOT="$tmp" unmount_all
    [[ -z "$(CHROOT="$tmp" mounts_below)" ]] || die "mounts remain below $tmp; not deleting it"
    rm -rf "$tmp"
  fi
  echo "blender_chroot: debootstrap trixie into $tmp (mirror $MIRROR)" >&2
  debootstrap --variant=minbase --components=main trixie "$tmp" "$MIRROR" >"$tmp.log" 2>&1 \
    || { tail -20 "$tmp.log" >&2; die "debootstrap failed (log: $tmp.log)"; }
  install_into "$tmp" "$tmp/.guidedmotion-ready"
  sed -i "1s/\$/ (built in $((SECONDS - t0)) s)/" "$tmp/.guidedmotion-ready"
  mv "$tmp" "$CHROOT"
  echo "blender_chroot: ready: $(head -1 "$READY")"
}

install_debootstrap() {  # on the host, as a fresh CI machine needs it; retried after an index refresh
  command -v apt-get >/dev/null || die "debootstrap is not installed and there is no apt-get to install it" 3
  echo "blender_chroot: apt-get install debootstrap" >&2
  local log="${CHROOT}.apt.log"
  mkdir -p "$(dirname "$CHROOT")"
  { DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap \
      || { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap; }; } >"$log" 2>&1 \
    || { tail -20 "$log" >&2; die "apt-get install debootstrap failed (log: $log)"; }
  command -v debootstrap >/dev/null || die "apt-get installed debootstrap, but it is not on PATH ($PATH)"
}

install_into() {  # install_into DIR STAMP: apt-get install $PACKAGES inside DIR, then write STAMP
  local dir="$1" stamp="$2" log="$1.log"
  mount --bind /proc "$dir/proc"
  trap 'CHROOT="'"$dir"'" unmount_all' EXIT
  echo "blender_chroot: apt-get install $PACKAGES" >&2
  chroot "$dir" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin DEBIAN_FRONTEND=noninteractive \
    sh -c "apt-get update -q && apt-get install -y -q --no-install-recommends $PACKAGES && apt-get clean" \
    >>"$log" 2>&1 || { tail -20 "$log" >&2; die "apt-get install $PACKAGES failed (log: $log)"; }
  CHROOT="$dir" unmount_all
  trap - EXIT
  printf 'blender %s on %s\npackages: %s\n' "$(chroot "$dir" dpkg-query -W -f='${Version}' blender)" \
    "$(date -u +%FT%TZ)" "$PACKAGES" >"$stamp"
}

bind_same_path() {  # bind_same_path SRC [ro]
  local src="$1" dst="$CHROOT$1"
  [[ -e "$src" ]] || return 0
  if [[ -d "$src" ]]; then mkdir -p "$dst"; else mkdir -p "$(dirname "$dst")"; touch "$dst"; fi
  mount --bind "$src" "$dst"
  [[ "${2:-}" == ro ]] && mount -o remount,bind,ro "$dst"
  return 0
}

run() {
  need_root
  [[ -f "$READY" ]] || die "no chroot at $CHROOT: run scripts/blender_chroot.sh build first"
  local binds=() binds_ro=()
  while [[ $# -gt 0 && "$1" != "--" ]]; do
    case "$1" in
      --bind) binds+=("$(realpath "$2")"); shift 2 ;;
      --bind-ro) binds_ro+=("$(realpath "$2")"); shift 2 ;;
      *) die "unknown option $1 (expected --bind DIR, --bind-ro DIR or --)" ;;
    esac
  done
  [[ "${1:-}" == "--" ]] && shift
  [[ $# -gt 0 ]] || die "nothing to run: scripts/blender_chroot.sh run -- blender -b ..."
  # One run at a time: the mounts are shared by every run of this chroot.
  exec 9>"$LOCK"
  flock -w "${GM_CHROOT_LOCK_WAIT:-1800}" 9 || die "another run holds $LOCK for over ${GM_CHROOT_LOCK_WAIT:-1800} s"
  unmount_all
  trap unmount_all EXIT INT TERM
  mount --bind /proc "$CHROOT/proc"
  mount --bind /dev "$CHROOT/dev"
  bind_same_path "$ROOT"
  # The venv's python is a symlink into the interpreter it was made from (pyenv here).
  local venv_py base
  if [[ -x "$ROOT/.venv/bin/python" ]]; then
    venv_py="$(readlink -f "$ROOT/.venv/bin/python")"
    base="$(dirname "$(dirname "$venv_py")")"
    case "$base" in "$ROOT"/*) ;; *) bind_same_path "$base" ro ;; esac
  fi
  [[ -d "$ROOT/../shared" ]] && bind_same_path "$(realpath "$ROOT/../shared")" ro
  local b
  for b in "${binds[@]}"; do bind_same_path "$b"; done
  for b in "${binds_ro[@]}"; do bind_same_path "$b" ro; done
  local rc=0
  chroot "$CHROOT" /usr/bin/env -i PATH=/usr/local/bin:/usr/bin:/bin HOME=/tmp LANG=C.UTF-8 \
    PYTHONHASHSEED=0 HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 \
    sh -c 'cd "$0" && exec "$@"' "$ROOT" "$@" || rc=$?
  return $rc
}

case "${1:-}" in
  build) build ;;
  run) shift; run "$@" ;;
  path) echo "$CHROOT" ;;
  unmount) need_root; unmount_all ;;
  remove)
    need_root; unmount_all
    [[ -z "$(mounts_below)" ]] || die "mounts remain below $CHROOT; not deleting it"
    rm -rf "$CHROOT" ;;
  *) sed -n '2,17p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
