#!/usr/bin/env python3
"""Regenerates starvla-workspace-hack/Cargo.toml: one feature set per dependency for every build.

Cargo resolves a dependency's features from the packages a command selects, so
`cargo run -p starvla-train`, `cargo run -p starvla-data` and `cargo test --workspace` each build
bytemuck, regex, hashbrown, ... with different features, and everything above them again: on two
cores each README command cost 6-8 minutes of rebuilding. Cargo's own fix
(`resolver.feature-unification = "workspace"`) is still nightly-only, so this does what
cargo-hakari does (a "workspace-hack" crate every build depends on, through starvla-core), but only
over the builds users run here (cargo-hakari also unifies `--all-features`, which would compile the
CUDA and wgpu backends into every CPU build).

It asks cargo for the unit graph of each build below, finds the third-party packages built with
different features by different builds, and lists each with the union of its features (target
side in [dependencies], build-script/proc-macro side in [build-dependencies]). Run it after
changing a dependency or a feature; it then checks that the builds agree on every package:

    python3 scripts/workspace-hack.py [--check]

--check exits 1 when the file is out of date (without writing it).
"""

import json
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HACK = ROOT / "starvla-workspace-hack" / "Cargo.toml"
TRIPLE = "x86_64-unknown-linux-gnu"
MEMBERS = ["starvla-core", "starvla-models", "starvla-data", "starvla-sim", "starvla-serve", "starvla-train", "starvla-bench", "starvla-tests"]

# The builds users run: the README's commands (release), the tests (dev), one crate at a time.
BUILDS = [
    ["build", "--release", "-p", "starvla-train"],
    ["build", "--release", "-p", "starvla-models", "--bin", "starvla-vlm"],
    ["build", "--release", "-p", "starvla-data"],
    ["build", "--release", "-p", "starvla-serve"],
    ["build", "--release", "-p", "starvla-sim"],
    ["build", "--release", "--workspace"],
    ["test", "--workspace", "--no-run"],
    ["check", "--workspace"],
] + [["test", "-p", m, "--no-run"] for m in MEMBERS]

# The builds one README run makes one after the other (.ci/run): they must also agree on the
# workspace's own libraries, or each rebuilds them and all that sits above them (a `default`
# feature named by one build and not by the other did that: minutes of release build). No list
# can fix that; the crates' feature declarations must.
README_BUILDS = BUILDS[:7]  # the README's release builds, the workspace build, the tests

# Never forced into every build: native libraries (FFmpeg, MuJoCo) that the GPU machine's build
# leaves out, and the GPU stacks themselves.
EXCLUDE_PREFIXES = ("ffmpeg", "mujoco", "burn", "cubecl", "cudarc", "wgpu", "naga", "starvla")

BEGIN = "### BEGIN GENERATED SECTION (scripts/workspace-hack.py)"
END = "### END GENERATED SECTION"


def unit_graph(args):
    env = dict(os.environ, __CARGO_TEST_CHANNEL_OVERRIDE_DO_NOT_USE_THIS="nightly")
    # The hack crate itself is left out of the query: the question is what the builds need.
    cmd = ["cargo", *args, "--target", TRIPLE, "--unit-graph", "-Z", "unstable-options"]
    out = subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def parse_pkg_id(pkg_id):
    # registry+https://github.com/rust-lang/crates.io-index#name@1.2.3 (or #1.2.3 when the
    # name is the last path segment, for path and git packages)
    source, _, frag = pkg_id.partition("#")
    if "@" in frag:
        name, version = frag.split("@", 1)
    else:
        name, version = source.rstrip("/").rsplit("/", 1)[-1], frag
    return source, name, version


def collect():
    """(name, version, side) -> list of feature sets, one per build that compiles it; and the
    same for the workspace's own libraries over the builds of README_BUILDS."""
    seen = defaultdict(list)
    members = defaultdict(list)
    for args in BUILDS:
        per_build = {}
        per_build_members = {}
        for unit in unit_graph(args)["units"]:
            kinds = unit["target"]["kind"]
            if unit["mode"] not in ("build", "check") or not ({"lib", "rlib", "proc-macro"} & set(kinds)):
                continue
            source, name, version = parse_pkg_id(unit["pkg_id"])
            side = "target" if unit["platform"] == TRIPLE else "host"
            if source.startswith("path+"):
                if args in README_BUILDS:
                    per_build_members.setdefault((name, version, side), set()).update(unit["features"])
                continue
            if not source.startswith("registry+") or name.startswith(EXCLUDE_PREFIXES):
                continue
            per_build.setdefault((name, version, side), set()).update(unit["features"])
        for key, feats in per_build.items():
            seen[key].append(frozenset(feats))
        for key, feats in per_build_members.items():
            members[key].append(frozenset(feats))
    return seen, members


def entry(name, version, feats, alias):
    fields = [f'version = "{version}"']
    if alias != name:
        fields.insert(0, f'package = "{name}"')
    if "default" not in feats:
        fields.append("default-features = false")
    listed = sorted(f for f in feats if f != "default")
    if listed:
        fields.append("features = [" + ", ".join(f'"{f}"' for f in listed) + "]")
    return f"{alias} = {{ " + ", ".join(fields) + " }"


def render(seen):
    versions = defaultdict(set)
    for name, version, _ in seen:
        versions[name].add(version)
    sections = {"target": [], "host": []}
    for (name, version, side), sets in sorted(seen.items()):
        if len(set(sets)) < 2:
            continue  # every build agrees already
        union = frozenset().union(*sets)
        alias = name if len(versions[name]) == 1 else f"{name}-{version.replace('.', '_')}"
        sections[side].append(entry(name, version, union, alias))
    lines = [BEGIN, "[dependencies]", *sections["target"], "", "[build-dependencies]", *sections["host"], END]
    return "\n".join(lines) + "\n"


def disagreements(seen):
    return sorted(f"{name} {version} ({side})" for (name, version, side), sets in seen.items() if len(set(sets)) > 1)


def main():
    check = "--check" in sys.argv[1:]
    text = HACK.read_text()
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END + "\n")
    # The builds' own needs, asked without the current list (it would hide them).
    empty = head + BEGIN + "\n[dependencies]\n\n[build-dependencies]\n" + END + "\n" + tail
    try:
        HACK.write_text(empty)
        new = head + render(collect()[0]) + tail
    finally:
        HACK.write_text(text)
    if new != text:
        if check:
            print(f"{HACK.relative_to(ROOT)} is out of date: run python3 scripts/workspace-hack.py", file=sys.stderr)
            return 1
        HACK.write_text(new)
        print(f"{HACK.relative_to(ROOT)} rewritten")
    # With the list in place every build must agree on every package's features.
    seen, members = collect()
    left = disagreements(seen)
    if left:
        print("still built with different features by different builds:", *left, sep="\n  ", file=sys.stderr)
        return 1
    left = disagreements(members)
    if left:
        print("workspace crates built with different features by the README's builds (make their",
              "feature declarations agree):", *left, sep="\n  ", file=sys.stderr)
        return 1
    print(f"{HACK.relative_to(ROOT)}: every build agrees on every dependency's features")
    return 0


if __name__ == "__main__":
    sys.exit(main())
