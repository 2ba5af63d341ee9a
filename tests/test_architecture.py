"""The house rules, checked on the source: no import cycles (function-level imports included), one module
talks to SUMO, nothing edits sys.path, the engine knows no scenario, the CLI holds no study."""

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("agent", "scenarios", "sumo_net")


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            parts = path.relative_to(REPO).with_suffix("").parts
            name = ".".join(("dobdrive",) + (parts[:-1] if parts[-1] == "__init__" else parts))
            out[name] = path
    return out


def _imports(path: Path, name: str, modules: dict) -> set[str]:
    """Every project module ``path`` imports, at any depth of the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def test_no_import_cycles_function_level_imports_included():
    modules = _modules()
    graph = {name: _imports(path, name, modules) for name, path in modules.items()}
    # a package's __init__ importing its own submodules lazily is not a cycle of the code
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []
    counter = [0]

    def visit(node):
        index[node] = low[node] = counter[0]
        counter[0] += 1
        stack.append(node)
        on_stack.add(node)
        for succ in graph[node]:
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for node in graph:
        if node not in index:
            visit(node)
    assert not cycles, cycles


def test_only_the_adapter_talks_to_sumo_and_nothing_edits_sys_path():
    for name, path in _modules().items():
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        imported = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                imported.add(node.module.split(".")[0])
        if name != "dobdrive.agent.sumo_adapter":
            assert not imported & {"libsumo", "traci"}, name
        assert "sys.path.insert" not in text and "sys.path.append" not in text, name


def test_the_agent_package_knows_no_scenario_and_the_cli_holds_no_study():
    modules = _modules()
    for name, path in modules.items():
        if name.startswith("dobdrive.agent"):
            assert not any(dep.startswith(("dobdrive.scenarios", "dobdrive.sumo_net")) for dep in _imports(path, name, modules)), name
    for path in sorted((REPO / "scenarios" / "cli").glob("*.py")):
        if path.stem in ("bench", "bench_floor"):  # the bench command measures; it holds no study either
            continue
        cli = path.read_text(encoding="utf-8")
        for marker in ("def write_atomically", "def check_writable", "perf_counter() - t0) / ", "design_region(",
                       "LocalPool"):
            assert marker not in cli, (path.name, marker)


def test_one_import_name_every_package_folder_mapped_under_dobdrive():
    """``pip install`` adds only ``dobdrive``: pyproject lists every package folder under it, and the
    installed distribution (built by setuptools from that table) names ``dobdrive`` as its one top-level."""
    import tomllib
    from importlib import metadata

    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    folders = {".".join(("dobdrive",) + init.parent.relative_to(REPO).parts)
               for package in PACKAGES for init in (REPO / package).rglob("__init__.py")}
    assert set(setuptools["packages"]) == folders
    assert setuptools["package-dir"] == {f"dobdrive.{package}": package for package in PACKAGES}
    assert all(key.startswith("dobdrive.") for key in setuptools["package-data"])
    assert metadata.distribution("dobdrive").read_text("top_level.txt").split() == ["dobdrive"]
    entry_points = {ep.value.partition(":")[0].split(".")[0] for ep in metadata.entry_points(group="console_scripts")
                    if ep.dist and ep.dist.name == "dobdrive"}
    assert entry_points == {"dobdrive"}


def test_no_list_of_choices_is_written_twice():
    """The choice lists live in ``dobdrive.agent.choices``; no module writes one of them out again (in any
    order), and no two modules write the same list of three or more names."""
    from dobdrive.agent import choices

    known = {frozenset(getattr(choices, name)): name for name in choices.__all__}
    seen: dict[frozenset, str] = {}
    for name, path in _modules().items():
        if name == "dobdrive.agent.choices":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Tuple) and len(node.elts) >= 2 and all(
                    isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts):
                values = frozenset(e.value for e in node.elts)
                assert values not in known, f"{name}:{node.lineno} writes choices.{known[values]} again"
                if len(values) >= 3 and seen.get(values, name) != name:
                    raise AssertionError(f"{name}:{node.lineno} and {seen[values]} write {sorted(values)}")
                seen.setdefault(values, name)


def test_the_engine_loop_is_its_steps_on_one_screen():
    """``engine._loop`` reads as the documented steps in at most 40 lines; checking the command and recording
    are named helpers beside it."""
    import inspect

    from dobdrive.agent import engine

    source = inspect.getsource(engine._loop)
    assert len(source.splitlines()) <= 40
    for step in ("1. measure", "2. control", "3. integrate", "4. move, 5. step", "6. record"):
        assert step in source, step
    for helper in ("_control_stage", "_record_stage", "_world_stage", "_grip_stage", "_checked_command"):
        assert callable(getattr(engine, helper)), helper


ROOMS = ("cli", "sweep", "studies", "output")
# what each room of scenarios/ may import besides itself; the core (api, config, worlds, vehicles) imports no room
ROOM_MAY_IMPORT = {"core": set(), "output": {"core"}, "sweep": {"core", "output"}, "studies": {"core", "output"},
                   "cli": {"core", "output", "sweep", "studies"}}


def _room(module: str) -> str | None:
    """The room of a ``dobdrive.scenarios`` module: ``core`` for the modules at its top, ``None`` elsewhere.

    The package itself (its lazy facade for scripts, ``from dobdrive.scenarios import run_table2``) and the
    example scripts a user copies are users of the rooms, not rooms."""
    parts = module.split(".")
    if parts[:2] != ["dobdrive", "scenarios"] or len(parts) == 2 or parts[2] == "examples":
        return None
    return parts[2] if parts[2] in ROOMS else "core"


def test_the_rooms_of_scenarios_import_only_what_their_rule_allows():
    """The core imports no room, ``output/`` only the core, ``sweep/`` and ``studies/`` the core and ``output/``,
    and only ``cli/`` imports everything."""
    modules = _modules()
    assert {_room(name) for name in modules} - {None} == set(ROOM_MAY_IMPORT)
    for name, path in modules.items():
        room = _room(name)
        if room is None:
            continue
        for dep in _imports(path, name, modules):
            other = _room(dep)
            assert other in (None, room) or other in ROOM_MAY_IMPORT[room], f"{name} ({room}) imports {dep} ({other})"


MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 60  # the def line to the last line, its docstring included
MAX_COMPLEXITY = 15  # radon's cyclomatic complexity
# the functions allowed over a limit, each with why; an entry that is no longer over its limit fails the test
LIMIT_EXCEPTIONS = {
    "scenarios/cli/bench_floor.py:plain_float_loop": "the plain-float floor of `bench --only loop`: the engine's "
    "per-step work written as one plain Python loop with no calls, on purpose (a helper call per step would be "
    "work the floor does not do)",
}


def _package_sources():
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            yield path.relative_to(REPO).as_posix(), path.read_text(encoding="utf-8")


def _function_blocks(source: str):
    """(qualified name, lines, complexity) of every function and method, by radon."""
    from radon.complexity import cc_visit

    for block in cc_visit(source):
        for item in [block, *getattr(block, "methods", [])]:
            if item.__class__.__name__ != "Class":
                yield item.fullname, item.endline - item.lineno + 1, item.complexity


def test_no_module_over_500_lines_no_function_over_60_lines_or_complexity_15():
    """The house's size rules (radon's cyclomatic complexity), with every exception named above and why."""
    over, seen = [], set()
    for relative, source in _package_sources():
        lines = len(source.splitlines())
        if lines > MAX_MODULE_LINES and relative not in LIMIT_EXCEPTIONS:
            over.append(f"{relative}: {lines} lines")
        for name, length, complexity in _function_blocks(source):
            key = f"{relative}:{name}"
            if length > MAX_FUNCTION_LINES or complexity > MAX_COMPLEXITY:
                seen.add(key)
                if key not in LIMIT_EXCEPTIONS:
                    over.append(f"{key}: {length} lines, complexity {complexity}")
        if lines > MAX_MODULE_LINES:
            seen.add(relative)
    assert not over, "\n".join(over)
    assert set(LIMIT_EXCEPTIONS) <= seen, f"no longer over a limit, drop: {sorted(set(LIMIT_EXCEPTIONS) - seen)}"
