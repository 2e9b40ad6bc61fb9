#!/usr/bin/env python3
"""Largest differences between two results files of the same benchmark
(e.g. benches/linalg.rs with PODOKIN_BENCH_RESULTS=FILE, built at two
commits): per group (the entries of each top-level entry), the largest absolute difference of any
number, with its path, and the count of numbers compared. Structures must
match; a missing or extra entry is reported as a mismatch.

Usage: python3 scripts/compare-results.py BEFORE.json AFTER.json
"""
import json
import sys


def walk(a, b, path, out):
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            out.append((path, "keys differ"))
        for k in a.keys() & b.keys():
            walk(a[k], b[k], f"{path}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append((path, f"lengths {len(a)} / {len(b)}"))
        for i, (x, y) in enumerate(zip(a, b)):
            walk(x, y, f"{path}[{i}]", out)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        out.append((path, abs(a - b)))
    elif a != b:
        out.append((path, "values differ"))


def main():
    before = json.load(open(sys.argv[1]))
    after = json.load(open(sys.argv[2]))
    status = 0
    groups = []
    for top in sorted(before.keys() | after.keys()):
        a, b = before.get(top), after.get(top)
        if isinstance(a, dict) and isinstance(b, dict):
            groups += [(f"{top}.{k}", a.get(k), b.get(k)) for k in sorted(a.keys() | b.keys())]
        else:
            groups.append((top, a, b))
    for group, a, b in groups:
        found = []
        walk(a, b, group, found)
        bad = [f for f in found if isinstance(f[1], str)]
        nums = [f for f in found if not isinstance(f[1], str)]
        for path, why in bad:
            print(f"{path}: {why}")
            status = 1
        if nums:
            path, worst = max(nums, key=lambda f: f[1])
            print(f"{group}: {len(nums)} numbers, largest difference {worst:.3e} at {path}")
    return status


if __name__ == "__main__":
    sys.exit(main())
