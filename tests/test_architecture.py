"""The package's layering, checked by reading the source: no gyrolab module is imported or run.

Every module under ``gyrolab/`` is parsed with :mod:`ast`, and four rules are held:

(a) a module imports only from its own floor or a lower one (the floors are the table
    :data:`LAYERS` below; a module on no floor fails until it is placed there);
(b) there is no import cycle;
(c) no private name (``_x``) is taken from another gyrolab module (private *modules*
    such as ``_kernels`` and ``_validate`` may be imported, ``from .units import _factor``
    or ``units._factor(...)`` may not);
(d) every project file that a notebook, a Markdown page or a docstring cites exists, and
    every function a Markdown page names as ```gyrolab/model.py: compensate``` is defined there.

Imports inside functions count like those at the top: a lazy import is still a
dependency, and a cycle closed by one is still a cycle. So does a deferred import,
``kalman = lazy_import("gyrolab.kalman")`` (:mod:`gyrolab._lazy`): it binds ``kalman``
to that module as ``from . import kalman`` would. The checkers take the folders
they read as arguments, so the second half of this file tests them on small fake
packages written into ``tmp_path``.
"""

from __future__ import annotations

import ast
import json
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "gyrolab"

#: The floors, lowest first. A module may import from its own floor and those below.
#: Names are relative to the package: ``__init__`` is ``gyrolab/__init__.py``, ``io`` is
#: ``gyrolab/io/__init__.py`` (or ``gyrolab/io.py``), ``io.table`` is ``gyrolab/io/table.py``.
#: Modules listed here but absent from the tree are allowed (the table is the target).
LAYERS = (
    ("ground", (
        # the package's front door is ground floor: it imports ``errors`` and loads every
        # other name lazily, by name, so ``import gyrolab.errors`` never loads the floors above
        "__init__",
        "errors", "_validate", "_lazy", "_memory", "paths", "units", "_kernels",
        "_jit",  # numba kernels compiled only for records that repay it
        "_threads",  # a record's axes computed side by side, each one's warnings kept apart
        "_terminal",  # what the command prints: control characters from a log shown as escapes
        "model", "kalman", "simulate", "timing",
        "_medians",  # medians of large series, in memory and bounded from blocks (time stamps, spikes)
        "spikes",  # spikes in a series: found in memory or from blocks, replaced by one rule
        "steps",  # bias steps in a rate record: found from block means, located, sized
        "allan", "allan.deviation", "allan.edf", "allan.fit", "allan.readoff",  # the Allan curve and its fits
        "allan.dynamic",  # the Allan deviation in a sliding window (a warm-up is not stationary)
        "thermal",  # the temperature term (eq. 3): bias as a polynomial in T, fitted on plain arrays
        "gmm", "gmm_results", "noise_models", "_gmm_kernels",  # noise-term estimators beside the Allan fit
        "_minimize",  # the GMM's time-constant search compiled: Nelder-Mead (scipy's rules) over NNLS (Lawson-Hanson)
        "lines",  # narrow spectral lines: the Welch spectrum and its line search
        "_lines_kernels",  # the spectrum's segments, power and floor medians, compiled
        "streaming",  # the Allan deviation of a record given in blocks (logs larger than memory)
        "outputs",  # output folders as transactions
        "components",  # how a fitted noise component is shown: its label and colour, by kind
        "page",  # HTML pages: skeleton, stylesheets, tables, escaping (the report's index, fleet.html)
        "answers",  # exercise answers folded in a closed <details>, after Run All too
        "mathml",  # TeX in Markdown typeset as MathML when a page is built (the report reads offline)
        "_interrupts",  # a command's SIGINT/SIGTERM as KeyboardInterrupt, remembered
    )),
    ("middle", (
        "io", "io.imulog", "io.table", "io.rawlog", "io.ros", "io.chunks",
        "io.options", "io.sniff", "io.columns", "io.source", "io.rows", "io.parquet",  # a table, one idea per room
        "io.flight", "io.ulog", "io.dataflash",  # flight controllers' logs: PX4 ULog, ArduPilot DataFlash
        "tuning", "evaluate", "kalibr", "plotting",
        "thermal_log", "thermal_files", "thermal_plot", "thermal_compensated",  # a log with its temperature, its exports, figures, bias(T) removed
    )),
    ("upper", (
        "characterize", "characterize.sensors", "characterize.options", "characterize.results",
        "characterize.records", "characterize.pipeline", "characterize.files",
        "characterize.curve", "characterize.summary",  # one log, room by room
        "characterize.davar",  # a log's dynamic Allan deviation and stationarity verdict (--davar)
        "paper", "experiments", "explore", "report",
        "report_index",  # the report's index page, and the quoted numbers by section it shows
        "explore_types", "explore_panels", "explore_controls",  # the explorer's vocabulary, drawing and widgets
        "explore_thermal",  # the explorer's temperature view: bias(T) fitted, what compensation buys
        "simulate_files",  # a simulated log written as a file with its truth (gyrolab simulate)
        "fleet", "fleet.discovery", "fleet.tasks", "fleet.cluster", "fleet.progress", "fleet.replicates",
        "fleet.limits", "fleet.table", "fleet.page", "fleet.run",  # many logs on Dask, one idea per module
        "fleet.scheduler", "fleet.dasklog",  # an existing cluster's scheduler checked; Dask's logging kept off stderr
    )),
    ("top", (
        "cli",
        "thermal_cli",  # the `gyrolab thermal` subcommand's parser and command, registered by cli
        "__main__",  # the console script's entry: the interrupt handler before any heavy import
        "_warmup",  # run by `make venv` to compile the numba kernels; an entry point, nothing imports it
    )),
)

