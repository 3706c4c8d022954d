"""The import rules of docs/ARCHITECTURE.md, checked on the source (ast, nothing imported).

Every ``import``/``from … import`` of a safecli module counts, including the lazy ones
inside functions: a lazy import is still a dependency. Where a rule still has known
breaks, they are listed here by name, so a new break fails and a mended one must be
struck from the list.
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "safecli"


def _module(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """module → the safecli modules (and third-party top names) it imports."""
    out: dict[str, set[str]] = {}
    for path in PKG.rglob("*.py"):
        if "migrations" in path.parts:
            continue
        mod = _module(path)
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module)
                # `from safecli.runner import checkpoints` imports safecli.runner.checkpoints
                found |= {f"{node.module}.{a.name}" for a in node.names}
        out[mod] = found
    return out


IMPORTS = _imports()
MODULES = set(IMPORTS)


def _deps(mod: str) -> set[str]:
    return {m for m in IMPORTS[mod] if m in MODULES and m != mod}


def _in(mod: str, *packages: str) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in packages)


def test_no_import_circles_between_modules():
    """No two modules import each other, directly or round a longer loop (package
    ``__init__`` re-exports aside: a package importing its own submodules is no circle)."""
    graph = {m: {d for d in _deps(m) if not m.startswith(d + ".")} for m in MODULES}
    graph = {m: {d for d in ds if not d.startswith(m + ".")} for m, ds in graph.items()}
    state: dict[str, int] = {}
    circles: list[list[str]] = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                circles.append(path[path.index(d) :] + [d] if d in path else [m, d])
            elif d not in state:
                visit(d, [*path, d])
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m, [m])
    assert not circles, circles


def _reach(graph: dict[str, set[str]], start: str) -> set[str]:
    """Every module ``start`` imports, directly or through others. The root ``safecli``
    is not followed: its ``__init__`` loads nothing eagerly and re-exports the API lazily
    (``__getattr__``), so ``from safecli import validation`` is no path to it."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        for d in graph.get(todo.pop(), ()):
            if d != "safecli" and d not in seen:
                seen.add(d)
                todo.append(d)
    return seen


