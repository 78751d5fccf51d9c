#!/bin/bash
# make test-freecad1: run the tests that touch FreeCAD under FreeCAD 1.0 (Debian 13 "trixie", Python 3.13).
#
# Builds once, cached outside the repository, a Debian 13 root with debootstrap (default
# ~/.cache/voxinspect/trixie-root, override with VOXINSPECT_TRIXIE_ROOT), installs FreeCAD 1.0, Xvfb and
# python3-venv in it, copies the host's pip configuration and CA certificates into it, makes a venv
# (--system-site-packages, like the host's) with the project installed editable, and runs the FreeCAD tests
# (headless, and the GUI ones under Xvfb) inside it with chroot. The repository is bind-mounted at /src, and
# ../shared (read-only) at /shared beside it, so the tests find it as they do on the host.
# Idempotent: stamp files in the root say which steps are done; a second run only runs the tests.
#
#   tools/freecad1/run.sh                 # build what is missing, then run the tests
#   tools/freecad1/run.sh --prepare       # only build the root and the venv
#   tools/freecad1/run.sh --shell         # an interactive shell in the root (mounted as for the tests)
#   tools/freecad1/run.sh --run CMD...    # one command in the root, in the repository
#   tools/freecad1/run.sh -- ARGS...      # pytest ARGS instead of the default selection
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
SHARED=$(cd "$REPO/.." && pwd)/shared
CACHE=${XDG_CACHE_HOME:-$HOME/.cache}/voxinspect
ROOT=${VOXINSPECT_TRIXIE_ROOT:-$CACHE/trixie-root}
SUITE=trixie
# Packages of the root. freecad (1.0 in trixie) brings python3, numpy, scipy? (not all: listed explicitly),
# and Qt; xvfb + xauth for the GUI tests; mesa's software GL for Coin3D under Xvfb.
ROOT_PACKAGES="freecad xvfb xauth python3-venv python3-pip python3-numpy python3-scipy python3-matplotlib
  python3-lxml ca-certificates libgl1-mesa-dri fonts-dejavu-core git make poppler-utils libusb-1.0-0"
VENV_STORE=/opt/voxinspect-venv      # inside the root: the venv's files (seen as $MNT_SRC/.venv there)
MNT_SRC=/src/voxinspect              # the repository inside the root
MNT_SHARED=/src/shared               # ../shared inside the root (REPO/../shared resolves to it)

log() { printf '[test-freecad1 %s] %s\n' "$(date -u +%H:%M:%S)" "$*" >&2; }
die() { log "error: $*"; exit 2; }

[ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot, mount)"

