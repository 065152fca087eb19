"""The package's shape: no import circle inside covermove (imports inside functions count too), no module reaching
into another's private names, and docs/development.md naming every module there is."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "covermove"


def modules() -> dict[str, Path]:
    """Every module of the package by its dotted name (``covermove.route.cost``; a package by its ``__init__``)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def imports(name: str, path: Path, known: set[str]) -> set[tuple[str, frozenset[str]]]:
    """The covermove modules that ``name`` imports anywhere in its file, with the names it takes from each."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[tuple[str, frozenset[str]]] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "covermove":
                    found.add((_nearest(alias.name, known), frozenset()))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + [base]).strip(".")
            if base.split(".")[0] != "covermove":
                continue
            for alias in node.names:  # `from covermove.route import cost` imports the module covermove.route.cost
                full = f"{base}.{alias.name}"
                if full in known:
                    found.add((full, frozenset()))
                else:
                    found.add((_nearest(base, known), frozenset([alias.name])))
    return {(target, names) for target, names in found if target != name}


def _nearest(dotted: str, known: set[str]) -> str:
    while dotted not in known and "." in dotted:
        dotted = dotted.rpartition(".")[0]
    return dotted


def graph() -> dict[str, set[str]]:
    found = modules()
    known = set(found)
    edges: dict[str, set[str]] = {}
    for name, path in found.items():
        targets = {target for target, _ in imports(name, path, known)}
        # A package's __init__ is imported on the way to any of its modules: that is not an arrow of its own.
        edges[name] = {t for t in targets if not name.startswith(t + ".")}
    return edges


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_there_is_no_import_circle_inside_covermove():
    assert circles(graph()) == []


def test_the_circle_finder_finds_a_circle():
    """The check itself can fail: a made-up circle of three is found, a chain is not."""
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_module_takes_another_modules_private_names():
    found = modules()
    known = set(found)
    reach_ins = [
        f"{name} takes {sorted(names)} from {target}"
        for name, path in found.items()
        for target, names in imports(name, path, known)
        if any(n.startswith("_") and not n.endswith("__") for n in names) and not target.startswith(name + ".")
    ]
    assert reach_ins == []


def test_development_md_lists_every_module():
    """Every module of the package is named in docs/development.md's layout (as ``route/cost.py`` or a package as
    ``route/``), and every name there exists."""
    text = (ROOT / "docs" / "development.md").read_text(encoding="utf-8")
    layout = text.split("## The layout", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"^\s*- `([\w/]+(?:\.py|/))`", layout, flags=re.M))
    files = {str(path.relative_to(PACKAGE)) for path in PACKAGE.rglob("*.py")}
    files = {f for f in files if not f.endswith("__init__.py")} | {
        str(path.parent.relative_to(PACKAGE)) + "/" for path in PACKAGE.rglob("__init__.py") if path.parent != PACKAGE
    }
    assert sorted(files - listed) == []  # a module the page does not name
    assert sorted(listed - files) == []  # a name on the page that is not a module


def _used_names(path: Path) -> list[tuple[str, tuple[str, ...], int]]:
    """Every ``(module, names, line)`` a script takes from covermove: each name of a ``from covermove… import``, and
    each attribute read off a name so imported (``ruler.references``: ``("covermove", ("ruler", "references"))``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    used, aliases = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "covermove" and not node.level:
            for alias in node.names:
                used.append((node.module, (alias.name,), node.lineno))
                aliases[alias.asname or alias.name] = (node.module, (alias.name,))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "covermove" and alias.asname:
                    aliases[alias.asname] = (alias.name, ())
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
            module, names = aliases[node.value.id]
            used.append((module, (*names, node.attr), node.lineno))
    return used


def _resolve(module: str, names: tuple[str, ...]) -> object:
    """``module.names[0].names[1]…``, importing submodules on the way; ``AttributeError`` where one is missing."""
    import importlib

    target: object = importlib.import_module(module)
    for name in names:
        if not hasattr(target, name) and hasattr(target, "__path__"):
            try:
                importlib.import_module(f"{target.__name__}.{name}")
            except ImportError:
                pass
        target = getattr(target, name)
    return target


def test_the_benchmarks_and_scripts_use_only_names_covermove_has():
    """A benchmark is run by hand, rarely: a name it takes from covermove that a refactoring removed would only show
    hours into a run. Every imported name, and every attribute read off one, must exist."""
    missing = []
    for path in sorted([*(ROOT / "benchmarks").glob("*.py"), *(ROOT / "scripts").glob("*.py")]):
        for module, names, line in _used_names(path):
            try:
                _resolve(module, names)
            except (ImportError, AttributeError):
                missing.append(f"{path.name}:{line}: {module} has no {'.'.join(names)}")
    assert not missing, "\n".join(missing)