HOW_TO_PLACE = (
    "add it to LAYERS in tests/test_architecture.py on the floor it belongs to (ground: needs only "
    "ground modules; middle: reading logs, tuning, evaluation, plots; upper: pipelines, the explorer, "
    "the report; top: the command line), and to the floor table of docs/architecture.md"
)


# --------------------------------------------------------------------------- reading the source


@dataclass(frozen=True)
class Import:
    """One dependency of a gyrolab module on another, as written in its source.

    Attributes
    ----------
    source : str
        The importing module (package-relative name, e.g. ``"paper"``).
    target : str
        The imported module (e.g. ``"report"``); ``"__init__"`` for the package itself.
    names : tuple of str
        Names taken from `target` that are not modules themselves (empty for a module import).
    line : int
        Line of the import statement.
    """

    source: str
    target: str
    names: tuple
    line: int


def find_modules(package_dir):
    """Every module of a package, by package-relative dotted name.

    Parameters
    ----------
    package_dir : Path
        The package's folder (the one holding its ``__init__.py``).

    Returns
    -------
    dict of str -> Path
        ``"__init__"`` for the package's own ``__init__.py``, ``"io"`` for a subpackage's
        ``io/__init__.py``, ``"io.table"`` for ``io/table.py``.
    """
    package_dir = Path(package_dir)
    found = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = path.relative_to(package_dir).with_suffix("").parts
        if "__pycache__" in parts:
            continue
        if parts == ("__init__",):
            name = "__init__"
        elif parts[-1] == "__init__":
            name = ".".join(parts[:-1])
        else:
            name = ".".join(parts)
        found[name] = path
    return found


def _package_of(module, is_package):
    """Full dotted name of the package a module's relative imports start from."""
    if module == "__init__":
        return PACKAGE
    full = f"{PACKAGE}.{module}"
    return full if is_package else full.rsplit(".", 1)[0]


def _short(full):
    """``gyrolab`` -> ``__init__``, ``gyrolab.io.table`` -> ``io.table``; None outside the package."""
    if full == PACKAGE:
        return "__init__"
    if full.startswith(PACKAGE + "."):
        return full[len(PACKAGE) + 1:]
    return None


