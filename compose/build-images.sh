#!/usr/bin/env bash
# Builds every Sightline container image without a base image or a registry.
#
# For each image it lays out a root filesystem holding the service's binary, the
# `sightline-probe` tool (crate probe/: router, health check, status observer), the shared
# libraries `ldd` names (with the dynamic loader), a few /etc files and an unprivileged user,
# tars it and loads it with `docker import`, setting the entrypoint, user and environment.
# Nothing is pulled; nothing is compiled here.
#
#   compose/build-images.sh [--profile release|dev] [--tag TAG] [--bin-dir DIR] [--keep-debug]
#
#   --profile   which cargo profile's binaries to package [release]. Build them first:
#                 release: cargo build --release --bins
#                 dev:     cargo build --bins   (or cargo test --workspace, which builds them)
#   --bin-dir   take the binaries from DIR instead of $CARGO_TARGET_DIR/<profile dir>
#   --tag       image tag [latest]
#   --keep-debug  keep the binaries' line tables (default: strip debug info; symbols stay,
#               so backtraces still name functions)
#
# Images (all sightline/<name>:<tag>):
#   router        sightline-probe            (ENTRYPOINT sightline-probe; CMD router)
#   sim           sightline + probe          (ENTRYPOINT sightline; CMD sim-node)
#   edge-camera   edge-camera + probe
#   planner       planner-service + probe
#   robot-bridge  robot-bridge + probe
#   impaired-link the compose tests' latency relay, when its binary was built (test only)
# The probe lives at /usr/local/bin/sightline-probe in every image (the health check).
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/.." && pwd)"
profile=release
tag=latest
bin_dir=""
keep_debug=0
while [ $# -gt 0 ]; do
  case "$1" in
    --profile) profile="$2"; shift 2 ;;
    --profile=*) profile="${1#*=}"; shift ;;
    --tag) tag="$2"; shift 2 ;;
    --tag=*) tag="${1#*=}"; shift ;;
    --bin-dir) bin_dir="$2"; shift 2 ;;
    --bin-dir=*) bin_dir="${1#*=}"; shift ;;
    --keep-debug) keep_debug=1; shift ;;
    -h|--help) sed -n '2,25p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "build-images.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
case "$profile" in
  release) profile_dir=release ;;
  dev|debug) profile_dir=debug ;;
  *) echo "build-images.sh: --profile must be release or dev, not $profile" >&2; exit 2 ;;
esac
if [ -z "$bin_dir" ]; then
  bin_dir="${CARGO_TARGET_DIR:-$repo/target}/$profile_dir"
fi
command -v docker >/dev/null || { echo "build-images.sh: docker not found" >&2; exit 1; }

need() {
  local missing=()
  for b in "$@"; do [ -x "$bin_dir/$b" ] || missing+=("$b"); done
  if [ ${#missing[@]} -gt 0 ]; then
    local flag=""
    [ "$profile_dir" = release ] && flag="--release "
    echo "build-images.sh: ${missing[*]} not found in $bin_dir; build first: cargo build ${flag}--bins" >&2
    exit 1
  fi
}
need sightline edge-camera planner-service robot-bridge sightline-probe

work="$(mktemp -d "${TMPDIR:-/tmp}/sightline-images.XXXXXX")"
trap 'rm -rf "$work"' EXIT
revision="$(git -C "$repo" rev-parse --short HEAD 2>/dev/null || echo unknown)"

# Copies one file to the same path under the rootfs, following symlinks.
copy_file() {
  local src="$1" root="$2"
  local dst="$root$src"
  mkdir -p "$(dirname "$dst")"
  cp -L "$src" "$dst"
}

# Copies a binary into /usr/local/bin of the rootfs, with every library it loads.
add_binary() {
  local name="$1" root="$2"
  local src="$bin_dir/$name" dst="$root/usr/local/bin/$name"
  mkdir -p "$root/usr/local/bin"
  if [ "$keep_debug" = 1 ]; then
    cp -L "$src" "$dst"
  else
    objcopy --strip-debug "$src" "$dst"
  fi
  chmod 0755 "$dst"
  # ldd lines: "libx.so => /path (addr)", "/lib64/ld-linux-x86-64.so.2 (addr)", "linux-vdso...".
  local lib
  while read -r lib; do
    [ -n "$lib" ] && [ -e "$lib" ] && copy_file "$lib" "$root"
  done < <(ldd "$src" | awk '{ for (i = 1; i <= NF; i++) if ($i ~ /^\//) print $i }')
}

base_files() {
  local root="$1"
  mkdir -p "$root/etc" "$root/tmp" "$root/config" "$root/data" "$root/var/cache/sightline"
  chmod 1777 "$root/tmp"
  cat >"$root/etc/passwd" <<'EOF'
root:x:0:0:root:/root:/sbin/nologin
sightline:x:10001:10001:sightline:/data:/sbin/nologin
EOF
  cat >"$root/etc/group" <<'EOF'
root:x:0:
sightline:x:10001:
EOF
  echo "hosts: files dns" >"$root/etc/nsswitch.conf"
  # The map cache and the data folder belong to the service's user (tar --owner below).
  chmod 0775 "$root/var/cache/sightline" "$root/data"
}

# build_image NAME ENTRYPOINT_JSON CMD_JSON BINARY...
build_image() {
  local name="$1" entrypoint="$2" cmd="$3"
  shift 3
  local root="$work/$name"
  mkdir -p "$root"
  base_files "$root"
  local b
  for b in "$@"; do add_binary "$b" "$root"; done
  local image="sightline/$name:$tag"
  # Everything owned by root except the service's writable folders.
  tar --numeric-owner --owner=0 --group=0 --exclude=./data --exclude=./var/cache/sightline \
    -C "$root" -c . >"$work/$name.tar"
  tar --numeric-owner --owner=10001 --group=10001 -C "$root" -rf "$work/$name.tar" \
    ./data ./var/cache/sightline
  docker import \
    --change "ENTRYPOINT $entrypoint" \
    --change "CMD $cmd" \
    --change "USER 10001:10001" \
    --change "WORKDIR /data" \
    --change "ENV PATH=/usr/local/bin SIGHTLINE_REACH_CACHE=/var/cache/sightline RUST_BACKTRACE=1" \
    --change "LABEL org.opencontainers.image.title=sightline-$name org.opencontainers.image.revision=$revision sightline.profile=$profile_dir" \
    --message "sightline $name ($profile_dir, $revision)" \
    "$work/$name.tar" "$image" >/dev/null
  rm -rf "$root" "$work/$name.tar"
  printf '%-32s %s\n' "$image" "$(docker image inspect --format '{{.Size}}' "$image" | awk '{ printf "%.1f MB", $1 / 1e6 }')"
}

echo "build-images.sh: $profile_dir binaries from $bin_dir (revision $revision)"
build_image router '["/usr/local/bin/sightline-probe"]' '["router"]' sightline-probe
build_image sim '["/usr/local/bin/sightline"]' '["sim-node"]' sightline sightline-probe
build_image edge-camera '["/usr/local/bin/edge-camera"]' '[]' edge-camera sightline-probe
build_image planner '["/usr/local/bin/planner-service"]' '[]' planner-service sightline-probe
build_image robot-bridge '["/usr/local/bin/robot-bridge"]' '[]' robot-bridge sightline-probe
# Test only: the impairable link of the compose tests (compose/test/impaired-link.yml).
if [ -x "$bin_dir/impaired-link" ]; then
  build_image impaired-link '["/usr/local/bin/impaired-link"]' '[]' impaired-link
fi
