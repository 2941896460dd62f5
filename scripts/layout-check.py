#!/usr/bin/env python3
"""The workspace's layout rules (ARCHITECTURE.md, "Rules of the layout"), checked on the sources.

1. No source file over 1000 lines outside tests.
2. No function over 150 lines outside tests and templates.
3. No import cycle between the modules of a crate, except the pairs listed in ALLOWED_CYCLES
   (each named, with its reason, in ARCHITECTURE.md).
4. No crate depends on what ARCHITECTURE.md says it must never depend on (FORBIDDEN, checked on
   `cargo metadata`: normal and build dependencies; dev-dependencies are the tests' business).

What counts as test code: files under a crate's `tests/`, `benches/`, `fuzz/` or `examples/`,
and the body of `#[cfg(test)]` modules (inline or declared `#[cfg(test)] mod x;`). Templates:
files under `templates/` (text the `opros new` command writes, not code of the crate).

The module graph: one node per module file of `src/` (binaries under `src/bin/` excluded). An edge
a -> b for every path into b that a's non-test code names (`use` lines and inline paths). A path is
resolved through re-exports to the module that defines the item, so `use crate::Component` counts
as a dependency on the module that defines `Component`, not on the crate root. A parent's
`pub use child::X` is the parent's table of contents, not a dependency of the parent's code, and
is not an edge; a `use child::x` the parent's own code calls is.

Usage: scripts/layout-check.py [-v]   (exit status 1 on any violation)
"""
import os
import re
import sys

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))
MAX_FILE = 1000
MAX_FN = 150
# Crate source roots of the workspace.
CRATES = ['src', 'rt-executor/src', 'shm-ports/src', 'profiles/src', 'cris/src', 'cris-sim/src',
          'components/src', 'latency-tests/src', 'test-kit/src', 'rundir/src']
# Cycles accepted: frozenset of module names -> reason (keep in step with ARCHITECTURE.md).
ALLOWED_CYCLES = {}
# Package -> dependencies it must never have (normal or build). "opros-*" is any workspace crate
# except the leaves in LEAVES, which every crate may use.
LEAVES = {'opros-rundir'}
FORBIDDEN = {
    # The per-user runtime directory: a leaf every part uses (locks, iceoryx2 root, runs).
    'opros-rundir': ['opros-*', 'iceoryx2', 'zenoh', 'tokio'],
    'opros-rt-executor': ['opros-*', 'iceoryx2', 'zenoh', 'tokio', 'quick-xml', 'socketcan'],
    'opros-shm-ports': ['opros-profiles', 'opros-cris', 'opros-cris-sim', 'opros-components',
                        'opros', 'opros-test-kit', 'quick-xml'],
    'opros-profiles': ['opros-shm-ports', 'opros-cris', 'opros-cris-sim', 'opros-components',
                       'opros', 'opros-test-kit', 'iceoryx2', 'zenoh'],
    'opros-cris': ['opros-*', 'iceoryx2', 'zenoh'],
    'opros-cris-sim': ['opros-rt-executor', 'opros-shm-ports', 'opros-profiles',
                       'opros-components', 'opros', 'opros-test-kit', 'iceoryx2', 'zenoh'],
    'opros-components': ['opros-shm-ports', 'opros-profiles', 'opros', 'opros-test-kit',
                         'opros-cris-sim', 'iceoryx2', 'zenoh'],
    'opros-test-kit': ['opros-shm-ports', 'opros-profiles', 'opros-cris', 'opros-components',
                       'opros'],
    'opros': ['opros-test-kit', 'opros-cris-sim', 'iceoryx2'],
    # Not published; measures everything against raw iceoryx2.
    'opros-benches': [],
}
# Dependencies allowed only as optional (behind a feature).
OPTIONAL_ONLY = {'opros-shm-ports': ['zenoh'], 'opros': ['zenoh']}
SKIP_DIRS = {'target', '.git', '.venv', 'node_modules', 'tests', 'benches', 'fuzz', 'examples',
             'templates'}
VERBOSE = '-v' in sys.argv


