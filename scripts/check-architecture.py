#!/usr/bin/env python3
"""Checks the crate dependency rule written in ARCHITECTURE.md against Cargo's metadata.

ARCHITECTURE.md holds a fenced block tagged `deps`: one line per workspace crate,
`crate: allowed, internal, deps`. Every workspace crate must be listed, and each crate's
normal and build dependencies on other workspace crates must be among its allowed ones. A
name ending in `?` is allowed only as an optional dependency (behind a feature).
Dev-dependencies (tests, benches) are exempt.

Then the rules that must hold whatever the block says, on the resolved dependency graph
(`cargo tree`, so transitive dependencies and features count):
- the robot bridge reaches neither the planner nor perception;
- edge-camera built for a real camera (`--no-default-features`) reaches no simulator code.
"""
import json
import re
import subprocess
import sys
from pathlib import Path

root = Path(__file__).resolve().parent.parent
text = (root / "ARCHITECTURE.md").read_text()
block = re.search(r"```deps\n(.*?)```", text, re.S)
if not block:
    sys.exit("ARCHITECTURE.md: no ```deps block")
allowed = {}
for line in block.group(1).splitlines():
    line = line.split("#")[0].strip()
    if not line:
        continue
    name, _, deps = line.partition(":")
    allowed[name.strip()] = {d.strip() for d in deps.split(",") if d.strip()}

meta = json.loads(subprocess.check_output(
    ["cargo", "metadata", "--no-deps", "--format-version", "1"], cwd=root))
members = {p["name"] for p in meta["packages"]}
errors = []
for package in meta["packages"]:
    name = package["name"]
    if name not in allowed:
        errors.append(f"{name}: not listed in ARCHITECTURE.md's deps block")
        continue
    for dep in package["dependencies"]:
        if dep["name"] in members and dep.get("kind") in (None, "build"):
            if dep["name"] in allowed[name]:
                continue
            if dep["name"] + "?" in allowed[name]:
                if not dep.get("optional"):
                    errors.append(f"{name} depends on {dep['name']}, which ARCHITECTURE.md allows only as an optional dependency")
                continue
            errors.append(f"{name} depends on {dep['name']}, which ARCHITECTURE.md does not allow")
def reached(package, *flags):
    """The workspace crates `package` reaches through normal and build dependencies."""
    out = subprocess.check_output(
        ["cargo", "tree", "-p", package, "-e", "normal,build", "--prefix", "none",
         "--format", "{p}", "--offline", *flags], cwd=root, text=True)
    return {line.split()[0] for line in out.splitlines() if line.strip()} & members


for package, flags, forbidden in [
    ("robot-bridge", [], {"sightline-planner", "sightline-perception"}),
    ("edge-camera", ["--no-default-features"], {"sightline-sim"}),
]:
    for crate in sorted(reached(package, *flags) & forbidden):
        built = " ".join([package, *flags])
        errors.append(f"{built} reaches {crate}: forbidden")
for name in allowed:
    if name not in members:
        errors.append(f"ARCHITECTURE.md lists {name}, which is not a workspace crate")
if errors:
    print("\n".join(errors), file=sys.stderr)
    sys.exit(1)
print(f"crate dependency rule holds for {len(members)} crates")