def _child(parent, name):
    return name if parent == "__init__" else f"{parent}.{name}"


def read_imports(package_dir):
    """Every package-internal import of every module, and the names bound to gyrolab modules.

    Parameters
    ----------
    package_dir : Path
        The package's folder.

    Returns
    -------
    imports : list of Import
    bindings : dict of str -> dict of str -> str
        Per module: local name -> the gyrolab module it is bound to (``from . import units``
        binds ``units``; ``import gyrolab.io.table as t`` binds ``t``), for (c)'s attribute check.
    trees : dict of str -> ast.Module
    """
    modules = find_modules(package_dir)
    imports, bindings, trees = [], {}, {}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        trees[module] = tree
        bound = bindings.setdefault(module, {})
        base_package = _package_of(module, path.name == "__init__.py")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    target = _short(alias.name)
                    if target is None:
                        continue
                    imports.append(Import(module, target, (), node.lineno))
                    if alias.asname:
                        bound[alias.asname] = target
                    else:
                        bound[alias.name.split(".")[0]] = "__init__"
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = base_package.split(".")
                    if node.level - 1 >= len(parts):
                        continue  # beyond the package: not ours
                    parts = parts[: len(parts) - (node.level - 1)]
                    full = ".".join(parts + ([node.module] if node.module else []))
                else:
                    full = node.module or ""
                target = _short(full)
                if target is None:
                    continue
                names = []
                for alias in node.names:
                    child = _child(target, alias.name)
                    if child in modules:
                        imports.append(Import(module, child, (), node.lineno))
                        bound[alias.asname or alias.name] = child
                    else:
                        names.append(alias.name)
                if names or not node.names:
                    imports.append(Import(module, target, tuple(names), node.lineno))
            elif isinstance(node, ast.Call) and _lazy_target(node) is not None:
                target = _short(_lazy_target(node))
                if target is not None:
                    imports.append(Import(module, target, (), node.lineno))
        for node in ast.walk(tree):  # `x = lazy_import("gyrolab.y")` binds x to y
            if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Call)
                    and _lazy_target(node.value) is not None and _short(_lazy_target(node.value))):
                for t in node.targets:
                    if isinstance(t, ast.Name):
                        bound[t.id] = _short(_lazy_target(node.value))
    return imports, bindings, trees


def _lazy_target(call):
    """The module a ``lazy_import("name")`` call names (gyrolab._lazy), or None for any other call."""
    func = call.func
    name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else None
    if name != "lazy_import" or len(call.args) != 1:
        return None
    arg = call.args[0]
    return arg.value if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else None


def _floors(layers):
    floor = {}
    for level, (_, members) in enumerate(layers):
        for name in members:
            floor[name] = level
    return floor


# ----------------------------------------------------------------------------------- the checks


def unplaced_modules(package_dir, layers=LAYERS):
    """Modules of the tree that are on no floor, each with who imports it.

    Returns
    -------
    list of str
        One message per module; empty when every module is placed.
    """
    floor = _floors(layers)
    imports, _, _ = read_imports(package_dir)
    problems = []
    for module in find_modules(package_dir):
        if module not in floor:
            users = sorted({i.source for i in imports if i.target == module})
            used = f" (imported by {', '.join(users)})" if users else ""
            problems.append(f"{PACKAGE}.{module}{used} is on no floor: {HOW_TO_PLACE}")
    return problems


def upward_imports(package_dir, layers=LAYERS):
    """Imports that go to a higher floor, or to a gyrolab module that does not exist (rule a).

    Imports from or to a module on no floor are left to :func:`unplaced_modules`.

    Returns
    -------
    list of str
        One message per offending import.
    """
    floor = _floors(layers)
    names = [name for name, _ in layers]
    modules = find_modules(package_dir)
    imports, _, _ = read_imports(package_dir)
    problems = []
    for i in imports:
        if i.target not in modules:
            problems.append(f"{PACKAGE}.{i.source}, line {i.line}: imports {PACKAGE}.{i.target}, "
                            "which is no module in the tree")
            continue
        if i.source not in floor or i.target not in floor:
            continue
        if floor[i.target] > floor[i.source]:
            problems.append(
                f"{PACKAGE}.{i.source} ({names[floor[i.source]]} floor), line {i.line}: imports "
                f"{PACKAGE}.{i.target} ({names[floor[i.target]]} floor); a module may import only "
                "from its own floor or below: move the shared code down, or the importer up"
            )
    return problems


