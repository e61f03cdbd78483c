"""The documentation stays true to the tree: the generated key reference is current, every docs/ file is
referenced and every one referenced exists, the README keeps its size and its set-up commands, every tool
answers ``--help``, and neither the package nor the tests import from tools/."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
TOOLS = sorted((ROOT / "tools").glob("*.py"))
# owned and referenced by their own tooling: the trade-off study and the architecture page
ALWAYS_KEPT = {"tradeoff.json", "tradeoff.png", "tradeoff.md", "ARCHITECTURE.md"}
DOC_FILE = re.compile(r"[\w.+-]+\.(?:json|png|md|csv|txt|svg|jpg)")
SETUP_RUN = "pip install . && warp-sphdem run ground-collapse"
SETUP_TEST = 'pip install ".[test,mpi]" && python -m pytest -q'


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _run(args, timeout=300):
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=_env(), capture_output=True, text=True,
                          timeout=timeout)


# -- the key reference -----------------------------------------------------------------------------------

def test_scene_reference_is_current():
    r = _run(["tools/scene_reference.py", "--check"])
    assert r.returncode == 0, r.stdout + r.stderr


def test_scene_reference_check_fails_on_a_stale_file(tmp_path):
    stale = tmp_path / "scene-reference.md"
    stale.write_text((DOCS / "scene-reference.md").read_text().replace("| `kappa` |", "| `kapa` |"))
    r = _run(["tools/scene_reference.py", "--check", "--out", str(stale)])
    assert r.returncode == 1, r.stdout + r.stderr
    assert "stale" in r.stderr


def test_scene_reference_lists_every_schema_key():
    sys.path.insert(0, str(ROOT))
    import dataclasses
    import typing

    from warp_sphdem.scene import schema

    text = (DOCS / "scene-reference.md").read_text()
    missing = []

    def walk(cls, prefix):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            typ = hints[f.name]
            key = f"{prefix}.{f.name}" if prefix else f.name
            inner = typing.get_args(typ)[0] if typing.get_origin(typ) is list else None
            if dataclasses.is_dataclass(typ):
                walk(typ, key)
            elif inner is not None and dataclasses.is_dataclass(inner):
                walk(inner, key)
            else:
                table = f"[[{prefix}]]" if prefix and f"`[[{prefix}]]`" in text else f"[{prefix}]"
                section = text.split(f"## `{table}`", 1)[1].split("\n## ", 1)[0] if prefix else text
                if f"| `{f.name}` |" not in section:
                    missing.append(key)

    walk(schema.Scene, "")
    assert not missing, f"keys missing from docs/scene-reference.md: {missing}"


# -- docs/ holds what is referenced, and what is referenced is there ------------------------------------

def _referencing_texts():
    """(path, text) of README.md, docs/*.md and validation/**/README.md (the last may not exist)."""
    out = [(README, README.read_text())]
    out += [(p, p.read_text()) for p in sorted(DOCS.glob("*.md"))]
    validation = ROOT / "validation"
    if validation.is_dir():
        out += [(p, p.read_text()) for p in sorted(validation.rglob("README.md"))]
    return out


def _referenced_docs_files(texts=None) -> set[str]:
    names = set()
    for path, text in (_referencing_texts() if texts is None else texts):
        # README and validation pages name docs/X; pages inside docs/ may also name their neighbours bare
        found = set(re.findall(r"docs/(" + DOC_FILE.pattern + ")", text))
        if path.parent == DOCS:
            found |= set(DOC_FILE.findall(text))
            found.discard(path.name)  # a page does not keep itself
        names |= found
    return names


def test_every_docs_file_is_referenced():
    present = {p.name for p in DOCS.iterdir() if p.is_file()}
    unreferenced = sorted(present - _referenced_docs_files() - ALWAYS_KEPT)
    assert not unreferenced, (f"docs/ files that README.md, docs/*.md or validation/**/README.md never "
                              f"name: {unreferenced}; reference them or delete them")


def test_every_docs_file_named_in_the_readme_and_docs_exists():
    missing = []
    for path, text in _referencing_texts():
        for name in set(re.findall(r"docs/(" + DOC_FILE.pattern + ")", text)):
            if not (DOCS / name).exists():
                missing.append(f"{path.relative_to(ROOT)}: docs/{name}")
    assert not missing, f"named but not in docs/: {missing}"


def test_the_reference_scan_keeps_only_what_another_page_names():
    texts = [(README, "the front error (`docs/dam_break.json`) against [the figure](docs/dam_break.png)"),
             (DOCS / "page.md", "see page.png and ![x](other.png); page.md is this page"),
             (ROOT / "validation" / "dam-break" / "README.md", "data in ../../docs/martin_moyce.csv")]
    refs = _referenced_docs_files(texts)
    assert refs == {"dam_break.json", "dam_break.png", "page.png", "other.png", "martin_moyce.csv"}


# -- the README ------------------------------------------------------------------------------------------

def test_readme_is_a_manual_of_bounded_size():
    text = README.read_text()
    assert len(text.splitlines()) <= 320, len(text.splitlines())
    assert len(text.encode()) <= 21_000, len(text.encode())


def test_readme_opens_with_the_two_setup_commands_that_ci_runs():
    text = README.read_text()
    block = re.search(r"```(?:bash|sh)?\n(.*?)```", text, re.S)
    assert block, "README.md has no code block"
    lines = [ln.strip() for ln in block.group(1).splitlines() if ln.strip()]
    assert lines[:2] == [SETUP_RUN, SETUP_TEST], lines
    ci = ROOT / ".ci" / "run"
    if ci.exists():
        # CI may quieten pip; the command is otherwise the README's
        assert SETUP_TEST in ci.read_text().replace("pip install -q ", "pip install ")


def test_readme_docs_and_notes_carry_no_development_history():
    pattern = re.compile(r"\bsessions?\b|\bissue\s+#?\d+|(?<![\w&])#\d+\b", re.I)
    hits = []
    pages = _referencing_texts() + [(p, p.read_text()) for p in sorted(DOCS.glob("*.json"))]
    notes = ROOT / "bench" / "NOTES.md"
    if notes.exists():
        pages.append((notes, notes.read_text()))
    # and every source, test, scene, tool and validation file: comments say why, not when
    for folder in ("warp_sphdem", "kernels", "scenes", "tests", "tools", "validation", "bench", ".ci"):
        for f in sorted((ROOT / folder).rglob("*")):
            if f.is_file() and f.suffix in (".py", ".toml", ".md", ".json", ".txt", ".sh", "") and f != Path(__file__):
                pages.append((f, f.read_text(errors="replace")))
    pages.append((ROOT / "pyproject.toml", (ROOT / "pyproject.toml").read_text()))
    for path, text in pages:
        if path.name in ALWAYS_KEPT:
            continue
        for k, line in enumerate(text.splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()[:80]}")
    assert not hits, hits


# -- tools/ ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("tool", TOOLS, ids=[p.name for p in TOOLS])
def test_tool_answers_help(tool):
    r = _run([str(tool.relative_to(ROOT)), "--help"], timeout=120)
    assert r.returncode == 0, f"{tool.name} --help: exit {r.returncode}\n{r.stdout[-2000:]}{r.stderr[-2000:]}"
    assert r.stdout.strip(), f"{tool.name} --help printed nothing"


_LOADERS = ("spec_from_file_location", "run_path", "SourceFileLoader", "sys.path.insert", "sys.path.append",
            "import_module")


def _docstrings(tree: ast.AST) -> set:
    """The docstring nodes of a module and of its classes and functions."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                    and isinstance(first.value.value, str):
                out.add(first.value)
    return out


