#!/usr/bin/env bash
# Runs the README's test command N times, each from a fresh clone of this repository's HEAD,
# and reports every test's failures over the runs.
#
#   scripts/soak-tests.sh [N] [--cold] [--keep-images] [--target-dir DIR] [--out DIR]
#
#   N              how many runs [5]
#   --cold         start from an empty cargo target directory (a new machine's first build)
#                  and an empty reachability-map cache (SIGHTLINE_REACH_CACHE in --out,
#                  kept for the later runs, as a machine keeps its cache)
#   --keep-images  do not remove Sightline's images before the first run (by default the
#                  first run starts with none, as on a new machine; the compose tests then
#                  build them)
#   --target-dir   the cargo target directory of the runs [$CARGO_TARGET_DIR, or
#                  ~/.cache/sightline/soak-target]; with --cold it is emptied first
#   --out          where the logs and the report go [a new folder under /tmp]
#
# Each run clones HEAD into the same folder (so Cargo's paths stay the same and only the
# workspace's own crates rebuild, as in CI), runs the command from README.md's
# `<!-- test-command -->` block there, keeps its log, and summarises it with
# scripts/test-summary.py. The report lists each run's wall time and counts, then every test
# that failed in any run with the runs it failed in. Exit status: 0 if no run failed.
# Commit first: the runs test HEAD, not the work tree.
set -euo pipefail

repo="$(cd "$(dirname "$0")/.." && pwd)"
runs=5
cold=0
keep_images=0
target_dir="${CARGO_TARGET_DIR:-$HOME/.cache/sightline/soak-target}"
out=""
while [ $# -gt 0 ]; do
  case "$1" in
    --cold) cold=1; shift ;;
    --keep-images) keep_images=1; shift ;;
    --target-dir) target_dir="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    -h|--help) sed -n '2,22p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    [0-9]*) runs="$1"; shift ;;
    *) echo "soak-tests.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
[ "$runs" -ge 1 ] 2>/dev/null || { echo "soak-tests.sh: N must be a positive number" >&2; exit 2; }
[ -n "$out" ] || out="$(mktemp -d "${TMPDIR:-/tmp}/sightline-soak.XXXXXX")"
mkdir -p "$out"

test_command=$(awk '/<!-- test-command -->/{getline; getline; print; exit}' "$repo/README.md")
[ -n "$test_command" ] || { echo "soak-tests.sh: README.md has no test command" >&2; exit 1; }
revision="$(git -C "$repo" rev-parse --short HEAD)"
if [ -n "$(git -C "$repo" status --porcelain --untracked-files=no)" ]; then
  echo "soak-tests.sh: the work tree has uncommitted changes; the runs test HEAD ($revision)" >&2
fi

if [ "$cold" = 1 ]; then
  echo "soak: emptying $target_dir (cold build) and using an empty reachability-map cache"
  rm -rf "$target_dir"
  mkdir -p "$out/reach-cache"
  export SIGHTLINE_REACH_CACHE="$out/reach-cache"
fi
if [ "$keep_images" = 0 ] && command -v docker >/dev/null; then
  images=$(docker images --format '{{.Repository}}:{{.Tag}}' | grep '^sightline/' || true)
  if [ -n "$images" ]; then
    echo "soak: removing Sightline's images before the first run:" $images
    # shellcheck disable=SC2086
    docker rmi -f $images >/dev/null
  fi
fi

clone="$out/clone"
report="$out/report.txt"
: >"$report"
echo "soak: $runs runs of '$test_command' at $revision; logs in $out; target $target_dir"
for i in $(seq 1 "$runs"); do
  rm -rf "$clone"
  git clone --quiet --no-hardlinks "$repo" "$clone"
  git -C "$clone" checkout --quiet "$revision"
  log="$out/run-$i.log"
  started=$(date +%s)
  load_before=$(cut -d' ' -f1-3 /proc/loadavg)
  set +e
  (cd "$clone" && CARGO_TARGET_DIR="$target_dir" CARGO_TERM_COLOR=never bash -c "$test_command") >"$log" 2>&1
  status=$?
  set -e
  wall=$(( $(date +%s) - started ))
  python3 "$repo/scripts/test-summary.py" "$log" --json "$out/run-$i.json" >"$out/run-$i.summary" || true
  total=$(tail -n 1 "$out/run-$i.summary")
  line=$(printf 'run %d: exit %d, %dm%02ds wall, %s (load before: %s)' \
    "$i" "$status" $((wall / 60)) $((wall % 60)) "$total" "$load_before")
  echo "soak: $line"
  echo "$line" >>"$report"
done

python3 - "$out" "$runs" >>"$report" <<'EOF'
import json, sys
out, runs = sys.argv[1], int(sys.argv[2])
failed = {}
for i in range(1, runs + 1):
    try:
        data = json.load(open(f"{out}/run-{i}.json"))
    except OSError:
        continue
    for b in data["binaries"]:
        for t in b["failures"]:
            failed.setdefault(f"{t} [{b['name']}]", []).append(i)
        if b["result"] is None:
            failed.setdefault(f"(no result) [{b['name']}]", []).append(i)
print("failures by test:" if failed else "failures by test: none")
for test, where in sorted(failed.items()):
    print(f"  {test}: failed in run(s) {', '.join(map(str, where))} of {runs}")
EOF
echo "== report ($report)"
cat "$report"
! grep -q "failed in run" "$report" && ! grep -Eq 'exit [1-9]' "$report"
