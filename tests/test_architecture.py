"""The shape of the code, checked from its source (``ast``, nothing imported): the import graph of the
package, the device code and the tools has no cycle; dependencies point one way through the layers
scene -> model/state -> solvers -> simulation -> io/metrics -> runner -> cli; the device code in
``kernels/`` imports only itself and Warp; modules and functions stay small; and no test or tool changes
a package module's attributes (a choice is passed as a scene key or a constructor argument).
"""

from __future__ import annotations

import ast
import sys
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# the size rules hold for warp_sphdem/, kernels/ (functions exempt: a kernel is one device function) and tools/
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80

# Host layers, lowest first: a module may import its own layer and the ones below, never one above.
# The package's ``__init__`` (the public API) sits on top; the device code is checked on its own.
LAYERS = (
    ("scene", ("warp_sphdem.scene",)),
    ("model", ("warp_sphdem.model", "warp_sphdem.state")),
    ("solvers", ("warp_sphdem.solvers", "warp_sphdem.neighbors", "warp_sphdem.guard", "warp_sphdem.cohesion")),
    ("simulation", ("warp_sphdem.simulation", "warp_sphdem.parallel")),
    ("io", ("warp_sphdem.io", "warp_sphdem.metrics")),
    ("runner", ("warp_sphdem.runner", "warp_sphdem.run_watch", "warp_sphdem.run_report", "warp_sphdem.run_resume",
                "warp_sphdem.run_outputs")),
    # what the CLI runs beside a scene: benchmarks and the validation suite (they drive runs)
    ("tasks", ("warp_sphdem.benchmark", "warp_sphdem.bench", "warp_sphdem.validate", "warp_sphdem.validation_cases")),
    ("cli", ("warp_sphdem.cli", "warp_sphdem.__main__")),
    ("api", ("warp_sphdem",)),
)
KERNELS = "warp_sphdem.kernels"

# Known breaches: (rule, path) -> reason, where rule is "module" (lines), "function" (a function's lines) or
# "patch" (a test or tool setting a package module's attribute); PENDING_CYCLES: import cycles, as sorted
# module tuples. Each entry is a strict xfail: it fails as soon as the breach is gone, and the entry must
# then be removed.
PENDING: dict = {}
PENDING_CYCLES: dict = {}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[0] == "kernels":  # installed as warp_sphdem.kernels (pyproject's package-dir)
        parts = ["warp_sphdem", "kernels"] + parts[1:]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


@lru_cache(maxsize=None)
def modules() -> dict:
    """Module name -> path, for the package, the device code and the tools."""
    out = {}
    for top in ("warp_sphdem", "kernels", "tools"):
        for p in sorted((ROOT / top).rglob("*.py")):
            out[_module_name(p)] = p
    return out


@lru_cache(maxsize=None)
def tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def _imported(name: str, node, importer: str) -> list:
    """The known modules an import statement names (``from a import b`` is ``a.b`` where b is a module)."""
    mods = modules()
    found = []
    if isinstance(node, ast.Import):
        targets = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:  # relative import
            pkg = importer.split(".")
            if not modules()[importer].name == "__init__.py":
                pkg = pkg[:-1]
            pkg = pkg[: len(pkg) - node.level + 1]
            base = ".".join(pkg + ([base] if base else []))
        targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
    for t in targets:
        if importer.startswith("tools.") and f"tools.{t.split('.')[0]}" in mods:
            t = f"tools.{t}"  # a tool run as a script imports its neighbours by their bare name
        while t and t not in mods:
            t = t.rpartition(".")[0]
        if t:
            found.append(t)
    return found


@lru_cache(maxsize=None)
def graph() -> dict:
    """Module -> the known modules it imports anywhere in its body (deferred imports included)."""
    g = {}
    for name, path in modules().items():
        deps = set()
        for node in ast.walk(tree(path)):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps.update(_imported(name, node, name))
        deps.discard(name)
        g[name] = deps
    return g


def _third_party(path: Path) -> set:
    out = set()
    for node in ast.walk(tree(path)):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out - {"warp_sphdem", "__future__"}


