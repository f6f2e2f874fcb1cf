#!/usr/bin/env python3
"""Symbolises and summarises a `starvla-bench --profile FILE` sampling profile.

    python3 benches/symbolize_profile.py PROFILE BINARY [--top N] [--collapsed OUT]

BINARY is the unstripped build the device ran a stripped copy of (benches/pack_gpu_bench.sh keeps
it at target-gpu/release/starvla-bench). The main binary's frames (`m<k>+<offset>`) are resolved
with `addr2line -f -C -i` (inlined frames included); shared libraries' frames were resolved on the
device by their dynamic symbols. Prints, per thread: its samples, the functions by inclusive share
(each function counted once per stack) and by self share (the innermost frame, with its line). `--collapsed`
writes one `frame;frame;... count` line per stack, outermost first (flame-graph input).
"""

import argparse
import subprocess
import sys
from collections import Counter, defaultdict


def parse(path):
    modules, threads, stacks = {}, {}, []
    with open(path) as f:
        for line in f:
            if line.startswith("module "):
                _, k, bias, _ranges, name = line.rstrip("\n").split(" ", 4)
                modules[int(k)] = (int(bias, 16), name)
            elif line.startswith("thread "):
                _, tid, name = (line.rstrip("\n").split(" ", 2) + [""])[:3]
                threads[tid] = name
            elif line.startswith("stack "):
                parts = line.split()
                stacks.append((parts[1], int(parts[2]), parts[3:]))
    return modules, threads, stacks


def resolve_main(binary, offsets):
    """offset (int, already a return address minus one where needed) -> [innermost..outermost]."""
    if not offsets:
        return {}
    order = sorted(offsets)
    text = "\n".join(f"{o:x}" for o in order) + "\n"
    out = subprocess.run(["addr2line", "-f", "-C", "-i", "-a", "-e", binary], input=text,
                         capture_output=True, text=True, check=True).stdout.splitlines()
    result, current, i = {}, None, 0
    while i < len(out):
        line = out[i]
        if line.startswith("0x"):
            current = int(line, 16)
            result[current] = []
            i += 1
            continue
        func = line
        loc = out[i + 1] if i + 1 < len(out) else ""
        loc = loc.rsplit("/", 1)[-1]
        result[current].append(f"{short(func)} ({loc})" if func != "??" else f"?+{current:x}")
        i += 2
    return result


def short(func):
    """Drops generic arguments and hashes: `a::b::<T>::f` -> `a::b::f`."""
    out, depth = [], 0
    for ch in func:
        if ch == "<":
            depth += 1
        elif ch == ">":
            depth = max(0, depth - 1)
        elif depth == 0:
            out.append(ch)
    s = "".join(out).replace("::::", "::")
    if "::h" in s and len(s.rsplit("::h", 1)[-1]) == 16:
        s = s.rsplit("::h", 1)[0]
    return s


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("profile")
    ap.add_argument("binary")
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--collapsed")
    args = ap.parse_args()
    modules, threads, stacks = parse(args.profile)
    main_offsets = set()
    for _, _, frames in stacks:
        for depth, fr in enumerate(frames):
            if fr.startswith("m") and "+" in fr:
                off = int(fr.split("+", 1)[1], 16)
                main_offsets.add(off - 1 if depth > 0 else off)
    names = resolve_main(args.binary, main_offsets)

    def expand(depth, fr):
        if fr.startswith("m") and "+" in fr:
            off = int(fr.split("+", 1)[1], 16)
            return names.get(off - 1 if depth > 0 else off, [fr])
        return [fr.split("+", 1)[0] if fr.startswith("[") else fr]

    by_thread = defaultdict(list)
    for tid, count, frames in stacks:
        full = [f for d, fr in enumerate(frames) for f in expand(d, fr)]
        by_thread[tid].append((count, full))
    total = sum(c for _, c, _ in stacks)
    print(f"{total} samples, {len(by_thread)} threads")
    collapsed = []
    for tid, rows in sorted(by_thread.items(), key=lambda kv: -sum(c for c, _ in kv[1])):
        n = sum(c for c, _ in rows)
        print(f"\n== thread {tid} {threads.get(tid, '?')}: {n} samples ({100 * n / total:.1f}%)")
        incl, selff = Counter(), Counter()
        for count, full in rows:
            # Inclusive by function (a function met at several lines of one stack counts once).
            for f in {g.split(" (", 1)[0] for g in full}:
                incl[f] += count
            if full:
                selff[full[0]] += count
            collapsed.append((";".join([threads.get(tid, tid)] + full[::-1]), count))
        print("  inclusive:")
        for f, c in incl.most_common(args.top):
            print(f"  {100 * c / n:5.1f}%  {f}")
        print("  self:")
        for f, c in selff.most_common(args.top // 2):
            print(f"  {100 * c / n:5.1f}%  {f}")
    if args.collapsed:
        with open(args.collapsed, "w") as f:
            for line, count in collapsed:
                f.write(f"{line} {count}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
