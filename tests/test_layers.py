"""skylane's layers, read from the source (``ast``, nothing is imported): data flows one way, config -> radio /
traffic / association -> env -> agents, baselines -> experiments (the engine) -> paper (the reproduction and the
study) -> cli (with bench beside experiments), and no model package imports anything above it; the module-level
import graph has no cycle.

Every ``import`` / ``from ... import`` counts, at module level or inside a function (a lazy import is a
dependency too); only ``if TYPE_CHECKING:`` blocks are left out (they never run). Third-party imports are not
edges (the env's rendering may import matplotlib).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import skylane

ROOT = Path(skylane.__file__).resolve().parent

MODEL = (
    "radio",
    "traffic",
    "association",
    "env",
    "agents",
    "baselines",
    "config",
    "registry",
    "oracle",
    "validation",
    "files",
    "folders",
)
ABOVE_MODELS = (
    "skylane.cli",
    "skylane.bench",
    "skylane.experiments",
    "skylane.paper",
    "skylane.integrations",
)
SIMULATOR = ("skylane.env", "skylane.agents", "skylane.baselines")


@cache
def modules() -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's ``__init__``)."""
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = ["skylane", *path.relative_to(ROOT).with_suffix("").parts]
        is_package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _statements(node: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement under ``node`` (functions and classes included) outside ``if TYPE_CHECKING:``."""
    for child in ast.iter_child_nodes(node):
        runs = child.orelse if isinstance(child, ast.If) and _is_type_checking(child.test) else [child]
        for stmt in runs:
            if isinstance(stmt, (ast.Import, ast.ImportFrom)):
                yield stmt
            else:
                yield from _statements(stmt)


@cache
def imports(module: str) -> tuple[tuple[str, int], ...]:
    """(imported skylane module, line) of each skylane import in ``module``: ``import a.b`` is ``a.b``; ``from a
    import name`` is the submodule ``a.name`` where there is one, else ``a`` (``name`` is an attribute of it)."""
    path, is_package = modules()[module]
    here = module.split(".") if is_package else module.split(".")[:-1]
    out = []
    for stmt in _statements(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(stmt, ast.Import):
            out += [(alias.name, stmt.lineno) for alias in stmt.names]
            continue
        base = here[: len(here) - stmt.level + 1] if stmt.level else []
        target = ".".join([*base, *([stmt.module] if stmt.module else [])])
        for alias in stmt.names:
            sub = f"{target}.{alias.name}"
            out.append((sub if sub in modules() else target, stmt.lineno))
    return tuple((name, line) for name, line in out if name == "skylane" or name.startswith("skylane."))


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _violations(importers: tuple[str, ...], forbidden: tuple[str, ...]) -> list[str]:
    return [
        f"{modules()[m][0].relative_to(ROOT.parent)}:{line}: {m} imports {target}"
        for m in modules()
        if _within(m, importers)
        for target, line in imports(m)
        if _within(target, forbidden)
    ]


def graph() -> dict[str, set[str]]:
    """Module -> the skylane modules it imports (an imported name resolved to the module that defines it)."""
    edges: dict[str, set[str]] = {m: set() for m in modules()}
    for m in modules():
        for target, _ in imports(m):
            while target and target not in modules():  # a module that does not exist: its package
                target = target.rpartition(".")[0]
            if target and target != m:
                edges[m].add(target)
    return edges


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``edges`` as [a, b, ..., a], or None if the graph is acyclic (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for start in sorted(edges):
        if start in state:
            continue
        path, stack = [start], [iter(sorted(edges[start]))]
        state[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            elif nxt not in state:
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(edges[nxt])))
    return None


def test_the_graph_sees_imports_lazy_and_relative():
    assert len(modules()) > 50 and "skylane.cli" in modules() and "skylane.bench.radio" in modules()
    edges = graph()
    assert "skylane.traffic" in edges["skylane.env.core"]  # top level, absolute
    assert "skylane.traffic.speeds" in edges["skylane.traffic.state"]  # relative
    assert "skylane.env.core" in edges["skylane.agents.training"]  # inside a function
    assert "skylane.bench" in edges["skylane.cli.bench"]
    # `if TYPE_CHECKING:` is no edge: meta_actions uses TrafficState in annotations only
    assert "skylane.traffic.state" not in edges["skylane.traffic.meta_actions"]


def test_every_skylane_import_names_a_module_that_exists():
    missing = [
        f"{m}:{line}: {target}" for m in modules() for target, line in imports(m) if target not in modules()
    ]
    assert not missing, "imports of skylane modules that do not exist:\n" + "\n".join(missing)


def test_model_packages_import_no_commands_benchmarks_or_experiments():
    bad = _violations(tuple(f"skylane.{m}" for m in MODEL), ABOVE_MODELS)
    assert not bad, "\n".join(bad)


def test_radio_traffic_association_import_no_env_agents_or_baselines():
    bad = _violations(("skylane.radio", "skylane.traffic", "skylane.association"), SIMULATOR)
    assert not bad, "\n".join(bad)


def test_env_imports_no_agents_or_baselines():
    bad = _violations(("skylane.env",), ("skylane.agents", "skylane.baselines"))
    assert not bad, "\n".join(bad)


def test_the_engine_imports_nothing_of_the_paper():
    # skylane.experiments is the general engine (grids, sweeps, stores, statistics); the paper's reproduction and the
    # study are built on it in skylane.paper, never the reverse, and neither imports the commands or the benchmarks
    assert {"skylane.paper.study", "skylane.paper.reproduce"} <= set(modules())
    bad = _violations(("skylane.experiments",), ("skylane.paper", "skylane.cli", "skylane.bench"))
    bad += _violations(("skylane.paper",), ("skylane.cli", "skylane.bench"))
    assert not bad, "\n".join(bad)
    assert "skylane.experiments.sweep" in graph()["skylane.paper.study"]


def test_validation_is_a_leaf():
    # config, radio and traffic all build on skylane.validation: it may import nothing of skylane's
    assert not imports("skylane.validation")
    assert "skylane.validation" in graph()["skylane.config"]
    assert {"skylane.radio.link", "skylane.traffic.params"} <= {
        m for m, e in graph().items() if "skylane.validation" in e
    }


def test_files_is_a_leaf():
    # every module that writes a file builds on skylane.files' atomic writes: it may import nothing of skylane's
    assert not imports("skylane.files")
    assert {"skylane.config", "skylane.experiments.store", "skylane.agents.checkpoint"} <= {
        m for m, e in graph().items() if "skylane.files" in e
    }


def test_no_import_cycle():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_find_cycle_reports_the_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None