def layer_of(name: str):
    best = None
    for i, (_, prefixes) in enumerate(LAYERS):
        for pre in prefixes:
            if (name == pre or name.startswith(pre + ".")) and (best is None or len(pre) > best[1]):
                best = (i, len(pre))
    return None if best is None else best[0]


def test_graph_sees_the_package():
    g = graph()
    assert "warp_sphdem.simulation" in g and "warp_sphdem.kernels.guard" in g and "tools.state_digest" in g
    assert "warp_sphdem.simulation" in g["warp_sphdem.runner"]
    assert "warp_sphdem.kernels.guard" in g["warp_sphdem.simulation"]  # ``from warp_sphdem.kernels import guard``


def _cycles(g: dict) -> list:
    """Strongly connected components of more than one module (Tarjan)."""
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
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

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    assert [c for c in _cycles(graph()) if tuple(c) not in PENDING_CYCLES] == []


@pytest.mark.parametrize("cycle", [pytest.param(c, id="-".join(c), marks=pytest.mark.xfail(strict=True, reason=r))
                                   for c, r in PENDING_CYCLES.items()])
def test_pending_cycle(cycle):
    assert list(cycle) not in _cycles(graph())


def test_every_package_module_has_a_layer():
    unplaced = [m for m in graph() if m.startswith("warp_sphdem") and not m.startswith(KERNELS)
                and layer_of(m) is None]
    assert unplaced == []


def layer_breaches(g: dict) -> list:
    bad = []
    for m, deps in g.items():
        lm = layer_of(m)
        if lm is None or m.startswith(KERNELS):
            continue
        for d in deps:
            ld = layer_of(d)
            if not d.startswith(KERNELS) and ld is not None and ld > lm:
                bad.append(f"{m} ({LAYERS[lm][0]}) imports {d} ({LAYERS[ld][0]})")
    return sorted(bad)


def test_layer_check_finds_an_upward_import():
    g = {"warp_sphdem.scene.loading": {"warp_sphdem.scene.config", "warp_sphdem.kernels.guard"},
         "warp_sphdem.io.usd": {"warp_sphdem.scene.loading"},
         "warp_sphdem.model": {"warp_sphdem.simulation"}}
    assert layer_breaches(g) == ["warp_sphdem.model (model) imports warp_sphdem.simulation (simulation)"]


def test_dependencies_point_down_the_layers():
    assert layer_breaches(graph()) == []


def test_device_code_imports_only_itself_and_warp():
    bad = []
    for m, path in modules().items():
        if not m.startswith(KERNELS):
            continue
        bad += [f"{m} imports {d}" for d in graph()[m] if not d.startswith(KERNELS)]
        # the standard library is allowed (Python-side helpers such as ``inspect``); no other package but Warp
        bad += [f"{m} imports {t}" for t in _third_party(path) - {"warp"} - set(sys.stdlib_module_names)]
    assert sorted(bad) == []


def _sized_files() -> list:
    """Every module the size rules apply to: the package, the device code and the tools."""
    return [p for _, p in sorted(modules().items())]


def _param(rule: str, path: Path):
    rel = path.relative_to(ROOT).as_posix()
    reason = PENDING.get((rule, rel))
    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
    return pytest.param(path, id=rel, marks=marks)


@pytest.mark.parametrize("path", [_param("module", p) for p in _sized_files()])
def test_module_size(path):
    n = len(path.read_text().splitlines())
    assert n <= MAX_MODULE_LINES, f"{path.relative_to(ROOT)}: {n} lines"