# The host's mirror of the Debian archive ARCHIVE (debian, debian-security) from its deb822 sources or
# sources.list, deb.debian.org otherwise.
host_archive_mirror() {
  local archive=$1 m
  m=$(grep -hs -E '^\s*URIs:' /etc/apt/sources.list.d/*.sources 2>/dev/null | awk '{print $2}' \
        | grep -E "/$archive/?\$" | head -1 || true)
  [ -n "$m" ] || m=$(grep -hs -E '^\s*deb\s' /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null \
        | awk '{ for (i = 2; i <= NF; i++) if ($i ~ /^(http|https|file):/) { print $i; break } }' \
        | grep -E "/$archive/?\$" | head -1 || true)
  echo "${m:-http://deb.debian.org/$archive}"
}
host_mirror() { host_archive_mirror debian; }
host_security_mirror() { host_archive_mirror debian-security; }

# ---- mounts (always undone on exit) -------------------------------------------------------------------
MOUNTED=()
mount_in() {  # mount_in TARGET mount-args...
  local target=$1; shift
  mkdir -p "$target"
  mount "$@" "$target"
  MOUNTED+=("$target")
}
unmount_all() {
  local i
  for ((i = ${#MOUNTED[@]} - 1; i >= 0; i--)); do
    umount "${MOUNTED[i]}" 2>/dev/null || umount -l "${MOUNTED[i]}" 2>/dev/null || true
  done
  MOUNTED=()
}
trap unmount_all EXIT
trap 'exit 130' INT TERM

mount_system() {
  mount_in "$ROOT/proc" -t proc proc
  mount_in "$ROOT/sys" -t sysfs sysfs
  mount_in "$ROOT/dev" --bind /dev
  mount_in "$ROOT/dev/pts" --bind /dev/pts
  mount_in "$ROOT/dev/shm" -t tmpfs -o mode=1777 tmpfs
  mount_in "$ROOT/tmp" -t tmpfs -o mode=1777 tmpfs
}
mount_sources() {
  mount_in "$ROOT$MNT_SRC" --bind "$REPO"
  if [ -d "$SHARED" ]; then
    mount_in "$ROOT$MNT_SHARED" --bind "$SHARED"
    mount -o remount,bind,ro "$ROOT$MNT_SHARED"
  fi
  # pip's find-links folder (PIP_FIND_LINKS) is read where the host has it.
  local d
  for d in ${PIP_FIND_LINKS:-}; do
    case "$d" in /*) [ -d "$d" ] && { mount_in "$ROOT$d" --bind "$d"; mount -o remount,bind,ro "$ROOT$d"; } ;; esac
  done
  # The root's own venv (Python 3.13) is the repository's .venv inside the root, as `make setup` makes it on
  # the host; it lives in the root and is mounted over the host's .venv only there.
  mkdir -p "$ROOT$VENV_STORE"
  mount_in "$ROOT$MNT_SRC/.venv" --bind "$ROOT$VENV_STORE"
  return 0
}
# The host's PIP_* variables (index, certificates, find-links, timeouts) are passed into the root.
PIP_ENV=()
while IFS= read -r -d '' var; do
  case "$var" in PIP_*=*) PIP_ENV+=("$var") ;; esac
done < <(env -0)
in_root() { chroot "$ROOT" /usr/bin/env -i HOME=/root PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
              LANG=C.UTF-8 LC_ALL=C.UTF-8 DEBIAN_FRONTEND=noninteractive "${PIP_ENV[@]}" "$@"; }

# ---- 1. the Debian 13 root ----------------------------------------------------------------------------
build_root() {
  if [ -f "$ROOT/.voxinspect-debootstrap" ]; then return; fi
  command -v debootstrap >/dev/null || {
    log "installing debootstrap on the host"
    apt-get install -y -q debootstrap >/dev/null 2>&1 || { apt-get update -q && apt-get install -y -q debootstrap; }
  }
  if [ -e "$ROOT" ]; then
    findmnt -rn -o TARGET | grep -q "^$ROOT/" && die "$ROOT has mounts (another run?): unmount them first"
    log "removing the unfinished root $ROOT"
    rm -rf --one-file-system "$ROOT"
  fi
  mkdir -p "$(dirname "$ROOT")"
  local mirror t0=$SECONDS
  mirror=$(host_mirror)
  log "debootstrap $SUITE from $mirror into $ROOT (once; several minutes)"
  debootstrap --variant=minbase --components=main --keyring=/usr/share/keyrings/debian-archive-keyring.gpg \
    "$SUITE" "$ROOT" "$mirror" > "$CACHE/debootstrap.log" 2>&1 \
    || { tail -20 "$CACHE/debootstrap.log" >&2; die "debootstrap failed (log: $CACHE/debootstrap.log)"; }
  printf 'Types: deb\nURIs: %s\nSuites: %s %s-updates\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n\nTypes: deb\nURIs: %s\nSuites: %s-security\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
    "$mirror" "$SUITE" "$SUITE" "$(host_security_mirror)" "$SUITE" > "$ROOT/etc/apt/sources.list.d/debian.sources"
  : > "$ROOT/etc/apt/sources.list"
  # No services start inside the root.
  printf '#!/bin/sh\nexit 101\n' > "$ROOT/usr/sbin/policy-rc.d"; chmod +x "$ROOT/usr/sbin/policy-rc.d"
  date -u +%FT%TZ > "$ROOT/.voxinspect-debootstrap"
  log "debootstrap done in $((SECONDS - t0)) s"
}

# ---- 2. host configuration: CA certificates and pip configuration -------------------------------------
copy_host_config() {
  # CA certificates the host trusts (a proxy's own CA included), for pip and apt over https.
  if [ -d /usr/local/share/ca-certificates ]; then
    mkdir -p "$ROOT/usr/local/share/ca-certificates"
    cp -a /usr/local/share/ca-certificates/. "$ROOT/usr/local/share/ca-certificates/"
  fi
  if [ -f /etc/ssl/certs/ca-certificates.crt ]; then
    mkdir -p "$ROOT/etc/ssl/certs"
    # kept under its own name too: ca-certificates' update rewrites ca-certificates.crt
    cp /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/host-ca-certificates.crt"
    [ -s "$ROOT/etc/ssl/certs/ca-certificates.crt" ] || cp /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/ca-certificates.crt"
  fi
  [ -f /etc/pip.conf ] && cp /etc/pip.conf "$ROOT/etc/pip.conf"
  [ -d /etc/xdg/pip ] && { mkdir -p "$ROOT/etc/xdg"; cp -a /etc/xdg/pip "$ROOT/etc/xdg/"; }
  [ -d "$HOME/.config/pip" ] && { mkdir -p "$ROOT/root/.config"; cp -a "$HOME/.config/pip" "$ROOT/root/.config/"; }
  [ -d "$HOME/.pip" ] && cp -a "$HOME/.pip" "$ROOT/root/"
  # apt proxy settings of the host, if any
  local f
  for f in /etc/apt/apt.conf.d/*proxy* /etc/apt/apt.conf; do
    [ -f "$f" ] && cp "$f" "$ROOT$f"
  done
  return 0
}

# ---- 3. packages --------------------------------------------------------------------------------------
install_packages() {
  local want
  want=$(echo $ROOT_PACKAGES)
  if [ -f "$ROOT/.voxinspect-apt" ] && [ "$(cat "$ROOT/.voxinspect-apt")" = "$want" ]; then return; fi
  local t0=$SECONDS
  log "apt-get install in the root: $want"
  in_root apt-get update -q > "$CACHE/apt.log" 2>&1 || { tail -20 "$CACHE/apt.log" >&2; die "apt-get update failed in the root"; }
  in_root apt-get install -y -q --no-install-recommends $want >> "$CACHE/apt.log" 2>&1 \
    || { tail -30 "$CACHE/apt.log" >&2; die "apt-get install failed in the root (log: $CACHE/apt.log)"; }
  in_root apt-get clean
  echo "$want" > "$ROOT/.voxinspect-apt"
  touch "$ROOT/.voxinspect-ca"
  log "packages installed in $((SECONDS - t0)) s (FreeCAD $(in_root dpkg-query -W -f='${Version}' freecad))"
}

# ---- 4. the venv with the project (the Makefile's own recipe, Python 3.13) ------------------------------
build_venv() {
  local t0=$SECONDS
  # `make setup` is idempotent (its stamp depends on requirements.txt, constraints and pyproject.toml);
  # its apt step only checks that the packages named here are installed.
  in_root make -s -C "$MNT_SRC" setup APT_PACKAGES="freecad xvfb libusb-1.0-0" > "$CACHE/venv.log" 2>&1 \
    || { tail -30 "$CACHE/venv.log" >&2; die "make setup failed in the root (log: $CACHE/venv.log)"; }
  [ $((SECONDS - t0)) -gt 5 ] && log "venv ready in $((SECONDS - t0)) s"
  return 0
}

# ---- 5. the tests -------------------------------------------------------------------------------------
run_tests() {
  local tests=() line
  if [ $# -gt 0 ]; then
    tests=("$@")
  else
    while read -r line; do
      line=${line%%#*}; line=$(echo $line)
      [ -n "$line" ] && tests+=("$line")
    done < "$REPO/tools/freecad1/tests.txt"
  fi
  log "FreeCAD $(in_root dpkg-query -W -f='${Version}' freecad), $(in_root "$MNT_SRC/.venv/bin/python" -c 'import sys, numpy; print("Python", sys.version.split()[0], "numpy", numpy.__version__)')"
  log "pytest ${tests[*]}"
  # The GUI tests start FreeCAD under xvfb-run themselves; the artifacts go to tests/artifacts/freecad1.
  in_root /bin/sh -c 'cd "$0" && export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 && exec "$@"' "$MNT_SRC" "$MNT_SRC/.venv/bin/python" -m pytest -q -p no:cacheprovider \
    -n "${TEST_JOBS:-3}" --dist loadfile "${tests[@]}"
}

# The whole run is one function, parsed before it starts (editing this file during a run is then harmless).
main() {
  mkdir -p "$CACHE"
  exec 9> "$CACHE/run.lock"
  flock -n 9 || { log "another test-freecad1 run holds $CACHE/run.lock: waiting"; flock 9; }

  mode=test
  case "${1:-}" in
    --prepare) mode=prepare; shift ;;
    --shell) mode=shell; shift ;;
    --run) mode=run; shift ;;
    --) shift ;;
  esac
  T0=$SECONDS
  mkdir -p "$CACHE"
  build_root
  copy_host_config
  mount_system
  install_packages
  # CA certificates copied from the host after the packages were installed: add them to the root's bundle.
  [ -e "$ROOT/.voxinspect-ca" ] || touch "$ROOT/.voxinspect-ca"
  if [ -d "$ROOT/usr/local/share/ca-certificates" ] && [ -x "$ROOT/usr/sbin/update-ca-certificates" ] \
     && [ -n "$(find "$ROOT/usr/local/share/ca-certificates" -newer "$ROOT/.voxinspect-ca" -type f 2>/dev/null)" ]; then
    in_root update-ca-certificates > /dev/null 2>&1 || log "warning: update-ca-certificates failed in the root"
    touch "$ROOT/.voxinspect-ca"
  fi
  mount_sources
  build_venv
  log "root ready in $((SECONDS - T0)) s"
  case $mode in
    prepare) exit 0 ;;
    shell) in_root /bin/bash -c 'cd "$0" && exec bash -i' "$MNT_SRC"; exit $? ;;
    run) set +e; in_root /bin/sh -c 'cd "$0" && exec "$@"' "$MNT_SRC" "$@"; exit $? ;;
  esac
  set +e
  run_tests "$@"
  rc=$?
  log "tests finished in $((SECONDS - T0)) s (exit $rc)"
  exit $rc
}

main "$@"
