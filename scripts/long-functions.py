#!/usr/bin/env python3
"""Lists the longest functions in src/ (issue 18: none over 150 lines).

Usage: python3 scripts/long-functions.py [--top N] [--max LINES]
Prints `lines  path:line  name`, longest first. With --max, exits 1 when
any function is longer than LINES (so a CI step can hold the line once the
long ones are split).

A function runs from its `fn` line to the brace that closes its body;
braces inside strings, raw strings, char literals and comments are skipped.
Nested functions and closures count towards the function that holds them.
"""
import argparse
import pathlib
import re
import sys

FN = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:const\s+)?(?:async\s+)?(?:unsafe\s+)?(?:extern\s+\"[^\"]*\"\s+)?fn\s+([A-Za-z_][A-Za-z0-9_]*)")


def code_chars(text):
    """Yields (index, char) of the characters outside comments and literals."""
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    i += 1
            continue
        m = re.match(r'b?r(#*)"', text[i:i + 12])
        if m and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            end = '"' + m.group(1)
            j = text.find(end, i + m.end())
            i = n if j < 0 else j + len(end)
            continue
        if c == '"':
            i += 1
            while i < n and text[i] != '"':
                i += 2 if text[i] == "\\" else 1
            i += 1
            continue
        if c == "'":
            # a char literal ('x', '\n', '\u{..}') and not a lifetime ('a)
            m = re.match(r"'(?:\\(?:u\{[0-9a-fA-F]+\}|x[0-9a-fA-F]{2}|.)|[^\\'])'", text[i:i + 12])
            if m:
                i += m.end()
                continue
        yield i, c
        i += 1


def functions(path):
    text = path.read_text(encoding="utf-8")
    line_starts = [0]
    for m in re.finditer("\n", text):
        line_starts.append(m.end())

    def line_of(idx):
        lo, hi = 0, len(line_starts) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if line_starts[mid] <= idx:
                lo = mid
            else:
                hi = mid - 1
        return lo + 1

    opens = []  # (brace depth at open, fn name, fn line)
    pending = None  # a fn header waiting for its body's `{` (or a `;`)
    depth = 0
    nesting = 0  # ( and [ open since the pending header: `[u8; 3]` is not its end
    out = []
    for idx, c in code_chars(text):
        if c == "f" and (idx == 0 or not (text[idx - 1].isalnum() or text[idx - 1] == "_")):
            ls = line_starts[line_of(idx) - 1]
            m = FN.match(text[ls:idx + 40])
            if m and ls + m.start(1) - 3 <= idx <= ls + m.start(1):
                pending = (m.group(1), line_of(idx))
                nesting = 0
        elif c in "([" and pending:
            nesting += 1
        elif c in ")]" and pending:
            nesting -= 1
        elif c == ";" and pending and nesting == 0:
            pending = None  # a declaration without a body (trait method)
        elif c == "{":
            if pending:
                opens.append((depth, pending[0], pending[1]))
                pending = None
            depth += 1
        elif c == "}":
            depth -= 1
            if opens and opens[-1][0] == depth:
                _, name, start = opens.pop()
                out.append((line_of(idx) - start + 1, start, name))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--max", type=int)
    a = ap.parse_args()
    root = pathlib.Path(__file__).resolve().parent.parent
    rows = []
    for p in sorted((root / "src").rglob("*.rs")):
        for lines, start, name in functions(p):
            rows.append((lines, f"{p.relative_to(root)}:{start}", name))
    rows.sort(key=lambda r: -r[0])
    for lines, where, name in rows[: a.top]:
        print(f"{lines:5d}  {where}  {name}")
    if a.max is not None:
        over = [r for r in rows if r[0] > a.max]
        print(f"{len(over)} of {len(rows)} functions over {a.max} lines", file=sys.stderr)
        return 1 if over else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
