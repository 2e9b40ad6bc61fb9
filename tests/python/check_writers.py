#!/usr/bin/env python3
"""Check that podokin's TRC and .mot/.sto writers produce files OpenSim loads.

Usage: check_writers.py FILE [FILE ...]

Each FILE is loaded with OpenSim 4.x: `.trc` through
`opensim.TimeSeriesTableVec3`, `.mot`/`.sto` through both
`opensim.TimeSeriesTable` and `opensim.Storage`. When `FILE.expect.json`
exists beside it (the Rust test `writers_emit_files_for_the_opensim_check`
writes them into $PODOKIN_WRITER_OUT), the loaded table must also match it:
row count, column labels, first and last time, and the first row's values
(gaps as NaN). Exits non-zero on the first failure.

CI: PY=$(bash tests/python/ensure_venv.sh)
    PODOKIN_WRITER_OUT=$DIR cargo test --no-default-features --test formats_motion writers_emit
    $PY tests/python/check_writers.py $DIR/*.trc $DIR/*.mot $DIR/*.sto
"""
import json
import math
import os
import sys

import opensim


def close(a, b, tol=1e-9):
    if a is None or (isinstance(a, float) and math.isnan(a)):
        return b is None or (isinstance(b, float) and math.isnan(b))
    if b is None or (isinstance(b, float) and math.isnan(b)):
        return False
    return abs(a - b) <= tol * max(1.0, abs(a), abs(b))


def fail(path, msg):
    print(f"FAIL {path}: {msg}")
    sys.exit(1)


def check_trc(path, expect):
    table = opensim.TimeSeriesTableVec3(path)
    rows = table.getNumRows()
    labels = list(table.getColumnLabels())
    times = list(table.getIndependentColumn())
    print(f"ok   {path}: TimeSeriesTableVec3 {rows} rows x {len(labels)} markers")
    if expect is None:
        return
    if rows != expect["rows"]:
        fail(path, f"rows {rows} != {expect['rows']}")
    if labels != expect["columns"]:
        fail(path, f"labels differ: {labels[:5]}... vs {expect['columns'][:5]}...")
    if not close(times[0], expect["first_time"]) or not close(times[-1], expect["last_time"]):
        fail(path, f"times {times[0]}..{times[-1]}")
    units = table.getTableMetaDataAsString("Units")
    if units != expect["units"]:
        fail(path, f"Units {units!r} != {expect['units']!r}")
    row = table.getRowAtIndex(0)
    got = []
    for j in range(row.size()):
        v = row[j]
        got.extend([v.get(0), v.get(1), v.get(2)])
    for k, (g, w) in enumerate(zip(got, expect["first_row"])):
        if not close(g, w):
            fail(path, f"first row value {k}: {g} != {w}")


def check_mot(path, expect):
    table = opensim.TimeSeriesTable(path)
    rows = table.getNumRows()
    labels = list(table.getColumnLabels())
    times = list(table.getIndependentColumn())
    storage = opensim.Storage(path)
    srows = storage.getSize()
    slabels = [storage.getColumnLabels().get(i) for i in range(storage.getColumnLabels().getSize())]
    print(f"ok   {path}: TimeSeriesTable {rows} x {len(labels)}, Storage {srows} rows")
    if expect is None:
        return
    if rows != expect["rows"] or srows != expect["rows"]:
        fail(path, f"rows {rows}/{srows} != {expect['rows']}")
    if labels != expect["columns"]:
        fail(path, f"labels differ: {labels} vs {expect['columns']}")
    if slabels != ["time"] + expect["columns"]:
        fail(path, f"Storage labels differ: {slabels}")
    if storage.isInDegrees() != expect["in_degrees"]:
        fail(path, "inDegrees flag lost")
    if not close(times[0], expect["first_time"]) or not close(times[-1], expect["last_time"]):
        fail(path, f"times {times[0]}..{times[-1]}")
    row = table.getRowAtIndex(0)
    for k, w in enumerate(expect["first_row"]):
        if not close(row[k], w):
            fail(path, f"first row value {k}: {row[k]} != {w}")


def main(paths):
    if not paths:
        print(__doc__)
        return 2
    for path in paths:
        expect_path = path + ".expect.json"
        expect = None
        if os.path.exists(expect_path):
            with open(expect_path) as f:
                expect = json.load(f)
        try:
            if path.lower().endswith(".trc"):
                check_trc(path, expect)
            elif path.lower().endswith((".mot", ".sto")):
                check_mot(path, expect)
            else:
                fail(path, "expected a .trc, .mot or .sto file")
        except SystemExit:
            raise
        except Exception as e:  # OpenSim raises its own exception types
            fail(path, f"OpenSim could not load it: {e}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
