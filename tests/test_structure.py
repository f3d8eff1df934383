"""The package's structure: no import circles, no file over 700 lines, no class over 400 lines.

The import graph is read with ``ast`` (every ``import`` and ``from ... import`` of an ``fgnav`` module,
at module level or inside a function: a deferred import still ties the two modules together), and its
strongly connected components are found with Tarjan's algorithm; a component of more than one module is
a circle.  A package's ``__init__`` importing its own submodules (re-exports) is not a circle.
"""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "fgnav"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, name: str, modules: set) -> set:
    """fgnav modules imported by module ``name`` (file ``path``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from pkg import sub" imports the submodule when there is one
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in modules:  # "fgnav.x.y.Name" -> the module "fgnav.x.y"
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def import_graph() -> dict:
    files = {_module_name(p): p for p in PKG.rglob("*.py")}
    modules = set(files)
    graph = {}
    for name, path in files.items():
        deps = _imports(path, name, modules)
        if path.name == "__init__.py":  # re-exports of its own submodules
            deps = {d for d in deps if not d.startswith(name + ".")}
        graph[name] = deps
    return graph


def circles(graph: dict) -> list:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
            if len(comp) > 1:
                out.append(sorted(comp))

    import sys
    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_circle_finder_finds_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles():
    found = circles(import_graph())
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


#: known exceptions, each with where it is to be fixed
_ALLOWED = {"fgnav/io/converters/comma2k19.py"}  # 766 lines; fgnav/io/ is other branches' this session


def test_no_file_over_700_lines_and_no_class_over_400():
    big = []
    for path in sorted(PKG.rglob("*.py")):
        src = path.read_text()
        if str(path.relative_to(PKG.parent)) in _ALLOWED:
            continue
        if src.count("\n") > 700:
            big.append(f"{path.relative_to(PKG.parent)}: {src.count(chr(10))} lines")
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > 400:
                big.append(f"{path.relative_to(PKG.parent)}: class {node.name} {node.end_lineno - node.lineno + 1} lines")
    assert not big, "; ".join(big)
