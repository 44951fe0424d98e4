"""The documentation: the README's library example runs as written and uses public names
only; every public name has an entry in the API reference and a docstring."""

import ast
import dataclasses
import re
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_example_runs_with_public_names(capsys, tmp_path, monkeypatch):
    """The README's Python blocks, run in order in one namespace (the second uses the first's
    controller) in an empty folder: the run prints its status, the sweep writes its summary."""
    text = (ROOT / "README.md").read_text()
    assert "ehaarm._" not in text and "from ehaarm import _" not in text
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 2
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert out.startswith("ok") or out.startswith("PPC envelope violated")
    exec(compile(blocks[1], "README.md", "exec"), namespace)
    summary = (tmp_path / "out" / "my_sweep" / "summary.txt").read_text()
    assert "PID:" in summary and "PID_SOFT:" in summary


def test_readme_is_short_and_links_resolve():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    for link in re.findall(r"\]\((docs/[^)]+)\)", text):
        assert (ROOT / link).is_file(), link


# ----------------------------------------------------------------------------- API reference
API_PAGES = sorted((ROOT / "docs" / "api").glob("*.md"))
SRC = ROOT / "src"
PUBLIC_MODULES = ("ehaarm", "ehaarm.sweep", "ehaarm.tune")


def _public_names():
    """(module, name) for every name of the public modules' ``__all__``."""
    import importlib

    return [(m, n) for m in PUBLIC_MODULES for n in importlib.import_module(m).__all__]


def _param(module, name):
    return pytest.param(module, name, id=f"{module}.{name}")


def _entries() -> set[str]:
    """The dotted names of every ``::: NAME`` line of the API pages."""
    out = set()
    for page in API_PAGES:
        out |= set(re.findall(r"^:::[ \t]+(\S+)[ \t]*$", page.read_text(), re.M))
    return out


def _module_file(module: str) -> Path:
    path = SRC.joinpath(*module.split("."))
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def _attribute_docstring(module: str, name: str, seen=()) -> tuple[str, str | None]:
    """Where a module-level constant ``name`` of ``module`` is assigned, following its
    re-exports (``from X import a as name``), and the string literal right after that
    assignment (None if there is none): (defining module, docstring)."""
    assert (module, name) not in seen, f"import cycle for {name}: {seen}"
    path = _module_file(module)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    body = ast.parse(path.read_text()).body
    found = None  # the last top-level binding wins, as at run time
    for i, node in enumerate(body):
        if isinstance(node, ast.ImportFrom):
            for alias in node.names:
                if (alias.asname or alias.name) == name:
                    if node.level:
                        base = package.split(".")[: len(package.split(".")) - node.level + 1]
                        source = ".".join(base + ([node.module] if node.module else []))
                    else:
                        source = node.module
                    found = ("import", source, alias.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == name for t in targets):
                nxt = body[i + 1] if i + 1 < len(body) else None
                doc = (
                    nxt.value.value
                    if isinstance(nxt, ast.Expr)
                    and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)
                    else None
                )
                found = ("assign", module, doc)
    assert found is not None, f"{name} is not assigned or imported at the top of {path}"
    if found[0] == "import":
        return _attribute_docstring(found[1], found[2], (*seen, (module, name)))
    return found[1], found[2]


def _docstring(module: str, name: str) -> tuple[str, str | None]:
    """(where, docstring) of a public name, as the API page renders it. A module, class or
    function: its own docstring (a class's, not a base class's, and not the signature that
    ``dataclasses`` writes for a class without one; a wrapped function's, unwrapped). Any
    other object is a constant: the string literal right after its assignment in the module
    that defines it (an attribute docstring, which mkdocstrings shows under the name)."""
    import importlib
    import inspect

    obj = getattr(importlib.import_module(module), name)
    if inspect.ismodule(obj):
        return obj.__name__, obj.__doc__
    if inspect.isclass(obj):
        doc = obj.__dict__.get("__doc__")
        if doc and doc.startswith(f"{obj.__name__}(") and dataclasses.is_dataclass(obj):
            doc = None  # the signature dataclasses fills in, not a docstring
        return f"{obj.__module__}.{obj.__qualname__}", doc
    fn = inspect.unwrap(obj)
    if inspect.isroutine(fn):
        return f"{fn.__module__}.{fn.__qualname__}", fn.__doc__
    return _attribute_docstring(module, name)


