#!/usr/bin/env bash
# Records an 8 s demo and reads it back with the independent MCAP reader (the Python `mcap`
# package): every channel, its schema, its message count, every message decoded.
#   scripts/check-demo-recording.sh [OUT.mcap]     (default: a temporary file)
# Needs python3 with mcap, flatbuffers and protobuf (pip install mcap flatbuffers==25.12.19
# protobuf); builds the release binaries if they are missing.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-$(mktemp -d)/demo.mcap}
cargo run --release -p sightline -- demo --duration 8 --record "$out"
python3 scripts/mcap-check.py "$out" \
  --expect-topic sightline/camera/wrist/depth \
  --expect-topic sightline/camera/external/depth \
  --expect-topic sightline/robot/iiwa/state \
  --expect-topic sightline/robot/iiwa/command \
  --expect-topic sightline/planner/planner/status \
  --expect-topic sightline/planner/planner/map \
  --expect-topic sightline/sim/world \
  --expect-topic /sightline/scene \
  --expect-topic /sightline/tf \
  --expect-topic /sightline/terms \
  --expect-topic /sightline/camera/wrist/depth
