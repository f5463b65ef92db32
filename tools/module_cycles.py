#!/usr/bin/env python3
"""Import cycles among modules and among files, in the library and the binary.

    python3 tools/module_cycles.py [--verbose]

Two graphs, each checked for cycles (strongly connected components of more
than one node), exit status 1 if either has one:

- modules: the library's top-level modules (a file or folder directly under
  lib/src); an edge A -> B is any path into B from A's code;
- files: every .rs file of lib/src and src; an edge A -> B is a path in A's
  code (a `use` tree, `crate::`, `super::`, `self::`, or a child module's
  name) that names an item B defines. Paths are followed through `pub use`
  re-exports to the file that defines the item; a module's front page (its
  `pub use` lines) and its `mod` declarations are not edges, unless the
  file's own code (outside comments and strings) names what it re-exports.

Comment lines (starting with //) and unit-test modules are skipped; the binary's paths into the
library (`sssfactor::`) cannot close a cycle (the library never names the
binary) and are not followed.
"""

import re
import sys
from pathlib import Path

ROOTS = {"lib": Path("lib/src"), "bin": Path("src")}
CRATE_FILES = {"lib": "lib.rs", "bin": "main.rs"}
ITEM = re.compile(
    r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:unsafe\s+|async\s+|const\s+)*"
    r"(?:fn|struct|enum|trait|type|const|static|union|mod)\s+([A-Za-z_][A-Za-z0-9_]*)",
    re.M,
)
MACRO = re.compile(r"macro_rules!\s*([A-Za-z_][A-Za-z0-9_]*)")
USE = re.compile(r"^\s*(pub(?:\([^)]*\))?\s+)?use\s+([^;]+);", re.M | re.S)
MOD_DECL = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+([a-z_][a-z0-9_]*)\s*;", re.M)
PATH = re.compile(r"\b((?:crate|super|self)(?:::[A-Za-z_][A-Za-z0-9_]*)+)")


TESTS = re.compile(r"^#\[cfg\(test\)\]\s*\n\s*mod\s+\w+\s*\{", re.M)


def code_of(path):
    """A file's code: comment lines dropped, and its unit tests (an inline
    `#[cfg(test)] mod` at the end, whose `super::*` is the file itself)."""
    lines = path.read_text().splitlines()
    code = "\n".join(l for l in lines if not l.lstrip().startswith("//"))
    m = TESTS.search(code)
    return code[: m.start()] if m else code


def expand(tree):
    """`a::{b, c::{d, e as f}}` -> ['a::b', 'a::c::d', 'a::c::e']."""
    tree = re.sub(r"\s+", "", re.sub(r"\s+as\s+[A-Za-z_][A-Za-z0-9_]*", "", tree))
    i = tree.find("{")
    if i < 0:
        return [tree]
    prefix, inner = tree[:i], tree[i + 1 : tree.rfind("}")]
    parts, depth, cur = [], 0, ""
    for ch in inner:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += ch == "{"
        depth -= ch == "}"
        cur += ch
    parts.append(cur)
    out = []
    for p in filter(None, parts):
        for e in expand(p):
            out.append(prefix + e if e != "self" else prefix.rstrip(":"))
    return out


