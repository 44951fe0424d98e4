"""The package's layout: families import only from the layers below them, no module imports
itself back through others, each family imports on its own, the command line (the top layer)
and users' code (README, docs, notebooks, scripts) use public names only."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "ehaarm"
# A module may import from its own family and from families of lower rank only. The command
# line is the top layer: it imports the public modules (the package, sweep and tune), and
# nothing imports it.
RANK = {
    "_units": 0,
    "_version": 0,
    "_errors": 0,
    "_compute": 1,
    "_model": 1,
    "_control": 2,
    "_io": 3,
    "_registry": 4,
    "_plots": 4,
    "_simulate": 5,
    "_studies": 6,
    "sweep": 7,
    "tune": 7,
    "__init__": 8,
    "_cli": 9,
}
# The public modules: what users' code and the command line import.
PUBLIC_MODULES = ("ehaarm", "ehaarm.sweep", "ehaarm.tune")


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _family(module: str) -> str:
    parts = module.split(".")
    return "__init__" if len(parts) == 1 else parts[1]


def _import_target(path: Path, node: ast.ImportFrom) -> str:
    """The absolute name of the module that ``from ... import`` of the file ``path`` reads."""
    if not node.level:
        return node.module or ""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    base = package.split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: Path) -> set[str]:
    """Every ehaarm module this file imports, at module level or inside functions."""
    module = _module_name(path)
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            target = _import_target(path, node)
            if target.startswith("ehaarm"):
                # "from . import x" may import a submodule x
                names = [f"{target}.{a.name}" for a in node.names]
                out |= {n for n in names if _exists(n)} or {target}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("ehaarm")}
    return {m for m in out if m != module}


def _exists(module: str) -> bool:
    p = SRC.parent.joinpath(*module.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _graph():
    return {_module_name(p): _imports(p) for p in SRC.rglob("*.py")}


def test_families_import_downwards_only():
    bad = []
    for module, targets in _graph().items():
        for target in targets:
            a, b = _family(module), _family(target)
            if RANK[b] > RANK[a]:
                bad.append(f"{module} imports {target}")
    assert not bad, bad


def _cli_import_violations(path: Path) -> list[str]:
    """What the command-line module ``path`` imports from ehaarm beyond the public API: a
    module other than the public ones and ``ehaarm._cli``'s own, or a name that is not in
    its public module's ``__all__`` (``__version__`` aside)."""
    import importlib

    bad = []
    for target in sorted(_imports(path)):
        own = target == "ehaarm._cli" or target.startswith("ehaarm._cli.")
        if target not in PUBLIC_MODULES and not own:
            bad.append(f"{path.name} imports {target}")
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and _import_target(path, node) in PUBLIC_MODULES:
            module = _import_target(path, node)
            public = set(importlib.import_module(module).__all__) | {"__version__"}
            bad += [
                f"{path.name} imports {a.name} from {module}, not in its __all__"
                for a in node.names
                if a.name not in public
            ]
    return bad


def test_the_command_line_uses_the_public_api_only():
    """Every module of ``_cli`` imports from ehaarm only the public modules (``ehaarm``,
    ``ehaarm.sweep``, ``ehaarm.tune``), names of their ``__all__``, and its own ``_cli``
    modules: a command does nothing that a user of the library cannot do."""
    paths = sorted((SRC / "_cli").glob("*.py"))
    assert len(paths) >= 7
    bad = [b for path in paths for b in _cli_import_violations(path)]
    assert not bad, bad


def test_the_command_line_check_finds_private_imports(tmp_path, monkeypatch):
    """The check above is not vacuous: a private module, a private family's name and a name
    outside ``__all__`` are each caught."""
    cli = tmp_path / "ehaarm" / "_cli"
    cli.mkdir(parents=True)
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path / "ehaarm")
    for text in (
        "from .._io import write_all\n",
        "from ehaarm._studies._tuning import DEFAULT_TUNE\n",
        "from .. import _units\n",
        "from ..sweep import pad_rows\n",
    ):
        f = cli / "_m.py"
        f.write_text(text)
        assert _cli_import_violations(f), text
    f.write_text(
        "from .. import EhaarmError\nfrom ..sweep import run_sweep\nfrom ._main import main\n"
    )
    assert not _cli_import_violations(f)


def test_nothing_but_the_command_line_imports_it():
    """The package (``ehaarm/__init__.py``), ``sweep``, ``tune`` and every private family
    import no module of ``_cli``: the command line sits on the library, not in it."""
    bad = [
        f"{module} imports {target}"
        for module, targets in _graph().items()
        if _family(module) != "_cli"
        for target in targets
        if _family(target) == "_cli"
    ]
    assert not bad, bad
    assert not any(t.startswith("ehaarm._cli") for t in _imports(SRC / "__init__.py"))


