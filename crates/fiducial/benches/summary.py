#!/usr/bin/env python3
"""Median and p99 time per iteration of this crate's Criterion benchmarks.

Criterion's `sample.json` holds, for each of its samples, the iteration count and the
total time; per-iteration times are their ratios. Usage, after `cargo bench`:

    python3 crates/fiducial/benches/summary.py [CRITERION_DIR]

CRITERION_DIR defaults to $CARGO_TARGET_DIR/criterion (or target/criterion).
"""

import json
import os
import pathlib
import sys

GROUPS = ("detect_640x480", "pose", "render_640x480")


def main():
    default = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", "target")) / "criterion"
    root = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else default
    for sample in sorted(root.glob("*/**/new/sample.json")):
        bench = sample.parent.parent.relative_to(root)
        if bench.parts[0] not in GROUPS:
            continue
        data = json.loads(sample.read_text())
        per_iter = sorted(t / n for t, n in zip(data["times"], data["iters"]))
        median = per_iter[len(per_iter) // 2]
        p99 = per_iter[min(len(per_iter) - 1, int(0.99 * len(per_iter)))]
        print(f"{str(bench):55s} median {median / 1e3:9.1f} µs   p99 {p99 / 1e3:9.1f} µs")


if __name__ == "__main__":
    main()
