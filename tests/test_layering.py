"""The package's layers, checked on the source: an AST scan of every import of every module of
`robofish_cosim/`, `agents/`, `fmu_build/` and `studies/`, module-level and inside functions alike
(docs/architecture.md draws them).

    task/         the paper's task without FMUs (constants, objective, CPG command, metrics): numpy only
    cosim/        the co-simulation core (FMU, master, pike + N-CPG system): task, paths
    scenario/     scenario files and disturbances: task, cosim, paths
    io/           traces, SSP export: task, cosim, paths
    envs/         the Gymnasium env: task, cosim, scenario, paths
    agents/       DQN, PSO (generic, outside the package): task and the leaves
    figures/      plots from arrays and traces: anything below them
    experiments/  what a user does, in rooms (ROOMS: which room may import which): anything
                  below, figures, the FMU build
    cli/          the `robofish` command, one package (its modules import each other): anything;
                  nothing outside it imports it
    fmu_build/    building the FMUs: nothing of the package
    studies/      the scripts behind docs/: anything but cli; nothing imports them

No two modules import each other, directly or round a loop; no module is over
MAX_MODULE_LINES lines or without an opening docstring.

`paths` (where files are), `errors` (the input-error types) and `outputs` (atomic writes, the
locked output folder) are leaves: they import nothing of the package but each other, and are
open to every layer but task.
The package root `robofish_cosim/__init__.py` (the version, the env registration) is open to
every layer: importing any submodule runs it anyway.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "robofish_cosim"

LEAVES = {"paths", "errors", "outputs"}
BELOW_TOP = {"task", "cosim", "scenario", "io", "envs", "agents"} | LEAVES
ALLOWED: dict[str, set[str]] = {
    "task": set(),
    "cosim": {"task"} | LEAVES,
    "scenario": {"task", "cosim"} | LEAVES,
    "io": {"task", "cosim"} | LEAVES,
    "envs": {"task", "cosim", "scenario"} | LEAVES,
    "agents": {"task"} | LEAVES,
    "experiments": BELOW_TOP | {"figures", "fmu_build"},
    "figures": BELOW_TOP,
    **{leaf: LEAVES for leaf in LEAVES},
    "root": {"envs"},
    "cli": BELOW_TOP | {"experiments", "figures", "fmu_build"},
    "fmu_build": set(),
    "studies": BELOW_TOP | {"experiments", "figures", "fmu_build"},
}
OPEN = {"root"}  # importable from every layer


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer_of(module: str) -> str | None:
    """The layer of a module of the project, None for anything else (stdlib, third party)."""
    parts = module.split(".")
    if parts[0] in ("agents", "fmu_build", "studies"):
        return parts[0]
    if parts[0] != PACKAGE:
        return None
    return parts[1] if len(parts) > 1 else "root"


def _is_module(name: str) -> bool:
    p = ROOT.joinpath(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, module) for every import in `source`, relative imports resolved; `from X import y`
    counts as an import of X.y when that is a module."""
    out: list[tuple[int, str]] = []
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.append((node.lineno, sub if _is_module(sub) else target))
    return out


def violations_in(path: Path, source: str | None = None) -> list[str]:
    module = module_name(path)
    src_layer = layer_of(module)
    assert src_layer in ALLOWED, f"{path.relative_to(ROOT)}: module in no layer ({src_layer}); add it to ALLOWED"
    text = path.read_text() if source is None else source
    found = []
    for line, target in sorted(set(imported_modules(text, module, path.name == "__init__.py"))):
        dst = layer_of(target)
        if dst is None or dst == src_layer or dst in OPEN or dst in ALLOWED[src_layer]:
            continue
        found.append(f"{path.relative_to(ROOT)}:{line}: {src_layer} imports {target} ({dst})")
    return found


def project_modules() -> list[Path]:
    return [p for top in (PACKAGE, "agents", "fmu_build", "studies") for p in sorted((ROOT / top).rglob("*.py"))]


def test_every_module_keeps_to_its_layer():
    found = [v for p in project_modules() for v in violations_in(p)]
    assert not found, "layering violations:\n" + "\n".join(found)