def import_cycles(package_dir):
    """Import cycles among the package's modules (rule b), one per strongly connected group.

    Returns
    -------
    list of str
        Each cycle as ``a -> b -> a`` with the line of every import in it.
    """
    modules = find_modules(package_dir)
    imports, _, _ = read_imports(package_dir)
    graph = {m: {} for m in modules}
    for i in imports:
        if i.target in modules and i.target != i.source:
            graph[i.source].setdefault(i.target, i.line)
        elif i.target == i.source:
            graph[i.source][i.source] = i.line

    # Tarjan's strongly connected components (the graph is tiny: recursion is fine)
    index, low, stack, on_stack, groups = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1 or v in graph[v]:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)

    problems = []
    for group in groups:
        members = set(group)
        path = [group[0]]  # walk inside the group until a module repeats: that is a cycle
        while True:
            nxt = min(w for w in graph[path[-1]] if w in members)
            if nxt in path:
                path = path[path.index(nxt):] + [nxt]
                break
            path.append(nxt)
        steps = ", ".join(f"{a} -> {b} (line {graph[a][b]} of {a})" for a, b in zip(path, path[1:]))
        problems.append(f"import cycle {' -> '.join(path)}: {steps}; break it by moving what both need "
                        "into a lower module")
    return problems


def _private(name):
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(package_dir):
    """Private names taken from another gyrolab module (rule c).

    Both ``from .units import _factor`` and ``from . import units`` followed by
    ``units._factor`` count; private modules (``from . import _kernels``) do not.

    Returns
    -------
    list of str
        One message per use.
    """
    modules = find_modules(package_dir)
    imports, bindings, trees = read_imports(package_dir)
    problems = []
    for i in imports:
        for name in i.names:
            if _private(name):
                problems.append(f"{PACKAGE}.{i.source}, line {i.line}: imports the private {name} from "
                                f"{PACKAGE}.{i.target}; make it public there (or move it to the one "
                                "module that needs it)")
    for module, tree in trees.items():
        bound = bindings[module]
        for node in ast.walk(tree):
            if not isinstance(node, ast.Attribute):
                continue
            chain = []
            value = node
            while isinstance(value, ast.Attribute):
                chain.append(value.attr)
                value = value.value
            if not isinstance(value, ast.Name) or value.id not in bound:
                continue
            chain.reverse()
            target = bound[value.id]
            for attr in chain:
                child = _child(target, attr)
                if child in modules or attr in bindings.get(target, {}):
                    # a submodule, or a module the target itself imported under that name
                    target = child if child in modules else bindings[target][attr]
                    continue
                if _private(attr) and target != module:
                    problems.append(f"{PACKAGE}.{module}, line {node.lineno}: uses the private "
                                    f"{value.id}.{'.'.join(chain[:chain.index(attr) + 1])} of "
                                    f"{PACKAGE}.{target}; make it public there")
                break
    return sorted(set(problems))


# Project files a text may cite: a path under one of the project's folders, or any
# Markdown page. The look-behind keeps it from starting inside a word, a URL or
# another path ("build/notebooks/fig1" cites nothing; "data/raw/x.csv" cites a file).
_CITATION = re.compile(
    r"(?<![\w./:~$\-])("
    r"(?:gyrolab|docs|data|notebooks|tests|bench)/[\w./\-]*"
    r"|\w[\w./\-]*\.md"
    r")(?![\w/])"
)