def long_functions(path: Path, limit: int = MAX_FUNCTION_LINES) -> list:
    out = []
    for node in ast.walk(tree(path)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > limit:
                out.append(f"{node.name} ({n} lines)")
    return out


def test_long_function_finder():
    p = ROOT / "tests" / "test_architecture.py"
    assert long_functions(p, limit=3)  # this file has functions longer than 3 lines
    assert long_functions(p) == []


@pytest.mark.parametrize("path", [_param("function", p) for p in _sized_files()
                                  if not _module_name(p).startswith(KERNELS)])
def test_function_size(path):
    assert long_functions(path) == []


def _module_aliases(t: ast.Module) -> dict:
    """Local names bound to package modules (``import warp_sphdem.x as y``, ``from warp_sphdem import x``)."""
    mods = modules()
    names = {}
    for node in ast.walk(t):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("warp_sphdem"):
                    if a.asname:  # import warp_sphdem.x as y: y is warp_sphdem.x
                        names[a.asname] = a.name
                    else:  # import warp_sphdem.x: the name bound is warp_sphdem
                        names["warp_sphdem"] = "warp_sphdem"
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("warp_sphdem"):
            for a in node.names:
                if f"{node.module}.{a.name}" in mods:
                    names[a.asname or a.name] = f"{node.module}.{a.name}"
    return names


def _is_module_ref(node, aliases: dict) -> bool:
    """``node`` names a package module: an alias, an attribute chain from one that is a module, or a string
    (``monkeypatch.setattr("warp_sphdem.x.NAME", ...)``)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value.startswith("warp_sphdem")
    chain = []
    while isinstance(node, ast.Attribute):
        chain.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name) or node.id not in aliases:
        return False
    full = ".".join([aliases[node.id]] + chain[::-1])
    return full in modules()


def module_patches(path: Path) -> list:
    """Places where ``path`` sets an attribute of a package module: ``monkeypatch.setattr(mod, ...)``,
    ``setattr(mod, ...)`` or ``mod.NAME = ...``."""
    t = ast.parse(path.read_text())
    aliases = _module_aliases(t)
    out = []
    for node in ast.walk(t):
        if isinstance(node, ast.Call) and node.args:
            f = node.func
            is_setattr = (isinstance(f, ast.Name) and f.id == "setattr") or (
                isinstance(f, ast.Attribute) and f.attr == "setattr")
            if is_setattr and _is_module_ref(node.args[0], aliases):
                out.append(f"{path.name}:{node.lineno}")
        elif isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for tg in targets:
                if isinstance(tg, ast.Attribute) and _is_module_ref(tg.value, aliases):
                    out.append(f"{path.name}:{node.lineno}")
    return sorted(out, key=lambda s: int(s.rpartition(":")[2]))


def test_patch_finder(tmp_path):
    p = tmp_path / "x.py"
    p.write_text("import warp_sphdem.simulation as s\nfrom warp_sphdem import simulation\n"
                 "from warp_sphdem.simulation import Simulation\n"
                 "def t(monkeypatch):\n    monkeypatch.setattr(s, 'A', 1)\n    simulation.B = 2\n"
                 "    monkeypatch.setattr('warp_sphdem.simulation.C', 3)\n    Simulation.x = 1\n"
                 "    monkeypatch.setattr(Simulation, 'y', 2)\n")
    assert module_patches(p) == ["x.py:5", "x.py:6", "x.py:7"]


@pytest.mark.parametrize("path", [_param("patch", p) for folder in ("tests", "tools")
                                  for p in sorted((ROOT / folder).rglob("*.py"))])
def test_no_test_or_tool_patches_a_package_module(path):
    assert module_patches(path) == []


def test_pending_entries_name_files():
    """A file renamed or removed takes its entry with it."""
    assert [p for _, p in PENDING if not (ROOT / p).is_file()] == []
    assert [c for c in PENDING_CYCLES if any(m not in modules() for m in c)] == []


def test_every_package_folder_is_installed():
    """pyproject.toml lists its packages by name (the kernels' folder maps onto warp_sphdem.kernels): every
    folder with an __init__.py must be in that list, or the installed wheel lacks it."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = set()
    for top, name in (("warp_sphdem", "warp_sphdem"), ("kernels", "warp_sphdem.kernels"),
                      ("validation", "warp_sphdem.validation_cases")):
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / top).parts
            found.add(".".join((name,) + rel))
    assert found <= listed, sorted(found - listed)