def test_the_scan_sees_every_module_and_function_level_imports():
    names = {module_name(p) for p in project_modules()}
    for m in ("robofish_cosim.cosim.fish", "robofish_cosim.task.objective", "robofish_cosim.scenario.loader",
              "robofish_cosim.io.trace", "robofish_cosim.experiments.single_run.run", "robofish_cosim.experiments.cpg_tools.paper_figures",
              "robofish_cosim.envs.pike_ncpg", "agents.dqn"):
        assert m in names
    # a made-up cosim module with a function-level relative import of an experiment and an
    # absolute import of cli: both reported, with their lines
    fake = ROOT / PACKAGE / "cosim" / "fake.py"
    src = "import numpy\nfrom ..task import paper\n\ndef f():\n    from ..experiments.single_run import run\n" \
          "    import robofish_cosim.cli\n    from .. import paths\n"
    assert violations_in(fake, src) == [
        f"{PACKAGE}/cosim/fake.py:5: cosim imports robofish_cosim.experiments.single_run.run (experiments)",
        f"{PACKAGE}/cosim/fake.py:6: cosim imports robofish_cosim.cli (cli)"]
    # task may import nothing of the package but itself
    assert violations_in(ROOT / PACKAGE / "task" / "fake.py", "from ..cosim import fish\nfrom . import paper\n") == [
        f"{PACKAGE}/task/fake.py:1: task imports robofish_cosim.cosim.fish (cosim)"]


def test_the_build_and_the_studies_are_layers_too():
    names = {module_name(p) for p in project_modules()}
    assert {"fmu_build.schema", "studies.results"} <= names
    assert violations_in(ROOT / "fmu_build" / "fake.py", "from robofish_cosim.paths import ROOT\n") == [
        "fmu_build/fake.py:1: fmu_build imports robofish_cosim.paths (paths)"]
    assert violations_in(ROOT / PACKAGE / "experiments" / "fake.py", "def f():\n    import studies.results\n") == [
        f"{PACKAGE}/experiments/fake.py:2: experiments imports studies.results (studies)"]
    assert violations_in(ROOT / "studies" / "fake.py", "from robofish_cosim.experiments.single_run import run\n"
                         "from robofish_cosim.cli import main\n") == [
        "studies/fake.py:2: studies imports robofish_cosim.cli (cli)"]


def test_nothing_imports_cli():
    found = [v for p in project_modules() if layer_of(module_name(p)) != "cli" for v in violations_in(p)
             if v.endswith("(cli)")]
    assert not found


def test_the_cli_package_is_the_top_layer():
    """Every module of robofish_cosim/cli/ is in the layer cli: they import each other and anything
    below; an import of any of them from outside is reported."""
    cli_modules = {module_name(p) for p in project_modules() if layer_of(module_name(p)) == "cli"}
    assert {"robofish_cosim.cli", "robofish_cosim.cli.model", "robofish_cosim.cli.runs"} <= cli_modules
    assert all(m == "robofish_cosim.cli" or m.startswith("robofish_cosim.cli.") for m in cli_modules)
    assert violations_in(ROOT / PACKAGE / "cli" / "fake.py", "from . import model\nfrom .lazy import _lazy\n"
                         "from ..experiments.single_run import run\nimport fmu_build\n") == []
    assert violations_in(ROOT / PACKAGE / "figures" / "fake.py", "from ..cli.arguments import _seed\n") == [
        f"{PACKAGE}/figures/fake.py:1: figures imports robofish_cosim.cli.arguments (cli)"]