def cited_paths(text):
    """The project paths a text cites, as written (see :data:`_CITATION`).

    A path is cut at the first character that cannot be part of a file name, so a
    pattern (``data/raw/<stem>.csv``, ``gyrolab/*.py``) cites only its folder; a
    trailing full stop is punctuation. Names whose folders contain a dot
    (``github.com/x/README.md``) are web addresses, not project files.
    """
    out = []
    for match in _CITATION.finditer(text):
        path = match.group(1).rstrip(".-")
        folders = path.split("/")[:-1]
        if not path or any("." in f for f in folders):
            continue
        out.append(path)
    return out


def _pages(root):
    """The project's Markdown pages: at the top, and under docs/, data/ and notebooks/."""
    pages = sorted(root.glob("*.md"))
    for folder in ("docs", "data", "notebooks"):
        pages += sorted((root / folder).rglob("*.md"))
    return pages


def _texts(root, package_dir):
    """(where, text) for every notebook cell, Markdown page and docstring of the project."""
    root = Path(root)
    for nb_path in sorted((root / "notebooks").glob("*.ipynb")):
        cells = json.loads(nb_path.read_text(encoding="utf-8"))["cells"]
        for k, cell in enumerate(cells, start=1):
            src = cell["source"]
            yield nb_path, f"cell {k}", "".join(src) if isinstance(src, list) else src
    for page in _pages(root):
        for k, line in enumerate(page.read_text(encoding="utf-8").splitlines(), start=1):
            yield page, f"line {k}", line
    for path in find_modules(package_dir).values():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node, clean=False)
                if doc:
                    what = "module" if isinstance(node, ast.Module) else node.name
                    first = node.body[0].lineno  # the line the string starts on
                    for k, line in enumerate(doc.splitlines()):
                        yield path, f"line {first + k} (docstring of {what})", line


def missing_citations(root, package_dir):
    """Cited project files that are not in the tree (rule d).

    A path is looked up from the project's folder, and from the citing file's own
    folder (``README.md`` in ``data/README.md`` means that folder's page).

    Returns
    -------
    list of str
        ``<file>, <where>: cites <path>, which is not in the tree`` per citation.
    """
    root = Path(root)
    problems = []
    for path, where, text in _texts(root, package_dir):
        for cited in cited_paths(text):
            if (root / cited).exists() or (path.parent / cited).exists():
                continue
            problems.append(f"{path.relative_to(root)}, {where}: cites {cited}, which is not in the tree")
    return problems


# A Markdown page names what implements a step as `gyrolab/model.py: compensate, split_zero_offset`.
_NAMED = re.compile(r"`(gyrolab/[\w/]+\.py): (\w[\w.]*(?:, \w[\w.]*)*)`")


def defined_names(path):
    """Names a module defines at its top level, and ``Class.member`` for its classes' members.

    Imported names do not count: a page should name the module where a thing is defined.
    """
    tree = ast.parse(Path(path).read_text(encoding="utf-8"), filename=str(path))
    names = set()

    def targets(node):
        items = node.targets if isinstance(node, ast.Assign) else [node.target]
        return [t.id for t in items if isinstance(t, ast.Name)]

    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                        names.add(f"{node.name}.{item.name}")
                    elif isinstance(item, (ast.Assign, ast.AnnAssign)):
                        names.update(f"{node.name}.{t}" for t in targets(item))
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            names.update(targets(node))
    return names


def missing_names(root):
    """Functions, classes and constants a Markdown page attributes to a module that lacks them.

    A page citing a module that is not there is left to :func:`missing_citations`.

    Returns
    -------
    list of str
    """
    root = Path(root)
    problems = []
    for page in _pages(root):
        for k, line in enumerate(page.read_text(encoding="utf-8").splitlines(), start=1):
            for match in _NAMED.finditer(line):
                module = root / match.group(1)
                if not module.is_file():
                    continue
                have = defined_names(module)
                for name in match.group(2).split(", "):
                    if name not in have:
                        problems.append(f"{page.relative_to(root)}, line {k}: {match.group(1)} defines no "
                                        f"{name}; name the module that defines it")
    return problems


