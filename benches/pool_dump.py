#!/usr/bin/env python3
"""The last state of cubecl's GPU memory pools from its memory log, and the slack per pool.

    python benches/pool_dump.py MEMORY_LOG OUT

MEMORY_LOG is what cubecl writes with `[memory.logger] file = "..."` and `level = "full"` in
`cubecl.toml`: at every new page it prints the whole memory management (persistent sizes, each
pool's pages with their free and used bytes). OUT gets the last such dump of the main GPU memory
(not the pinned host memory's) and, per pool, its pages' total, used and free bytes.
"""

import re
import sys

UNITS = {"B": 1, "KiB": 1 << 10, "MiB": 1 << 20, "GiB": 1 << 30, "TiB": 1 << 40,
         "KB": 1000, "MB": 1000 ** 2, "GB": 1000 ** 3, "TB": 1000 ** 4}


def size(text):
    value, unit = text.split()
    return float(value) * UNITS[unit]


def main():
    log, out = sys.argv[1], sys.argv[2]
    with open(log, errors="replace") as f:
        text = f.read()
    dumps = [d for d in text.split("# MemoryManagement") if '"Main GPU Memory"' in d[:300]]
    if not dumps:
        sys.exit(f"{log}: no dump of the main GPU memory (is the memory logger's level \"full\"?)")
    last = dumps[-1]
    end = last.find("\n[")  # the next log line after the dump, if any
    last = last if end < 0 else last[:end]
    lines = [f"{len(dumps)} dumps of the main GPU memory in {log}; the last:", "# MemoryManagement" + last, "", "per pool:"]
    pool = None
    totals = {}
    page = re.compile(r"Page .* => (\S+ \S+) free - (\S+ \S+) full - (\S+ \S+) total")
    for line in last.splitlines():
        if "Sliced Pool" in line or "Exclusive Pool" in line:
            pool = line.strip(" -")
            totals[pool] = [0, 0.0, 0.0, 0.0]
        m = page.search(line)
        if pool and m:
            t = totals[pool]
            t[0] += 1
            t[1] += size(m.group(1))
            t[2] += size(m.group(2))
            t[3] += size(m.group(3))
    for name, (n, free, full, total) in totals.items():
        lines.append(f"  {name}: {n} pages, {total / 2**20:.0f} MiB, used {full / 2**20:.0f}, free {free / 2**20:.0f}")
    with open(out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines[-len(totals) - 1:]))


if __name__ == "__main__":
    main()