def test_every_import_of_the_project_names_what_exists():
    """Function-level imports run only when their function does: check them all on the source
    (module exists, and each imported name is defined there), so a moved module cannot hide."""
    import importlib
    missing = []
    for p in project_modules():
        module = module_name(p)
        package = module if p.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    target = ".".join(base[:len(base) - (node.level - 1)] + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if layer_of(target) is None:
                    continue
                try:
                    mod = importlib.import_module(target)
                except ImportError as e:
                    missing.append(f"{p.relative_to(ROOT)}:{node.lineno}: {target} ({e})")
                    continue
                missing += [f"{p.relative_to(ROOT)}:{node.lineno}: {target} has no {a.name}" for a in node.names
                            if a.name != "*" and not hasattr(mod, a.name) and not _is_module(f"{target}.{a.name}")]
    assert not missing, "imports of what does not exist:\n" + "\n".join(missing)


# ---------------------------------------------------------------- rooms, loops and module size

#: experiments/ is one floor of rooms; a room may import the rooms named here (and nothing else
#: of experiments/ but itself): the execution layer at the bottom, batches of runs at the top.
ROOMS: dict[str, set[str]] = {
    "execution": set(),
    "single_run": {"execution"},
    "optimisation": {"execution"},
    "cpg_tools": set(),
    "servo_identification": set(),
    "export": set(),
    "console": {"export"},
    "adaptation": {"execution", "single_run"},
    "batch": {"execution", "single_run", "optimisation"},
}
#: The longest a module may be (lines, docstring included): past it a module holds more than one job.
MAX_MODULE_LINES = 400


def room_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if parts[:2] == [PACKAGE, "experiments"] and len(parts) > 2 else None


def room_violations_in(path: Path, source: str | None = None) -> list[str]:
    module = module_name(path)
    room = room_of(module)
    if room is None:
        return []
    assert room in ROOMS, f"{path.relative_to(ROOT)}: experiments/{room}/ is in no room; add it to ROOMS"
    text = path.read_text() if source is None else source
    found = []
    for line, target in sorted(set(imported_modules(text, module, path.name == "__init__.py"))):
        other = room_of(target)
        if other is not None and other != room and other not in ROOMS[room]:
            found.append(f"{path.relative_to(ROOT)}:{line}: experiments/{room} imports {target} (experiments/{other})")
    return found


def test_every_experiment_keeps_to_its_room():
    found = [v for p in project_modules() for v in room_violations_in(p)]
    assert not found, "room violations:\n" + "\n".join(found)
    # a made-up execution module importing a sweep: reported
    fake = ROOT / PACKAGE / "experiments" / "execution" / "fake.py"
    assert room_violations_in(fake, "def f():\n    from ..batch import sweep\n") == [
        f"{PACKAGE}/experiments/execution/fake.py:2: experiments/execution imports "
        f"{PACKAGE}.experiments.batch.sweep (experiments/batch)"]


def import_graph(sources: dict[str, tuple[str, bool]]) -> dict[str, set[str]]:
    """module -> the project's modules it imports (module level and inside functions alike);
    `sources` maps a module to (its source, whether it is a package's __init__)."""
    graph = {}
    for module, (text, is_package) in sources.items():
        targets = {t for _line, t in imported_modules(text, module, is_package)}
        # `import a.b.c` also runs a and a.b: only the named module counts as the edge
        graph[module] = {t for t in targets if t in sources and t != module}
    return graph


def import_loops(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    loops: list[list[str]] = []

    def visit(v: str) -> None:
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
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                loops.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(loops)


def test_no_two_modules_import_each_other():
    sources = {module_name(p): (p.read_text(), p.name == "__init__.py") for p in project_modules()}
    loops = import_loops(import_graph(sources))
    assert not loops, "import loops (each line: modules that import each other, directly or round a loop):\n" + \
        "\n".join(" <-> ".join(c) for c in loops)


def test_the_loop_check_finds_a_loop_through_a_function_level_import():
    a, b, d = (f"{PACKAGE}.scenario.{m}" for m in "abd")
    sources = {a: ("from .b import x\n", False), b: ("def f():\n    from .a import y\n", False),
               d: ("from .a import z\n", False)}
    assert import_loops(import_graph(sources)) == [[a, b]]
    sources[b] = ("import numpy\n", False)
    assert import_loops(import_graph(sources)) == []


def test_every_module_has_one_job_and_at_most_400_lines():
    """Each module opens with a docstring saying what it is for, and is short enough to hold one job."""
    long, silent = [], []
    for p in project_modules():
        text = p.read_text()
        n = text.count("\n") + (0 if text.endswith("\n") or not text else 1)
        if n > MAX_MODULE_LINES:
            long.append(f"{p.relative_to(ROOT)}: {n} lines")
        if text.strip() and not ast.get_docstring(ast.parse(text)):
            silent.append(str(p.relative_to(ROOT)))
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by job):\n" + "\n".join(long)
    assert not silent, "modules without an opening docstring:\n" + "\n".join(silent)