def test_no_import_cycles():
    graph = _graph()
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in graph.get(m, ()):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n) :] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m)
    assert not cycles, cycles


@pytest.mark.parametrize(
    "family", ["_model", "_control", "_simulate", "_studies", "_cli", "sweep", "tune"]
)
def test_each_family_imports_on_its_own(family):
    r = subprocess.run(
        [sys.executable, "-c", f"import ehaarm.{family}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr


def _user_files():
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    files += sorted((ROOT / "notebooks").glob("*.py")) + sorted((ROOT / "scripts").glob("*.py"))
    return files


@pytest.mark.parametrize("path", _user_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_users_code_uses_public_names_only(path):
    text = path.read_text()
    private = re.findall(r"ehaarm\._\w+|from ehaarm import _\w+|import ehaarm\._\w+", text)
    assert not private, f"{path.name} uses private names: {sorted(set(private))}"


def _assigned_names(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Assign):
            for target in node.targets:
                for n in ast.walk(target):
                    if isinstance(n, ast.Name):
                        yield n.id, node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            yield node.target.id, node


def _converts_degrees(node) -> bool:
    """Whether an assignment's value is a degree factor: pi/180 or 180/pi in any spelling."""
    if node.value is None:
        return False
    text = ast.unparse(node.value).replace(" ", "")
    return any(
        s in text
        for s in (
            "pi/180",
            "180/math.pi",
            "180/np.pi",
            "180.0/math.pi",
            "180.0/np.pi",
            "180/jnp.pi",
            "180.0/jnp.pi",
        )
    )


def test_units_are_defined_in_the_units_module_only():
    """One DEG, BAR and P_SCALE (in ``_units``), and no other module assigns a degree factor
    (pi/180 or 180/pi) to a name, under any name."""
    bad = []
    for path in SRC.rglob("*.py"):
        if path.name == "_units.py":
            continue
        for name, node in _assigned_names(path):
            if name.lstrip("_") in ("DEG", "BAR", "MM", "P_SCALE") or _converts_degrees(node):
                bad.append(f"{path.relative_to(SRC)}:{node.lineno} {name}")
    assert not bad, bad
    units = {name for name, _ in _assigned_names(SRC / "_units.py")}
    assert {"DEG", "BAR", "MM", "P_SCALE"} <= units


def test_the_units_test_finds_a_second_degree_constant(tmp_path):
    """The check above is not vacuous: both spellings of a degree factor are caught."""
    for text in ("_DEG = 180.0 / math.pi\n", "TO_RAD = math.pi / 180\n", "DEG = 0.0174\n"):
        f = tmp_path / "m.py"
        f.write_text(text)
        hits = [
            n
            for n, node in _assigned_names(f)
            if n.lstrip("_") in ("DEG", "BAR", "MM", "P_SCALE") or _converts_degrees(node)
        ]
        assert hits, text


def test_the_public_modules_are_attributes_of_the_package():
    r = subprocess.run(
        [sys.executable, "-c", "import ehaarm; print(ehaarm.sweep.run_sweep, ehaarm.tune.tune)"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr


# Imported where they are used, not with the package: each adds 0.5-3.5 s to the start of
# every command (measured after ``import ehaarm``), and only some commands need it.
LAZY_IMPORTS = {"scipy", "SALib", "pyarrow", "matplotlib", "evosax"}


def _function_imports(path: Path):
    for top in ast.walk(ast.parse(path.read_text())):
        if isinstance(top, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(top):
                if isinstance(node, ast.Import):
                    yield node, [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    yield node, ["." * node.level + (node.module or "")]


def test_imports_sit_at_module_level():
    """An import inside a function is one of the measured, optional heavy modules."""
    bad = []
    for path in SRC.rglob("*.py"):
        for node, mods in _function_imports(path):
            if not all(m.split(".")[0] in LAZY_IMPORTS for m in mods):
                bad.append(f"{path.relative_to(SRC)}:{node.lineno} {mods}")
    assert not bad, bad


def test_no_module_imports_another_modules_private_names():
    """``from X import _name`` names a submodule (``from . import _claims``), never a private
    function or constant of another module."""
    bad = []
    for path in SRC.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom) or not node.level:
                continue
            target = _import_target(path, node)
            for a in node.names:
                private = a.name.startswith("_") and a.name != "__version__"
                if private and not _exists(f"{target}.{a.name}"):
                    bad.append(f"{path.relative_to(SRC)}:{node.lineno} {a.name} from {target}")
    assert not bad, bad
