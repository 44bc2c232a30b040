#!/usr/bin/env python3
"""Module cycles within each crate of the workspace (docs/ARCHITECTURE.md: dependencies point
one way). Module A depends on module B when A's files (tests and comments left out) name
`crate::B`. Prints each cycle (a strongly connected component of more than one module) and
their count; exits 1 when there is one.

usage: python3 scripts/module-cycles.py [WORKSPACE]
"""
import os, re, sys
root = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), '..')
total = 0
for crate in sorted(os.listdir(os.path.join(root, 'crates'))):
    src = os.path.join(root, 'crates', crate, 'src')
    mods = {}
    for dp, _, fs in os.walk(src):
        for f in fs:
            if not f.endswith('.rs') or dp != src and not dp.startswith(src): continue
            rel = os.path.relpath(os.path.join(dp, f), src)
            if rel in ('lib.rs', 'main.rs') or rel.startswith('bin/'): continue
            top = rel.split(os.sep)[0].removesuffix('.rs')
            text = open(os.path.join(dp, f)).read()
            text = re.sub(r'#\[cfg\(test\)\]\s*mod tests\s*\{.*', '', text, flags=re.S)
            text = re.sub(r'//[^\n]*', '', text)
            mods.setdefault(top, set())
            for m in re.findall(r'crate::([a-z_0-9]+)', text):
                mods[top].add(m)
            for grp in re.findall(r'use crate::\{([^}]*)\}', text):
                for m in re.findall(r'(?:^|[,\s])([a-z_0-9]+)(?=::|\s*[,}]|$)', grp):
                    mods[top].add(m)
    names = set(mods)
    g = {m: {d for d in deps if d in names and d != m} for m, deps in mods.items()}
    # Tarjan
    index = {}; low = {}; stack = []; on = set(); out = []; i = [0]
    def sc(v):
        index[v] = low[v] = i[0]; i[0] += 1; stack.append(v); on.add(v)
        for w in g[v]:
            if w not in index: sc(w); low[v] = min(low[v], low[w])
            elif w in on: low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop(); on.discard(w); comp.append(w)
                if w == v: break
            if len(comp) > 1: out.append(sorted(comp))
    sys.setrecursionlimit(10000)
    for v in g:
        if v not in index: sc(v)
    for c in out:
        total += 1
        print(f'{crate}: {" <-> ".join(c)}')
print(f'module cycles: {total}')
sys.exit(1 if total else 0)