class Crate:
    def __init__(self, kind):
        self.root = ROOTS[kind]
        self.files = {}  # module path tuple -> file
        for f in sorted(self.root.rglob("*.rs")):
            rel = f.relative_to(self.root).with_suffix("")
            parts = list(rel.parts)
            if parts == [CRATE_FILES[kind][:-3]]:
                parts = []
            elif parts[-1] == "mod":
                parts = parts[:-1]
            self.files[tuple(parts)] = f
        self.module_of = {f: m for m, f in self.files.items()}
        self.code = {f: code_of(f) for f in self.files.values()}
        self.items = {f: set(ITEM.findall(c)) | set(MACRO.findall(c)) for f, c in self.code.items()}
        self.children = {f: set(MOD_DECL.findall(c)) for f, c in self.code.items()}
        # re-exports: file -> {name: absolute path}
        self.reexports = {}
        for f, c in self.code.items():
            r = {}
            for vis, tree in USE.findall(c):
                if not vis:
                    continue
                for p in expand(tree):
                    segs = self.absolute(f, p.split("::"))
                    if segs:
                        r[segs[-1]] = segs
            self.reexports[f] = r

    def absolute(self, f, segs):
        """A path in file f as absolute module segments, or None if outside."""
        here = list(self.module_of[f])
        if segs[0] == "crate":
            return segs[1:]
        if segs[0] == "self":
            return here + segs[1:]
        if segs[0] == "super":
            base = here
            while segs and segs[0] == "super":
                base = base[:-1]
                segs = segs[1:]
            return base + segs
        if segs[0] in self.children[f]:
            return here + segs
        return None

    def resolve(self, segs, depth=0):
        """The file defining the item an absolute path names."""
        if depth > 8:
            return None
        # the longest prefix that is a module
        for n in range(len(segs), -1, -1):
            mod = tuple(segs[:n])
            if mod in self.files:
                f = self.files[mod]
                rest = segs[n:]
                if not rest or rest[0] in self.items[f] or rest[0] == "*":
                    return f
                target = self.reexports[f].get(rest[0])
                if target and target != list(segs):
                    return self.resolve(target + rest[1:], depth + 1) or f
                return f
        return None

    def edges(self):
        graph = {f: set() for f in self.files.values()}
        for f, c in self.code.items():
            paths = []
            body = USE.sub("", c)
            # names in string literals are words, not uses
            words_out = re.sub(r'"(?:[^"\\]|\\.)*"', '""', body)
            for vis, tree in USE.findall(c):
                for p in expand(tree):
                    # a re-export is the module's front page, not a use,
                    # unless the file's own code names what it re-exports
                    name = p.split("::")[-1]
                    if not vis or re.search(rf"\b{re.escape(name)}\b", words_out):
                        paths.append(p)
            paths += PATH.findall(body)
            for child in self.children[f]:
                paths += re.findall(rf"(?<![:\w]){child}(?:::[A-Za-z_][A-Za-z0-9_]*)+", body)
            for p in paths:
                segs = self.absolute(f, [s for s in p.split("::") if s])
                if segs is None:
                    continue
                target = self.resolve(segs)
                if target and target != f:
                    graph[f].add(target)
        return graph


def cycles_of(graph):
    """Tarjan's strongly connected components of more than one node."""
    index, low, stack, on, sccs = {}, {}, [], set(), []
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [c for c in sccs if len(c) > 1]


def main():
    verbose = "--verbose" in sys.argv
    found = 0
    lib = Crate("lib")
    # modules: top-level modules of the library
    top = lambda f: lib.module_of[f][0] if lib.module_of[f] else None
    modules = {}
    for f, targets in lib.edges().items():
        m = top(f)
        if m is None:
            continue
        modules.setdefault(m, set())
        modules[m] |= {top(t) for t in targets if top(t) not in (None, m)}
    for m in sorted(modules):
        print(f"{m:<12} -> {', '.join(sorted(modules[m])) or '(nothing)'}")
    for c in cycles_of(modules):
        print("module cycle:", " <-> ".join(c))
        found += 1
    for kind in ("lib", "bin"):
        crate = lib if kind == "lib" else Crate("bin")
        graph = crate.edges()
        if verbose:
            for f in sorted(graph):
                print(f"{f} -> {', '.join(str(t) for t in sorted(graph[f]))}")
        for c in cycles_of(graph):
            print(f"file cycle ({kind}):", " <-> ".join(str(f) for f in c))
            found += 1
        print(f"{kind}: {len(graph)} files, {sum(len(v) for v in graph.values())} edges")
    print("no cycles" if not found else f"{found} cycle(s)")
    sys.exit(1 if found else 0)


if __name__ == "__main__":
    main()
