#!/usr/bin/env python3
"""Summarises a `cargo test` log: one line per test binary, the failed tests, one total.

    scripts/test-summary.py LOG [--json OUT]

Reads the merged stdout and stderr of `cargo test --workspace --no-fail-fast` (cargo's
"Running ..." and "Doc-tests ..." lines name each binary; its "test result:" line closes it)
and prints, per binary, the tests passed, failed and ignored and the time it took. A binary
that started but printed no result (it crashed, or it was killed) is listed as such. The
last line is the total, `tests: N passed, M failed`, in the form CI reads.
Exit status: 0 if every binary closed with no failed test, 1 otherwise, 2 on a usage error.
"""

import json
import re
import sys
from pathlib import Path

RUNNING = re.compile(r"^\s*Running (?:unittests )?(\S+)(?: \((.+)\))?\s*$")
DOCTESTS = re.compile(r"^\s*Doc-tests (\S+)\s*$")
RESULT = re.compile(
    r"^test result: (ok|FAILED)\. (\d+) passed; (\d+) failed; (\d+) ignored; "
    r"\d+ measured; \d+ filtered out(?:; finished in ([\d.]+)s)?"
)
FAILED_TEST = re.compile(r"^test (\S+) \.\.\. FAILED\s*$")


def binary_name(source: str, path: str | None, package: str | None) -> str:
    """`tests/cli.rs (…/deps/cli-abc)` after `robot_bridge`'s unit tests → `robot_bridge: cli (tests/cli.rs)`.

    Cargo names a test binary by its target only, so the package is the one whose unit
    tests ran last (cargo runs a package's unit tests, then its integration tests).
    """
    if path is None:
        return source
    stem = Path(path).name.rsplit("-", 1)[0]
    if package is None or source.startswith("src/"):
        return f"{stem} ({source})"
    return f"{package}: {stem} ({source})"


def parse(lines):
    """The binaries in the order they ran: dicts with name, passed, failed, ignored, secs, failures."""
    binaries = []
    current = None
    package = None
    for line in lines:
        line = line.rstrip("\n")
        m = RUNNING.match(line)
        if m:
            source, path = m.group(1), m.group(2)
            if source in ("src/lib.rs", "src/main.rs") and path is not None:
                package = Path(path).name.rsplit("-", 1)[0]
            name = binary_name(source, path, package)
            current = {"name": name, "result": None, "failures": []}
            binaries.append(current)
            continue
        m = DOCTESTS.match(line)
        if m:
            current = {"name": f"doc-tests {m.group(1)}", "result": None, "failures": []}
            binaries.append(current)
            continue
        if current is None:
            continue
        m = FAILED_TEST.match(line)
        if m:
            current["failures"].append(m.group(1))
            continue
        m = RESULT.match(line)
        if m and current["result"] is None:
            current["result"] = {
                "passed": int(m.group(2)),
                "failed": int(m.group(3)),
                "ignored": int(m.group(4)),
                "secs": float(m.group(5)) if m.group(5) else None,
            }
    return binaries


def main(argv):
    if len(argv) not in (2, 4) or (len(argv) == 4 and argv[2] != "--json"):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    try:
        text = Path(argv[1]).read_text(errors="replace")
    except OSError as e:
        print(f"test-summary: cannot read {argv[1]}: {e}", file=sys.stderr)
        return 2
    binaries = parse(text.splitlines())
    total = {"passed": 0, "failed": 0, "ignored": 0}
    unfinished = 0
    print("== per test binary")
    width = max((len(b["name"]) for b in binaries), default=10)
    for b in binaries:
        r = b["result"]
        if r is None:
            unfinished += 1
            print(f"{b['name']:<{width}}  NO RESULT (crashed or killed)")
            continue
        for k in total:
            total[k] += r[k]
        secs = f"{r['secs']:.1f} s" if r["secs"] is not None else "-"
        mark = "FAILED" if r["failed"] else "ok"
        print(
            f"{b['name']:<{width}}  {mark:<6} {r['passed']:>4} passed {r['failed']:>3} failed "
            f"{r['ignored']:>3} ignored  {secs:>8}"
        )
    failures = [(b["name"], t) for b in binaries for t in b["failures"]]
    if failures or unfinished:
        print("== failed")
        for name, test in failures:
            print(f"{test}  [{name}]")
        for b in binaries:
            if b["result"] is None:
                print(f"(no result)  [{b['name']}]")
    if len(argv) == 4:
        Path(argv[3]).write_text(json.dumps({"binaries": binaries, "total": total}, indent=1))
    print(
        f"{len(binaries)} test binaries, {unfinished} without a result, "
        f"{total['ignored']} tests ignored"
    )
    print(f"tests: {total['passed']} passed, {total['failed']} failed")
    return 0 if total["failed"] == 0 and unfinished == 0 and binaries else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
