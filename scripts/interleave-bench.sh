#!/usr/bin/env bash
# Runs two builds of a figure-printing benchmark alternately (A B A B ...)
# and prints, per figure, the median seconds of each, their ratio, and
# whether the fingerprints (the rest of each `figure` line) agree.
# Alternating spreads the machine's drift (other load, clock changes) over
# both builds alike.
#
# Usage: bash scripts/interleave-bench.sh BEFORE_BINARY AFTER_BINARY [REPEATS]
#   e.g. binaries of benches/linalg.rs built at two commits:
#   cargo bench --no-default-features --bench linalg --no-run  (prints the path)
set -euo pipefail
before="$1"
after="$2"
repeats="${3:-7}"
out="$(mktemp -d)"
for i in $(seq 1 "$repeats"); do
  "$before" | grep '^figure ' >>"$out/before"
  "$after" | grep '^figure ' >>"$out/after"
done
python3 - "$out/before" "$out/after" <<'EOF'
import statistics, sys
def read(path):
    times, prints = {}, {}
    for line in open(path):
        _, name, seconds, *rest = line.split(maxsplit=3)
        times.setdefault(name, []).append(float(seconds))
        prints.setdefault(name, set()).add(rest[0].strip() if rest else "")
    return times, prints
bt, bp = read(sys.argv[1])
at, ap = read(sys.argv[2])
print(f"{'figure':<20} {'before s':>10} {'after s':>10} {'after/before':>13}  runs  results")
for name in bt:
    b, a = statistics.median(bt[name]), statistics.median(at[name])
    same = "same" if bp[name] == ap[name] and len(bp[name]) == 1 else "DIFFER"
    print(f"{name:<20} {b:10.4f} {a:10.4f} {a / b:13.3f}  {len(bt[name]):4}  {same}")
    if same != "same":
        for label, p in (("before", bp[name]), ("after", ap[name])):
            for v in sorted(p):
                print(f"    {label}: {v}")
EOF
rm -rf "$out"