RAW_STRING = re.compile(r'b?r(#*)"')
CHAR_LITERAL = re.compile(r"b?'(\\(x[0-9a-fA-F]{2}|u\{[0-9a-fA-F]+\}|.)|[^\\'])'")
_STRIPPED = {}


def strip_literals(text):
    """Blanks comments, string and char literals (keeping newlines) so braces can be counted.
    Each file is read by several checks: the result is kept per text."""
    if text not in _STRIPPED:
        _STRIPPED[text] = _strip_literals(text)
    return _STRIPPED[text]


def _strip_literals(text):
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith('//', i):
            j = text.find('\n', i)
            j = n if j < 0 else j
            i = j
            continue
        if text.startswith('/*', i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith('/*', j):
                    depth, j = depth + 1, j + 2
                elif text.startswith('*/', j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append('\n' * text.count('\n', i, j))
            i = j
            continue
        m = RAW_STRING.match(text, i) if c in 'br' else None
        if m and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == '_')):
            end = '"' + m.group(1)
            j = text.find(end, m.end())
            j = n if j < 0 else j + len(end)
            out.append('""' + '\n' * text.count('\n', i, j))
            i = j
            continue
        if c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == '\\' else 1
            out.append('""' + '\n' * text.count('\n', i, j))
            i = j + 1
            continue
        m = CHAR_LITERAL.match(text, i) if c in "b'" else None
        if m:
            out.append("' '")
            i = m.end()
            continue
        out.append(c)
        i += 1
    return ''.join(out)


def test_spans(lines):
    """Line ranges [start, end] of `#[cfg(test)] mod x { ... }` blocks, and names of `mod x;`."""
    spans, decls = [], set()
    for i, l in enumerate(lines):
        if l.strip() != '#[cfg(test)]' or i + 1 >= len(lines):
            continue
        nxt = lines[i + 1].strip()
        m = re.match(r'(pub(\([a-z]+\))? )?mod (\w+);', nxt)
        if m:
            decls.add(m.group(3))
            continue
        if re.match(r'(pub(\([a-z]+\))? )?mod \w+ \{', nxt):
            depth, j = 0, i + 1
            while j < len(lines):
                depth += lines[j].count('{') - lines[j].count('}')
                if depth <= 0:
                    break
                j += 1
            spans.append((i, j))
    return spans, decls


def source_files():
    for dp, dns, fns in os.walk(ROOT):
        dns[:] = [d for d in dns if d not in SKIP_DIRS and not d.startswith('.')]
        for f in fns:
            if f.endswith('.rs'):
                yield os.path.join(dp, f)


def test_only_files():
    """Files declared only under #[cfg(test)] (`#[cfg(test)] mod tests;`)."""
    out = set()
    for path in source_files():
        lines = strip_literals(open(path).read()).split('\n')
        _, decls = test_spans(lines)
        base = path[:-3] if not path.endswith(('mod.rs', 'lib.rs', 'main.rs')) \
            else os.path.dirname(path)
        for d in decls:
            for cand in (os.path.join(base, d + '.rs'), os.path.join(base, d, 'mod.rs')):
                out.add(cand)
            out.add(os.path.join(base, d) + os.sep)
    return out


def is_test_file(path, test_only):
    return path in test_only or any(path.startswith(p) for p in test_only if p.endswith(os.sep))


def check_sizes(test_only):
    bad = []
    fn_re = re.compile(r'^\s*(pub(\([^)]*\))?\s+)?((const|async|unsafe|extern\s+"C")\s+)*fn\s+(\w+)')
    for path in sorted(source_files()):
        if is_test_file(path, test_only):
            continue
        rel = os.path.relpath(path, ROOT)
        raw = open(path).read()
        nlines = raw.count('\n')
        if nlines > MAX_FILE:
            bad.append(f'{rel}: {nlines} lines (at most {MAX_FILE} outside tests)')
        lines = strip_literals(raw).split('\n')
        spans, _ = test_spans(lines)
        in_test = lambda k: any(a <= k <= b for a, b in spans)
        for k, l in enumerate(lines):
            m = fn_re.match(l)
            if not m or in_test(k):
                continue
            # The body starts at the first `{` after the signature (a `;` first: no body).
            depth, start, j = 0, None, k
            while j < len(lines):
                seg = lines[j] if j != k else l[m.end():]
                for ch in seg:
                    if start is None and ch == ';' and depth == 0:
                        start = -1
                        break
                    if ch == '{':
                        if start is None:
                            start = j
                        depth += 1
                    elif ch == '}':
                        depth -= 1
                if start == -1 or (start is not None and depth == 0):
                    break
                j += 1
            if start is None or start == -1:
                continue
            length = j - k + 1
            if length > MAX_FN:
                bad.append(f'{rel}:{k + 1}: fn {m.group(5)} is {length} lines '
                           f'(at most {MAX_FN} outside tests)')
    return bad