# ------------------------------------------------------------------------------- the real tree


def _fail_on(problems):
    if problems:
        pytest.fail("\n".join([f"{len(problems)} problem(s):", *problems]), pytrace=False)


def test_every_module_is_on_a_floor():
    _fail_on(unplaced_modules(ROOT / PACKAGE))


def test_imports_go_only_to_the_same_floor_or_below():
    _fail_on(upward_imports(ROOT / PACKAGE))


def test_no_import_cycle():
    _fail_on(import_cycles(ROOT / PACKAGE))


def test_no_private_name_crosses_modules():
    _fail_on(private_imports(ROOT / PACKAGE))


def test_every_cited_file_exists():
    _fail_on(missing_citations(ROOT, ROOT / PACKAGE))


def test_every_named_function_is_defined_where_the_page_says():
    _fail_on(missing_names(ROOT))


def test_the_layer_table_names_each_module_once():
    seen = {}
    for floor, members in LAYERS:
        for name in members:
            assert name not in seen, f"{name} is on both the {seen[name]} and the {floor} floor"
            seen[name] = floor


# ------------------------------------------------------------------------ the checkers, on fakes

FAKE_LAYERS = (
    ("ground", ("__init__", "errors", "_kernels", "units", "allan")),
    ("middle", ("io", "io.table", "tuning")),
    ("top", ("cli",)),
)


def _package(tmp_path, files):
    """Write a fake ``gyrolab`` package: {relative path: source}. Returns its folder."""
    pkg = tmp_path / PACKAGE
    for rel, src in {"__init__.py": "", **files}.items():
        path = pkg / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(src, encoding="utf-8")
    return pkg


GOOD = {
    "__init__.py": "from .errors import GyrolabError\n__version__ = '0'\n",
    "errors.py": "class GyrolabError(Exception):\n    pass\n",
    "_kernels.py": "def kernel():\n    return 1\n",
    "units.py": "from .errors import GyrolabError\n__all__ = ['UNITS']\nUNITS = {}\n",
    "allan.py": "from . import _kernels\nfrom .units import UNITS, __all__\nimport gyrolab.errors\n",
    "io/__init__.py": "from .table import read_table\nfrom . import table\n",
    "io/table.py": "from .. import units\nfrom ..allan import UNITS\n\ndef read_table():\n    return units.UNITS\n",
    "tuning.py": "from gyrolab.io import table as t\nfrom . import allan\n\ndef f():\n    return t.read_table()\n",
    "cli.py": "from . import __version__\nfrom .io import read_table\n\ndef main():\n    from . import tuning\n",
}


def test_a_layered_fake_package_passes_every_check(tmp_path):
    pkg = _package(tmp_path, GOOD)
    assert unplaced_modules(pkg, FAKE_LAYERS) == []
    assert upward_imports(pkg, FAKE_LAYERS) == []
    assert import_cycles(pkg) == []
    assert private_imports(pkg) == []


def test_relative_and_absolute_imports_resolve_to_modules(tmp_path):
    pkg = _package(tmp_path, GOOD)
    imports, bindings, _ = read_imports(pkg)
    edges = {(i.source, i.target) for i in imports}
    # `from .. import units` in io/table.py, `from . import table` in io/__init__.py,
    # `from gyrolab.io import table as t`, `import gyrolab.errors`, `from . import __version__`
    assert {("io.table", "units"), ("io.table", "allan"), ("io", "io.table"), ("tuning", "io.table"),
            ("allan", "errors"), ("cli", "__init__"), ("cli", "tuning"), ("allan", "_kernels")} <= edges
    assert bindings["tuning"]["t"] == "io.table"
    assert bindings["io.table"]["units"] == "units"
    names = {(i.source, i.target): i.names for i in imports}
    assert names[("allan", "units")] == ("UNITS", "__all__")