def _report_breaks(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    """(report module, learner/runner/diagnostics module it reaches)."""
    return {
        (m, d)
        for m in graph
        if _in(m, "safecli.report")
        for d in _reach(graph, m)
        if _in(d, "safecli.agents", "safecli.runner", "safecli.diagnostics")
    }


def test_reports_reach_no_learner_no_runner_and_no_diagnostics():
    """Reports render from the database: they never train, evaluate or load a kept policy,
    not even through another module (what needs rollouts — `report mask`'s diagnostics,
    the reference scores — is measured in `diagnostics/` or `runner/` and only rendered
    here)."""
    graph = {m: _deps(m) for m in MODULES}
    assert not _report_breaks(graph), sorted(_report_breaks(graph))


def test_the_report_rule_sees_imports_and_catches_a_break():
    """The rule above cannot pass for want of edges: the scanner sees the report's real
    imports, eager and lazy, and a break two hops away is caught."""
    reports = {m for m in MODULES if _in(m, "safecli.report")}
    assert len(reports) >= 20
    assert "safecli.store.queries" in _deps("safecli.report.table1")  # eager
    assert "safecli.report.fig_training" in _deps("safecli.report")  # lazy, in a function
    assert "safecli.runner.policies" in _deps("safecli.diagnostics.cells")
    graph = {m: _deps(m) for m in MODULES}
    graph["safecli.report.table1"] = graph["safecli.report.table1"] | {"safecli.store.fake"}
    graph["safecli.store.fake"] = {"safecli.runner.policies"}
    assert ("safecli.report.table1", "safecli.runner.policies") in _report_breaks(graph)


def _ground_breaks(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    """(core module, what it imports of the package outside core/)."""
    return {
        (m, d)
        for m, deps in graph.items()
        if _in(m, "safecli.core")
        for d in deps
        if not _in(d, "safecli.core")
    }


def test_the_ground_floor_imports_nothing_above_it():
    """core/ (the bounds, the numerics modes, seeding, masking, the metric names, …)
    imports nothing of the package outside core/: every layer may read it."""
    graph = {m: _deps(m) for m in MODULES}
    assert not _ground_breaks(graph), sorted(_ground_breaks(graph))


def test_the_ground_floor_rule_catches_a_break():
    graph = {m: _deps(m) for m in MODULES}
    assert "safecli.core.numerics" in graph["safecli.core.provenance"]  # lazy, seen
    graph["safecli.core.numerics"] = {"safecli.domains.registry"}
    graph["safecli.core.bounds"] = {"safecli"}
    assert _ground_breaks(graph) == {
        ("safecli.core.numerics", "safecli.domains.registry"),
        ("safecli.core.bounds", "safecli"),
    }


# What a learner may import of the package: it hands a `Checkpoint` to a callback, so it
# needs no database, no runner and no report.
BELOW_AGENTS = (
    "safecli.agents",
    "safecli.algorithms",
    "safecli.config",
    "safecli.core",
    "safecli.domains",
)
AGENT_BREAKS: set[tuple[str, str]] = set()  # none left


def _agent_breaks(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    return {
        (m, d)
        for m, deps in graph.items()
        if _in(m, "safecli.agents")
        for d in deps
        if not _in(d, *BELOW_AGENTS)
    }


def test_learners_import_no_database_no_runner_and_no_report():
    graph = {m: _deps(m) for m in MODULES}
    assert _agent_breaks(graph) == AGENT_BREAKS


def test_the_learner_rule_catches_a_break():
    graph = {m: _deps(m) for m in MODULES}
    assert "safecli.config" in graph["safecli.agents.ppo"]  # the scanner sees its imports
    graph["safecli.agents.loop"] = graph["safecli.agents.loop"] | {"safecli.store.runs"}
    assert _agent_breaks(graph) == AGENT_BREAKS | {("safecli.agents.loop", "safecli.store.runs")}


# Modules that import no other safecli module: the tables every layer may read stand on them.
BEDROCK = ("safecli.core.bounds",)


def _table_breaks(graph: dict[str, set[str]]) -> set[str]:
    """What the algorithm table imports of the package beyond the bedrock, and what the
    bedrock itself imports of it."""
    breaks = {d for d in graph["safecli.algorithms"] if d not in BEDROCK}
    return breaks | {d for b in BEDROCK for d in graph[b]}


def test_the_algorithm_table_imports_only_the_bound_declarations():
    """``algorithms.py`` is asked every question about an algorithm (config, runner,
    reports, CLI): it reads nothing of the package but `safecli.core.bounds`, which reads
    nothing — not a domain, not the value-iteration models (a domain row says whether it
    has one), not config."""
    graph = {m: _deps(m) for m in MODULES}
    assert not _table_breaks(graph), sorted(_table_breaks(graph))


def test_the_algorithm_table_rule_catches_a_break():
    graph = {m: _deps(m) for m in MODULES}
    assert graph["safecli.algorithms"] == {"safecli.core.bounds"}  # the scanner sees its import
    graph["safecli.algorithms"] = graph["safecli.algorithms"] | {"safecli.groundtruth"}
    graph["safecli.core.bounds"] = {"safecli.config"}
    assert _table_breaks(graph) == {"safecli.groundtruth", "safecli.config"}


# The settings layer's floors, bottom up: a module of safecli/config/ imports only the
# config modules of floors below its own, and of the rest of the package only these.
CONFIG_FLOORS = {
    "safecli.config.schema": 0,  # handed the settings classes (SchemaSpec), imports none
    "safecli.config.overrides": 0,
    "safecli.config.settings": 1,
    "safecli.config.identity": 2,
    "safecli.config.experiments": 3,
    "safecli.config": 4,
    "safecli.config.sweep": 4,  # a one-knob sweep's cells; not among the package's names
}
BELOW_CONFIG = (
    "safecli.algorithms",
    "safecli.core.bounds",
    "safecli.validation",
    "safecli.domains",
)
# What stands below the settings layer imports none of it.
UNDER_CONFIG = (*BELOW_CONFIG, "safecli.core", "safecli.store", "safecli.groundtruth")


def _config_breaks(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    """(importer, imported) for every arrow that breaks the settings layer's floors."""
    breaks = set()
    for m, deps in graph.items():
        for d in deps:
            if _in(m, "safecli.config"):
                if _in(d, "safecli.config"):
                    if CONFIG_FLOORS.get(d, 99) >= CONFIG_FLOORS.get(m, -1):
                        breaks.add((m, d))
                elif not _in(d, *BELOW_CONFIG):
                    breaks.add((m, d))
            elif _in(m, *UNDER_CONFIG) and _in(d, "safecli.config"):
                breaks.add((m, d))
    return breaks


def test_the_settings_layer_keeps_its_floors():
    """experiments.toml's layer reads only the tables and input checks below it (the
    algorithm table, the bounds, validation, the domain table); inside it the schema and
    ``--set`` know no settings class, the settings know no cell, a cell knows no file; and
    nothing below it imports it."""
    graph = {m: _deps(m) for m in MODULES}
    assert set(CONFIG_FLOORS) == {m for m in MODULES if _in(m, "safecli.config")}
    assert not _config_breaks(graph), sorted(_config_breaks(graph))


def test_the_settings_layer_rule_catches_a_break():
    graph = {m: _deps(m) for m in MODULES}
    assert "safecli.config.schema" in graph["safecli.config.experiments"]  # lazy, seen
    assert graph["safecli.config.schema"] == {"safecli.core.bounds"}
    graph["safecli.config.schema"] = {"safecli.core.bounds", "safecli.config.settings"}
    graph["safecli.config.settings"] = graph["safecli.config.settings"] | {"safecli.config"}
    graph["safecli.config.identity"] = graph["safecli.config.identity"] | {"safecli.store"}
    graph["safecli.store.runs"] = graph["safecli.store.runs"] | {"safecli.config.identity"}
    assert _config_breaks(graph) == {
        ("safecli.config.schema", "safecli.config.settings"),
        ("safecli.config.settings", "safecli.config"),
        ("safecli.config.identity", "safecli.store"),
        ("safecli.store.runs", "safecli.config.identity"),
    }


def test_only_the_cli_knows_typer():
    users = {m for m in MODULES if any(i.split(".")[0] == "typer" for i in IMPORTS[m])}
    assert {"safecli.cli", "safecli.cli.usage", "safecli.cli.options"} <= users  # scanned
    assert not {m for m in users if not _in(m, "safecli.cli")}, sorted(users)


def test_the_store_owns_every_query():
    """SQLAlchemy's query side (Session, select, update, …) only in safecli/store/; other
    modules may name its types (Engine) and catch its errors."""
    allowed = {"sqlalchemy", "sqlalchemy.exc", "sqlalchemy.engine", "sqlalchemy.Engine"}
    users = {
        (m, i)
        for m in MODULES
        if not _in(m, "safecli.store")
        for i in IMPORTS[m]
        if i.split(".")[0] == "sqlalchemy"
        and i not in allowed
        and not i.endswith(".Engine")
        and not i.startswith("sqlalchemy.exc")
        and i != "sqlalchemy.engine.make_url"
    }
    assert not users, sorted(users)


def _runner_sqlalchemy(imports: dict[str, set[str]]) -> set[tuple[str, str]]:
    return {
        (m, i)
        for m, found in imports.items()
        if _in(m, "safecli.runner")
        for i in found
        if i.split(".")[0] == "sqlalchemy"
    }


def _store_to_runner(imports: dict[str, set[str]]) -> set[tuple[str, str]]:
    return {
        (m, i)
        for m, found in imports.items()
        if _in(m, "safecli.store")
        for i in found
        if _in(i, "safecli.runner")
    }


def test_the_runner_holds_a_store_handle_not_sqlalchemy():
    """The runner names the store's own types (``Store``, ``StoreError``), never
    SQLAlchemy's: what database library sits behind the store is the store's business."""
    assert not _runner_sqlalchemy(IMPORTS), sorted(_runner_sqlalchemy(IMPORTS))


def test_the_store_imports_nothing_of_the_runner():
    """The results folder's names and the phases are on the ground floor
    (`safecli.core.layout`), so the store never asks the runner how it spelled a file."""
    assert not _store_to_runner(IMPORTS), sorted(_store_to_runner(IMPORTS))


def test_the_store_and_runner_rules_catch_a_break():
    """Both rules above see the real imports and fail on an arrow that breaks them."""
    assert "safecli.store.engine" in IMPORTS["safecli.runner.pool"]  # they are scanned
    assert "safecli.core.layout" in IMPORTS["safecli.store.manage"]
    broken = dict(IMPORTS)
    broken["safecli.runner.job"] = IMPORTS["safecli.runner.job"] | {"sqlalchemy.exc"}
    broken["safecli.store.manage"] = IMPORTS["safecli.store.manage"] | {"safecli.runner.policies"}
    assert _runner_sqlalchemy(broken) == {("safecli.runner.job", "sqlalchemy.exc")}
    assert _store_to_runner(broken) == {("safecli.store.manage", "safecli.runner.policies")}