def crate_modules(src):
    mods = {}
    for dp, _, fns in os.walk(src):
        for f in fns:
            if not f.endswith('.rs'):
                continue
            rel = os.path.relpath(os.path.join(dp, f), src)
            parts = rel[:-3].split(os.sep)
            if parts[0] == 'bin':
                continue
            if parts[-1] == 'mod':
                parts = parts[:-1]
            if parts in (['lib'], ['main']):
                parts = []
            mods[tuple(parts)] = os.path.join(dp, f)
    return mods


USE_RE = re.compile(r'\b(pub(?:\([a-z]+\))?\s+)?use\s+([^;]+);', re.S)


def flatten_use(tree):
    """`a::{b, c::{d, e as f}}` -> [('a::b', 'b'), ('a::c::d', 'd'), ('a::c::e', 'f')]."""
    tree = re.sub(r'\s*::\s*', '::', re.sub(r'\s+', ' ', tree)).strip()

    def split_top(s):
        parts, depth, cur = [], 0, ''
        for ch in s:
            if ch == ',' and depth == 0:
                parts.append(cur.strip())
                cur = ''
                continue
            depth += ch == '{'
            depth -= ch == '}'
            cur += ch
        if cur.strip():
            parts.append(cur.strip())
        return parts

    m = re.match(r'^(.*?)::\{(.*)\}$', tree)
    if m:
        out = []
        for p in split_top(m.group(2)):
            if p == 'self':
                out.append((m.group(1), m.group(1).split('::')[-1]))
            else:
                out += [(m.group(1) + '::' + a, b) for a, b in flatten_use(p)]
        return out
    if tree.startswith('{') and tree.endswith('}'):
        return [x for p in split_top(tree[1:-1]) for x in flatten_use(p)]
    if tree.endswith('*'):
        return [(tree, '*')]
    path, _, alias = tree.partition(' as ')
    return [(path.strip(), alias.strip() or path.strip().split('::')[-1])]


def module_graph(src):
    mods = crate_modules(src)
    test_only = test_only_files()
    texts = {}
    for m, f in list(mods.items()):
        if is_test_file(f, test_only):
            del mods[m]
            continue
        lines = strip_literals(open(f).read()).split('\n')
        spans, _ = test_spans(lines)
        texts[m] = '\n'.join('' if any(a <= k <= b for a, b in spans) else l
                             for k, l in enumerate(lines))

    def absolute(mod, path):
        segs = path.split('::')
        if segs[0] == 'crate':
            return (), segs[1:]
        base = mod
        if segs[0] in ('self', 'super'):
            if segs[0] == 'self':
                segs = segs[1:]
            while segs and segs[0] == 'super':
                base, segs = base[:-1], segs[1:]
            return base, segs
        # A bare path: relative to this module when it names a child module.
        if base + (segs[0],) in mods:
            return base, segs
        return None

    # Re-exports: (module, name) -> path of the original, and which modules they come from.
    exports, facade = {}, set()
    for m, t in texts.items():
        for u in USE_RE.finditer(t):
            if not u.group(1):
                continue
            for path, alias in flatten_use(u.group(2)):
                if alias == '*':
                    continue
                a = absolute(m, path)
                if a is None:
                    continue
                exports[(m, alias)] = a

    def resolve(base, segs, seen=0):
        cur = base
        for k, s in enumerate(segs):
            if cur + (s,) in mods:
                cur = cur + (s,)
                continue
            if (cur, s) in exports and seen < 20:
                b, rest = exports[(cur, s)]
                return resolve(b, list(rest) + segs[k + 1:], seen + 1)
            return cur
        return cur

    edges = {m: set() for m in mods}
    for m, t in texts.items():
        used = set()
        for u in USE_RE.finditer(t):
            for path, alias in flatten_use(u.group(2)):
                a = absolute(m, path.replace('::*', ''))
                if a is None:
                    continue
                tgt = resolve(*a)
                # A parent's `pub use child::...` is its table of contents.
                if u.group(1) and tgt[:len(m)] == m:
                    continue
                if tgt != m:
                    edges[m].add(tgt)
        body = USE_RE.sub('', t)
        for p in re.finditer(r'\b((?:crate|super|self)(?:::\w+)+)', body):
            a = absolute(m, p.group(1))
            if a is None:
                continue
            tgt = resolve(*a)
            if tgt != m:
                edges[m].add(tgt)
        # Bare paths into child modules (`child::f()` in the parent's code).
        for p in re.finditer(r'(?<![:\w])(\w+)::\w+', body):
            if m + (p.group(1),) in mods:
                tgt = resolve(m, [p.group(1)] + [])
                edges[m].add(tgt)
    return mods, edges


