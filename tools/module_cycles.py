#!/usr/bin/env python3
"""Import cycles among the library's top-level modules.

    python3 tools/module_cycles.py [lib/src]

A top-level module is a file or folder directly under lib/src. An edge
A -> B is any `crate::B` path in A's code (use lines, paths in code, doc
links excluded: lines starting with //). Prints each module's dependencies,
then every strongly connected component of more than one module (a cycle),
and exits 1 if there is one.
"""

import re
import sys
from pathlib import Path

root = Path(sys.argv[1] if len(sys.argv) > 1 else "lib/src")
modules = sorted(
    p.stem if p.is_file() else p.name
    for p in root.iterdir()
    if (p.is_file() and p.suffix == ".rs" and p.stem != "lib") or p.is_dir()
)
# `use crate::{a, b::c}` groups and plain `crate::a` paths
GROUP = re.compile(r"crate::\{([^}]*)\}", re.S)
PATH = re.compile(r"crate::([a-z_0-9]+)")


def deps_of(module):
    path = root / module
    files = [path.with_suffix(".rs")] if (root / f"{module}.rs").exists() else list(path.rglob("*.rs"))
    found = set()
    for f in files:
        code = "\n".join(l for l in f.read_text().splitlines() if not l.lstrip().startswith("//"))
        for group in GROUP.findall(code):
            found |= {g.strip().split("::")[0] for g in group.split(",") if g.strip()}
        found |= set(PATH.findall(code))
    return sorted(d for d in found if d in modules and d != module)


graph = {m: deps_of(m) for m in modules}
for m in modules:
    print(f"{m:<12} -> {', '.join(graph[m]) or '(nothing)'}")

# Tarjan's strongly connected components
index, low, stack, on, sccs = {}, {}, [], set(), []


def visit(v):
    index[v] = low[v] = len(index)
    stack.append(v)
    on.add(v)
    for w in graph[v]:
        if w not in index:
            visit(w)
            low[v] = min(low[v], low[w])
        elif w in on:
            low[v] = min(low[v], index[w])
    if low[v] == index[v]:
        comp = []
        while True:
            w = stack.pop()
            on.discard(w)
            comp.append(w)
            if w == v:
                break
        sccs.append(sorted(comp))


for m in modules:
    if m not in index:
        visit(m)
cycles = [c for c in sccs if len(c) > 1]
for c in cycles:
    print("cycle:", " <-> ".join(c))
print("no cycles" if not cycles else f"{len(cycles)} cycle(s)")
sys.exit(1 if cycles else 0)