def _names_tools(tree: ast.AST) -> bool:
    """A string of the code (not a docstring) is ``tools`` or a path through tools/."""
    docs = _docstrings(tree)
    return any(isinstance(n, ast.Constant) and isinstance(n.value, str) and n not in docs
               and (n.value == "tools" or re.search(r"\btools/", n.value)) for n in ast.walk(tree))


def _imports_tools(path: Path) -> list[str]:
    """Import statements of ``path`` that reach into tools/: ``import tools...``/``from tools...``, or a
    loader (importlib, runpy, sys.path) in a file whose code names a tools/ path (docstrings, which only
    speak of a tool, do not count)."""
    text = path.read_text()
    tree = ast.parse(text)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [f"import {a.name}" for a in node.names if a.name.split(".")[0] == "tools"]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "tools":
            found.append(f"from {node.module} import ...")
    if _names_tools(tree):
        for k, line in enumerate(text.splitlines(), 1):
            if any(tok in line for tok in _LOADERS) and not line.lstrip().startswith("#"):
                found.append(f"line {k}: {line.strip()}")
    return found


def test_package_and_tests_do_not_import_from_tools():
    offenders = {}
    for folder in ("warp_sphdem", "kernels", "tests"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path == Path(__file__).resolve():
                continue  # this file runs tools as subprocesses, which is not an import
            hits = _imports_tools(path)
            if hits:
                offenders[str(path.relative_to(ROOT))] = hits
    assert not offenders, offenders


def test_the_tools_import_scan_sees_an_import(tmp_path):
    a = tmp_path / "a.py"
    a.write_text("from tools.bench import run\n")
    b = tmp_path / "b.py"
    b.write_text("import importlib.util\nspec = importlib.util.spec_from_file_location('k', ROOT / 'tools' / 'k.py')\n")
    c = tmp_path / "c.py"
    c.write_text("import json\n# tools/bench.py writes bench/results/\n")
    # a docstring that speaks of a tool beside an import of a package module by name is no import of tools/
    d = tmp_path / "d.py"
    d.write_text('def f(name):\n    """Used by ``tools/bench.py``."""\n    import importlib\n'
                 '    return importlib.import_module(name)\n')
    e = tmp_path / "e.py"
    e.write_text("import importlib, sys\nsys.path.insert(0, f'{ROOT}/tools/')\nm = importlib.import_module('k')\n")
    assert _imports_tools(a) and _imports_tools(b) and not _imports_tools(c)
    assert not _imports_tools(d) and _imports_tools(e)
