#!/usr/bin/env python3
"""Lengths of the Rust functions under src/ (issue 19: none longer than 120 lines).

    .ci/fn_lengths.py                 # every function of at least 60 lines, longest first
    .ci/fn_lengths.py --min 0         # every function
    .ci/fn_lengths.py --max 120       # exit 1 when a function is longer than 120 lines

A function's length counts the lines from its `fn` line to the line of its closing brace (the
signature, doc comments excluded). Braces are matched after blanking comments, string, raw string,
byte string and char literals, so `"{"` or `'}'` do not count; lifetimes (`'a`) are told apart
from char literals. Closures and nested `fn`s count in the function that holds them (a nested
`fn` is also listed on its own).
"""

import argparse
import os
import re
import sys

FN = re.compile(r"\bfn\s+([A-Za-z_][A-Za-z0-9_]*)")


def blank(src):
    """The source with comments and literals replaced by spaces (newlines kept)."""
    out = []
    i, n = 0, len(src)

    def keep_newlines(s):
        return "".join("\n" if c == "\n" else " " for c in s)

    while i < n:
        c = src[i]
        if src.startswith("//", i):
            j = src.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif src.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if src.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif src.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(keep_newlines(src[i:j]))
            i = j
        elif re.match(r"b?r#*\"", src[i:i + 260]) and not (i and (src[i - 1].isalnum() or src[i - 1] == "_")):
            m = re.match(r"b?r(#*)\"", src[i:])
            end = '"' + m.group(1)
            j = src.find(end, i + m.end())
            j = n if j < 0 else j + len(end)
            out.append(keep_newlines(src[i:j]))
            i = j
        elif c == '"' or (c == "b" and src.startswith('b"', i) and not (i and (src[i - 1].isalnum() or src[i - 1] == "_"))):
            j = i + (2 if c == "b" else 1)
            while j < n and src[j] != '"':
                j += 2 if src[j] == "\\" else 1
            j += 1
            out.append(keep_newlines(src[i:j]))
            i = j
        elif c == "'":
            # a char literal ('x', '\n', '\u{..}', '{') or a lifetime / label ('a)
            m = re.match(r"'(\\(u\{[0-9a-fA-F]+\}|x[0-9a-fA-F]{2}|.)|[^\\'])'", src[i:i + 12], re.S)
            if m:
                out.append(" " * m.end())
                i += m.end()
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def functions(path):
    with open(path, encoding="utf-8") as f:
        text = blank(f.read())
    line_of = [0] * (len(text) + 1)
    line = 1
    for k, c in enumerate(text):
        line_of[k] = line
        if c == "\n":
            line += 1
    line_of[len(text)] = line
    for m in FN.finditer(text):
        # the body starts at the first `{` after the signature; a `;` first means no body
        depth_paren = 0
        k = m.end()
        while k < len(text):
            c = text[k]
            if c in "([":
                depth_paren += 1
            elif c in ")]":
                depth_paren -= 1
            elif c == ";" and depth_paren == 0:
                k = -1
                break
            elif c == "{" and depth_paren == 0:
                break
            k += 1
        if k < 0 or k >= len(text):
            continue
        depth, j = 0, k
        while j < len(text):
            if text[j] == "{":
                depth += 1
            elif text[j] == "}":
                depth -= 1
                if depth == 0:
                    break
            j += 1
        start, end = line_of[m.start()], line_of[j]
        yield m.group(1), start, end - start + 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--min", type=int, default=60, help="list functions of at least this many lines")
    ap.add_argument("--max", type=int, help="fail when a function is longer than this")
    ap.add_argument("root", nargs="?", default=os.path.join(os.path.dirname(__file__), "..", "src"))
    args = ap.parse_args()
    rows = []
    for dirpath, _, files in os.walk(args.root):
        for name in files:
            if name.endswith(".rs"):
                path = os.path.join(dirpath, name)
                rel = os.path.relpath(path, os.path.join(args.root, ".."))
                rows += [(length, rel, start, fn) for fn, start, length in functions(path)]
    rows.sort(key=lambda r: (-r[0], r[1], r[2]))
    for length, rel, start, fn in rows:
        if length >= args.min:
            print(f"{length:5}  {rel}:{start}  {fn}")
    if args.max is not None:
        over = [r for r in rows if r[0] > args.max]
        if over:
            print(f"{len(over)} function(s) longer than {args.max} lines", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