@pytest.mark.parametrize(
    "module,name", [pytest.param(m, n, id=f"{m}.{n}") for m, n in _public_names()]
)
def test_public_name_is_in_the_api_reference(module, name):
    """(a) Each name of ``ehaarm.__all__``, ``ehaarm.sweep.__all__`` and
    ``ehaarm.tune.__all__`` has a ``::: MODULE.NAME`` entry on a page of docs/api/; a public
    submodule in ``ehaarm.__all__`` (``ehaarm.sweep``) has a page of its own, with an entry
    ``::: ehaarm.sweep.X``."""
    import importlib

    entries = _entries()
    obj = getattr(importlib.import_module(module), name)
    if isinstance(obj, types.ModuleType):
        assert any(e.startswith(f"{obj.__name__}.") for e in entries), (
            f"{obj.__name__} has no entry on the API pages"
        )
    else:
        assert f"{module}.{name}" in entries, f"docs/api/*.md has no line '::: {module}.{name}'"


@pytest.mark.parametrize("module,name", [_param(m, n) for m, n in _public_names()])
def test_public_name_has_a_docstring(module, name):
    """(b) Each of those names has a non-empty docstring, as :func:`_docstring` finds it: a
    module's, class's or function's own; for a constant, the string literal right after its
    assignment in the module that defines it (the attribute docstring that the page renders
    under the entry; a comment above the assignment does not count)."""
    where, doc = _docstring(module, name)
    assert doc and doc.strip(), f"{module}.{name} (defined in {where}) has no docstring"


def test_the_api_pages_name_public_names_only():
    """Every entry of docs/api/*.md is a name of a public module's ``__all__`` (no private
    module, no name that has gone), and no name has two entries."""
    allowed = {f"{m}.{n}" for m, n in _public_names()}
    seen = []
    for page in API_PAGES:
        seen += re.findall(r"^:::[ \t]+(\S+)[ \t]*$", page.read_text(), re.M)
    assert set(seen) <= allowed, sorted(set(seen) - allowed)
    assert len(seen) == len(set(seen)), sorted({e for e in seen if seen.count(e) > 1})


def test_the_package_all_lists_every_public_name():
    """``ehaarm.__all__`` is exactly the public names that src/ehaarm/__init__.py imports
    (``__version__`` aside; read from the source, as the test run's import hooks add names
    of their own to the module): a name exported without being listed, or listed without
    being exported, fails."""
    import ehaarm

    body = ast.parse((SRC / "ehaarm" / "__init__.py").read_text()).body
    public = {
        a.asname or a.name
        for node in body
        if isinstance(node, (ast.Import, ast.ImportFrom))
        for a in node.names
        if not (a.asname or a.name).startswith("_")
    }
    assert len(ehaarm.__all__) == len(set(ehaarm.__all__))
    assert set(ehaarm.__all__) == public, (
        sorted(public - set(ehaarm.__all__)),
        sorted(set(ehaarm.__all__) - public),
    )
    assert all(hasattr(ehaarm, n) for n in ehaarm.__all__)


def test_the_docs_examples_use_names_that_exist():
    """Every ``ALIAS.NAME`` in a Python block of docs/**/*.md, where the block imports ALIAS
    as ``ehaarm``, ``ehaarm.sweep`` or ``ehaarm.tune``, is a name of that module's
    ``__all__``."""
    import importlib

    bad = []
    for page in sorted((ROOT / "docs").rglob("*.md")):
        for block in re.findall(r"```python\n(.*?)```", page.read_text(), re.S):
            aliases = {}
            for node in ast.walk(ast.parse(block)):
                if isinstance(node, ast.Import):
                    for a in node.names:
                        if a.name in PUBLIC_MODULES:
                            aliases[a.asname or a.name] = a.name
            for alias, module in aliases.items():
                names = set(importlib.import_module(module).__all__)
                for used in re.findall(rf"(?<![\w.]){re.escape(alias)}\.(\w+)", block):
                    if used not in names and f"{module}.{used}" not in PUBLIC_MODULES:
                        bad.append(f"{page.relative_to(ROOT)}: {alias}.{used}")
    assert not bad, bad
