#!/usr/bin/env bash
# Regenerates the README's figures in docs/images/ from the simulator and the evaluation;
# nothing in them is drawn by hand.
#
#   scripts/make-figures.sh [--bin PATH] [--out DIR]
#
#   --bin PATH  the `sightline` binary to run [default: build it, `cargo build --release -p
#               sightline`, and run ${CARGO_TARGET_DIR:-target}/release/sightline]
#   --out DIR   where the figures go [docs/images]
#
# What it makes:
#   scene.png   `sightline render`: one moment of one lock-step test, drawn in colour: case
#               s1-2 (two people crossing between the arm and the target), seed 0, after
#               20 control steps (t = 1.0 s), the arm driven by the planner with the paper's
#               objective (U = F_track + F_occl + F_col + F_reach), both depth cameras at
#               320x240 as in the eval below; seen from the overview viewpoint (above and
#               behind the arm). The floor, the pedestal, the people, the arm's collision
#               capsules, the AprilTag cube and the wrist camera's view cone to it.
#   tracking_rate.svg, ik_failure_rate.svg, collision_failures.svg, trace.svg
#               `sightline eval --report` of a SMALL run: the five cases x the four
#               configurations of U x seeds 0-2 (60 tests, cameras at 320x240, geometric
#               detection), each bar beside the paper's number; trace.svg is the first test
#               of the paper's method with people in it (s1-1, seed 0). Three seeds make
#               noisy rates: the full run (seeds 0-49) and its plots are docs/RESULTS.md and
#               docs/results/.
#
# About 2 minutes on 2 cores once the binary is built and the reachability map is cached
# (the map's first build, under $SIGHTLINE_REACH_CACHE or ~/.cache/sightline/reach, adds
# about a minute). The picture and the plots are deterministic: a rerun writes the same
# files.
set -euo pipefail

repo="$(cd "$(dirname "$0")/.." && pwd)"
bin=""
out="$repo/docs/images"
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    -h|--help) sed -n '2,31p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "make-figures.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done

cd "$repo"
if [ -z "$bin" ]; then
  cargo build --release -p sightline
  bin="${CARGO_TARGET_DIR:-$repo/target}/release/sightline"
fi
[ -x "$bin" ] || { echo "make-figures.sh: no sightline binary at $bin" >&2; exit 1; }
mkdir -p "$out"

# The picture.
"$bin" render --case s1-2 --seed 0 --step 20 --config all --resolution 320x240 \
  --from overview --size 960x540 -o "$out/scene.png"

# The plots, from a small evaluation (written to a scratch folder, the SVGs copied).
report="$(mktemp -d "${TMPDIR:-/tmp}/sightline-figures.XXXXXX")"
trap 'rm -rf "$report"' EXIT
"$bin" eval --resolution 320x240 --seeds 0-2 --quiet --report "$report"
for f in tracking_rate.svg ik_failure_rate.svg collision_failures.svg trace.svg; do
  [ -f "$report/$f" ] || { echo "make-figures.sh: the eval wrote no $f" >&2; exit 1; }
  cp "$report/$f" "$out/$f"
done
echo "make-figures.sh: wrote $out/scene.png and $out/{tracking_rate,ik_failure_rate,collision_failures,trace}.svg"
