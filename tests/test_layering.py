"""The packages' layering, read from their imports: cga ← service ← api, no cycle, no
private name crossing a module.

Every ``import`` and ``from … import`` of ``cga/``, ``service/`` and ``api/`` counts,
function-level ones included (a lazy import is a dependency all the same). The rules:

* ``cga/`` imports nothing of ours (numpy and the standard library only);
* ``service/`` never imports ``api/``, nor FastAPI or pydantic;
* no import cycle among the modules;
* no private name (``_name``) is imported from another module, and a private module
  (``_layout``) only by the modules of its own package;
* a router (``api/routers/*``) is imported by the app that mounts it (``api.main``)
  and its own package only: what two entry points share lives in a module of its own;
* no module of the three packages over :data:`MAX_MODULE_LINES` lines, no function of
  ``cga/`` or ``service/`` over :data:`MAX_FUNCTION_LINES` (a longer one is split).

Violations that ``api/`` still has would be listed in :data:`API_ALLOWANCES`, each by
importer, imported module and name: any other violation fails, and an allowance that
no longer occurs fails too (so the list only shrinks; it is empty).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cga", "service", "api")

#: Known violations in api/ (importer, imported module, name; a cycle is named by the
#: edge that closes it, with the name "cycle"): none left.
API_ALLOWANCES: set[tuple[str, str, str]] = set()
_ROUTERS = "api.routers"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 60
_MOUNTS_ROUTERS = ("api.main", _ROUTERS)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            out[_module_name(path)] = path
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES.get(name, Path()).name == "__init__.py"


def _resolve(importer: str, node: ast.ImportFrom) -> str:
    """The absolute module a ``from … import`` names (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    base = importer.split(".")
    base = base if _is_package(importer) else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(importer: str, path: Path):
    """``(imported module, name or None, line)`` for every import of a module."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None, node.lineno
        elif isinstance(node, ast.ImportFrom):
            module = _resolve(importer, node)
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                if sub in MODULES:  # a submodule, imported by name
                    yield sub, None, node.lineno
                else:
                    yield module, alias.name, node.lineno


def _ours(module: str) -> bool:
    return module.split(".")[0] in PACKAGES


def _private_module(module: str) -> str | None:
    """The package a private module belongs to (None for a public module)."""
    parts = module.split(".")
    for i, part in enumerate(parts):
        if part.startswith("_") and part != "__init__":
            return ".".join(parts[:i])
    return None


def _package_of(module: str) -> str:
    return module if _is_package(module) else module.rpartition(".")[0]


def _violations() -> set[tuple[str, str, str]]:
    found = set()
    graph: dict[str, set[str]] = {name: set() for name in MODULES}
    for importer, path in MODULES.items():
        top = importer.split(".")[0]
        for module, name, _ in _imports(importer, path):
            root = module.split(".")[0]
            if top == "cga" and root not in ("cga", "numpy", "__future__") and (
                _ours(module) or root in ("service", "api")
            ):
                found.add((importer, module, name or "*"))
            if top == "service" and root in ("api", "fastapi", "pydantic", "starlette"):
                found.add((importer, module, name or "*"))
            if not _ours(module):
                continue
            if module in MODULES and module != importer:
                graph[importer].add(module)
            if name and name.startswith("_") and module != importer:
                found.add((importer, module, name))
            owner = _private_module(module)
            if owner is not None and not _package_of(importer).startswith(owner):
                found.add((importer, module, name or "*"))
            if module.startswith(_ROUTERS + ".") and not importer.startswith(_MOUNTS_ROUTERS):
                found.add((importer, module, name or "*"))
    for edge in _cycle_edges(graph):
        found.add((*edge, "cycle"))
    return found


def _cycle_edges(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    """The edges that close a cycle in a depth-first walk (empty: no cycle)."""
    state: dict[str, int] = {}
    closing: set[tuple[str, str]] = set()

    def visit(node: str) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                closing.add((node, nxt))
            elif nxt not in state:
                visit(nxt)
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return closing


VIOLATIONS = _violations()


@pytest.mark.parametrize("package", ["cga", "service"])
def test_cga_and_service_keep_the_layering(package):
    mine = sorted(v for v in VIOLATIONS if v[0].split(".")[0] == package)
    assert mine == []


def test_api_has_no_violation_but_the_listed_ones():
    api = {v for v in VIOLATIONS if v[0].split(".")[0] == "api"}
    assert sorted(api - API_ALLOWANCES) == [], "new violations in api/"
    assert sorted(API_ALLOWANCES - api) == [], "allowances no longer needed: drop them"


def test_the_checks_see_what_they_look_for(tmp_path):
    """The reader resolves relative imports, submodules and private names, and the
    walk finds a cycle of three."""
    assert ("service.collision.contacts", "service.collision.broadphase") in {
        (importer, module)
        for importer, path in MODULES.items()
        for module, _, _ in _imports(importer, path)
    }
    assert _private_module("service.collision._layout") == "service.collision"
    assert _private_module("service.collision.spheres") is None
    assert _cycle_edges({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == {("c", "a")}
    assert _cycle_edges({"a": {"b"}, "b": {"c"}, "c": set()}) == set()


def _long_functions(path: Path) -> list[tuple[str, int]]:
    """The functions (methods and nested ones included) of ``path`` over
    :data:`MAX_FUNCTION_LINES`, from ``def`` to the last line (the docstring counted,
    decorators not)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if (n := node.end_lineno - node.lineno + 1) > MAX_FUNCTION_LINES:
                out.append((node.name, n))
    return out


def test_modules_and_functions_stay_short():
    long_modules = {
        name: n
        for name, path in MODULES.items()
        if (n := path.read_text().count("\n")) > MAX_MODULE_LINES
    }
    assert long_modules == {}
    long_functions = {
        name: found
        for name, path in MODULES.items()
        if name.split(".")[0] in ("cga", "service") and (found := _long_functions(path))
    }
    assert long_functions == {}


def test_the_length_check_counts_what_it_should(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES - 1))
    path = tmp_path / "m.py"
    path.write_text(f"@decorator\ndef short():\n{body}\n")
    assert _long_functions(path) == []
    path.write_text(f"@decorator\ndef long():\n{body}\n    x = 0\n")
    assert _long_functions(path) == [("long", MAX_FUNCTION_LINES + 1)]