def sccs(mods, edges):
    idx, low, on, st, out, n = {}, {}, set(), [], [], [0]
    sys.setrecursionlimit(10000)

    def sc(v):
        idx[v] = low[v] = n[0]
        n[0] += 1
        st.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in mods:
                continue
            if w not in idx:
                sc(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], idx[w])
        if low[v] == idx[v]:
            c = []
            while True:
                w = st.pop()
                on.discard(w)
                c.append(w)
                if w == v:
                    break
            if len(c) > 1:
                out.append(c)

    for v in sorted(mods):
        if v not in idx:
            sc(v)
    return out


def name(crate, m):
    return crate + '::' + '::'.join(m) if m else crate


def check_cycles():
    bad = []
    for src in CRATES:
        crate = os.path.dirname(src) or 'opros'
        mods, edges = module_graph(os.path.join(ROOT, src))
        if VERBOSE:
            for m in sorted(edges):
                print(name(crate, m), '->', ', '.join(sorted(name(crate, e) for e in edges[m])))
        for c in sccs(mods, edges):
            names = frozenset(name(crate, x) for x in c)
            if names in ALLOWED_CYCLES:
                continue
            detail = '; '.join(f'{name(crate, a)} -> {name(crate, b)}'
                               for a in sorted(c) for b in sorted(edges[a]) if b in c)
            bad.append(f'import cycle: {", ".join(sorted(names))} ({detail})')
    return bad


def check_dependencies():
    import json
    import subprocess
    meta = json.loads(subprocess.run(
        ['cargo', 'metadata', '--no-deps', '--format-version', '1', '--locked', '--offline'],
        cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    bad = []
    members = {p['name'] for p in meta['packages']}
    for pkg in meta['packages']:
        rules = FORBIDDEN.get(pkg['name'])
        if rules is None and pkg['name'].startswith('opros'):
            bad.append(f"{pkg['name']}: no dependency rule (add it to FORBIDDEN and ARCHITECTURE.md)")
            continue
        for d in pkg['dependencies']:
            if d['kind'] == 'dev':
                continue
            for r in rules or []:
                hit = (d['name'] in members and d['name'] != pkg['name']
                       and d['name'] not in LEAVES) if r == 'opros-*' \
                    else d['name'] == r
                if hit:
                    bad.append(f"{pkg['name']} depends on {d['name']}, which it must never")
            if d['name'] in OPTIONAL_ONLY.get(pkg['name'], []) and not d.get('optional'):
                bad.append(f"{pkg['name']}: {d['name']} must stay optional (behind a feature)")
    return bad


def main():
    test_only = test_only_files()
    bad = check_sizes(test_only) + check_cycles() + check_dependencies()
    for b in bad:
        print(b)
    print(f'layout-check: {len(bad)} violation(s)')
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