def test_an_upward_import_is_reported_with_its_line_even_inside_a_function(tmp_path):
    files = dict(GOOD)
    files["units.py"] += "\n\ndef lazy():\n    from .io.table import read_table\n    return read_table\n"
    pkg = _package(tmp_path, files)
    problems = upward_imports(pkg, FAKE_LAYERS)
    assert len(problems) == 1
    assert "gyrolab.units (ground floor), line 7: imports gyrolab.io.table (middle floor)" in problems[0]


def test_an_import_of_a_module_that_is_not_there_is_reported(tmp_path):
    files = dict(GOOD, **{"tuning.py": "from .logs import read_raw_log\n"})
    problems = upward_imports(_package(tmp_path, files), FAKE_LAYERS)
    assert problems == ["gyrolab.tuning, line 1: imports gyrolab.logs, which is no module in the tree"]


def test_a_module_on_no_floor_is_reported_with_its_importers(tmp_path):
    files = dict(GOOD, **{"logs.py": "X = 1\n", "cli.py": GOOD["cli.py"] + "from .logs import X\n"})
    problems = unplaced_modules(_package(tmp_path, files), FAKE_LAYERS)
    assert len(problems) == 1
    assert problems[0].startswith("gyrolab.logs (imported by cli) is on no floor: add it to LAYERS")


def test_a_cycle_closed_by_a_lazy_import_is_found(tmp_path):
    files = dict(GOOD)
    files["tuning.py"] = "from .cli import main\n"
    pkg = _package(tmp_path, files)
    problems = import_cycles(pkg)
    assert len(problems) == 1
    assert problems[0].startswith("import cycle cli -> tuning -> cli:")
    assert "cli -> tuning (line 5 of cli)" in problems[0]


def test_a_deferred_import_counts_as_an_import_and_binds_its_name(tmp_path):
    # gyrolab._lazy: `x = lazy_import("gyrolab.y")` is a dependency on y (layers, cycles) and
    # binds x to y (private attributes); a third-party name ("pandas") is no gyrolab module
    files = dict(GOOD)
    files["units.py"] += 'from ._lazy import lazy_import\ntable = lazy_import("gyrolab.io.table")\npd = lazy_import("pandas")\n'
    files["allan.py"] += 'k = lazy_import("gyrolab._kernels")\n\ndef f():\n    return k._secret\n'
    files["_lazy.py"] = "def lazy_import(name):\n    return name\n"
    pkg = _package(tmp_path, files)
    layers = (("ground", FAKE_LAYERS[0][1] + ("_lazy",)),) + FAKE_LAYERS[1:]
    imports, bindings, _ = read_imports(pkg)
    assert ("units", "io.table") in {(i.source, i.target) for i in imports}
    assert bindings["units"]["table"] == "io.table" and "pd" not in bindings["units"]
    assert bindings["allan"]["k"] == "_kernels"
    problems = upward_imports(pkg, layers)
    assert len(problems) == 1 and "gyrolab.units (ground floor), line 5: imports gyrolab.io.table" in problems[0]
    assert any("units -> io.table" in p or "io.table -> units" in p for p in import_cycles(pkg))
    assert any("k._secret" in p for p in private_imports(pkg))


def test_a_diamond_is_not_a_cycle(tmp_path):
    files = {"a.py": "from . import b, c\n", "b.py": "from . import d\n", "c.py": "from . import d\n", "d.py": ""}
    assert import_cycles(_package(tmp_path, files)) == []


def test_a_three_module_cycle_is_one_problem(tmp_path):
    files = {"a.py": "from . import b\n", "b.py": "from .c import x\n", "c.py": "x = 1\nimport gyrolab.a\n"}
    problems = import_cycles(_package(tmp_path, files))
    assert len(problems) == 1
    assert problems[0].startswith("import cycle a -> b -> c -> a:")


