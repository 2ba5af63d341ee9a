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
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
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
        if name.startswith("agent"):
            assert not any(dep.startswith(("scenarios", "sumo_net")) for dep in _imports(path, name, modules)), name
    cli = (REPO / "scenarios" / "cli.py").read_text(encoding="utf-8")
    for marker in ("def write_atomically", "def check_writable", "perf_counter() - t0) / ", "design_region(", "LocalPool"):
        assert marker not in cli, marker
    assert len(cli.splitlines()) < 800