def test_private_names_are_caught_by_import_and_by_attribute(tmp_path):
    files = dict(GOOD)
    files["units.py"] += "_factor = 2\n_TABLE = {}\n"
    files["allan.py"] += "from .units import _factor\n"
    files["tuning.py"] += "\ndef g():\n    return t.units._TABLE\n"
    problems = private_imports(_package(tmp_path, files))
    assert len(problems) == 2
    assert problems[0].startswith("gyrolab.allan, line 4: imports the private _factor from gyrolab.units")
    assert problems[1].startswith("gyrolab.tuning, line 8: uses the private t.units._TABLE of gyrolab.units")


def test_private_modules_and_own_private_names_are_fine(tmp_path):
    files = dict(GOOD)
    files["allan.py"] += "_local = 1\n\ndef h():\n    return _kernels.kernel(), _local\n"
    assert private_imports(_package(tmp_path, files)) == []


@pytest.mark.parametrize(("text", "cited"), [
    ("see docs/method.md and `gyrolab/model.py: compensate`.", ["docs/method.md", "gyrolab/model.py"]),
    ("(METHOD.md §4)", ["METHOD.md"]),
    ("[the method](docs/method.md)", ["docs/method.md"]),
    ("read data/raw/static_short.csv.", ["data/raw/static_short.csv"]),
    ("data/params/<stem>.json and gyrolab/*.py", ["data/params/", "gyrolab/"]),
    ("github.com/tomisuarez2/ImuCalibration/README.md", []),
    ("https://example.org/docs/a.md", []),
    ("out_dir = 'build/notebooks/fig1'; metadata/x", []),
    ("gyrolab.io.read_imu_log and 2 deg/s", []),
    ("tests/test_logs.py regenerates", ["tests/test_logs.py"]),
])
def test_citations_are_read_from_text(text, cited):
    assert cited_paths(text) == cited


def test_missing_citations_are_reported_where_they_are(tmp_path):
    pkg = _package(tmp_path, {"allan.py": '"""Eq. 13.\n\nSee docs/method.md and gyrolab/gone.py.\n"""\n'})
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "method.md").write_text("The method, beside README.md.\n", encoding="utf-8")
    (tmp_path / "README.md").write_text("# x\n\nRead [the method](docs/method.md), METHOD.md.\n", encoding="utf-8")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "README.md").write_text("This README.md; data/raw/x.csv.\n", encoding="utf-8")
    (tmp_path / "notebooks").mkdir()
    cells = [{"cell_type": "markdown", "source": ["# A\n", "See docs/cli.md.\n"], "metadata": {}},
             {"cell_type": "code", "source": 'log = "data/README.md"\n', "metadata": {}, "outputs": []}]
    (tmp_path / "notebooks" / "a.ipynb").write_text(json.dumps({"cells": cells}), encoding="utf-8")
    assert sorted(missing_citations(tmp_path, pkg)) == [
        "README.md, line 3: cites METHOD.md, which is not in the tree",
        "data/README.md, line 1: cites data/raw/x.csv, which is not in the tree",
        "gyrolab/allan.py, line 3 (docstring of module): cites gyrolab/gone.py, which is not in the tree",
        "notebooks/a.ipynb, cell 1: cites docs/cli.md, which is not in the tree",
    ]


def test_names_attributed_to_a_module_must_be_defined_in_it(tmp_path):
    _package(tmp_path, {"model.py": "from .units import UNITS\nMPU = 1\n\nclass GyroSpec:\n    lsb: float = 1.0\n\n"
                                    "    def counts(self):\n        pass\n\ndef compensate():\n    pass\n"})
    (tmp_path / "README.md").write_text(
        "`gyrolab/model.py: compensate, MPU, GyroSpec.lsb, GyroSpec.counts`\n"
        "`gyrolab/model.py: UNITS, gone` and `gyrolab/absent.py: x`\n", encoding="utf-8")
    assert missing_names(tmp_path) == [
        "README.md, line 2: gyrolab/model.py defines no UNITS; name the module that defines it",
        "README.md, line 2: gyrolab/model.py defines no gone; name the module that defines it",
    ]
