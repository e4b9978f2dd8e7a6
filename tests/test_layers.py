"""The layer contract of docs/architecture.md, checked on every import of the package.

The rank table is read from docs/architecture.md (between the ``layers`` markers), so the
document and the code cannot drift apart: a module imports only lower ranks or its own
package, rank-1 components do not import one another, and the base has no import cycle.
Every import counts: module level, inside functions and under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "assistdlo"
DOC = ROOT / "docs" / "architecture.md"
SECTION = "<package>.params"  # the table's name for every package's section module


def layer_table() -> dict[str, int]:
    """``{unit: rank}`` from the table in docs/architecture.md."""
    text = DOC.read_text(encoding="utf-8")
    block = re.search(r"<!-- layers:.*?-->(.*?)<!-- /layers -->", text, re.S)
    assert block, "docs/architecture.md lost its layers table markers"
    ranks: dict[str, int] = {}
    for line in block.group(1).splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].isdigit():
            for name in re.findall(r"`([^`]+)`", cells[2]):
                ranks[name] = int(cells[0])
    return ranks


def unit_of(module: str) -> str:
    """The table entry a dotted module belongs to: ``assistdlo.assist.qp`` -> ``assist``."""
    parts = module.split(".")[1:]
    if not parts or parts == ["__init__"]:
        return "__root__"
    # commands.params is the `assistdlo params` subcommand (an entry point), not a section module
    if len(parts) >= 2 and parts[1] == "params" and parts[0] != "commands":
        return SECTION
    return parts[0]


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(name: str) -> bool:
    return (PKG / f"{name}.py").exists() or (PKG / name / "__init__.py").exists()


def imports_of(path: Path, name: str | None = None) -> list[tuple[str, int]]:
    """``(imported assistdlo module, line)`` for every import in the file, at any depth."""
    name = name or module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == "assistdlo"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "assistdlo":
                continue
            if target == "assistdlo":  # from assistdlo import loop (a module), __version__ (the root)
                out += [(f"assistdlo.{a.name}" if _is_module(a.name) else "assistdlo", node.lineno)
                        for a in node.names]
            else:
                out.append((target, node.lineno))
    return out


SOURCES = sorted(p for p in PKG.rglob("*.py"))


def test_table_names_every_top_level_module() -> None:
    ranks = layer_table()
    units = {unit_of(module_name(p)) for p in SOURCES} - {"__root__"}
    missing = sorted(units - set(ranks))
    assert not missing, f"top-level modules without a row in docs/architecture.md: {missing}"
    stale = sorted(set(ranks) - units - {SECTION})
    assert not stale, f"docs/architecture.md names modules that do not exist: {stale}"


def violations(sources: list[tuple[str, Path]] | None = None) -> list[str]:
    """Every import that breaks the contract, as ``file:line imports X: why``."""
    ranks = layer_table()
    ranks["__root__"] = 0
    bad = []
    for name, path in sources or [(module_name(p), p) for p in SOURCES]:
        src = unit_of(name)
        for target, line in imports_of(path, name):
            dst = unit_of(target)
            if dst == src and src != SECTION:
                continue
            where = f"{path.name if not path.is_relative_to(ROOT) else path.relative_to(ROOT)}:{line} imports {target}"
            if dst not in ranks:
                bad.append(f"{where}: {dst!r} has no rank")
            elif ranks[dst] > ranks[src]:
                bad.append(f"{where}: rank {ranks[src]} ({src}) -> rank {ranks[dst]} ({dst})")
            elif ranks[dst] == ranks[src] and ranks[src] != 0:
                bad.append(f"{where}: rank-{ranks[src]} modules {src} and {dst} must be independent")
    return bad


def test_every_import_points_down() -> None:
    bad = violations()
    assert not bad, "layer violations (docs/architecture.md):\n" + "\n".join(bad)


def test_section_modules_import_base_only() -> None:
    ranks = layer_table()
    for path in PKG.glob("*/params.py"):
        if unit_of(module_name(path)) != SECTION:
            continue
        for target, line in imports_of(path):
            assert unit_of(target) in {"paramspec", "errors"}, (
                f"{path.relative_to(ROOT)}:{line} imports {target}: a section module imports only "
                "paramspec and errors, so assistdlo.params can gather it without a cycle")
    assert ranks[SECTION] == 0


def test_io_imports_base_only() -> None:
    """io is format adapters: messages, not controllers (docs/architecture.md)."""
    ranks = layer_table()
    bad = [f"{path.relative_to(ROOT)}:{line} imports {target}"
           for path in sorted((PKG / "io").rglob("*.py"))
           for target, line in imports_of(path)
           if unit_of(target) not in ("io", "__root__") and ranks.get(unit_of(target)) != 0]
    assert not bad, "io must import base only:\n" + "\n".join(bad)


def test_base_has_no_import_cycle() -> None:
    ranks = layer_table()
    graph = nx.DiGraph()
    for path in SOURCES:
        name = module_name(path)
        if ranks.get(unit_of(name)) != 0:
            continue
        graph.add_node(name)
        for target, _ in imports_of(path):
            if ranks.get(unit_of(target)) == 0 and target != name:
                graph.add_edge(name, target)
    cycles = list(nx.simple_cycles(graph))
    assert not cycles, f"import cycles in the base layer: {cycles}"


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from assistdlo.online.runner import Runner\n", "rank 1 (assist) -> rank 5 (online)"),
        ("def f():\n    from assistdlo.perception import fusion\n", "must be independent"),
        ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from assistdlo import loop\n",
         "rank 1 (assist) -> rank 2 (loop)"),
    ],
)
def test_the_checker_catches_an_upward_import(tmp_path: Path, source: str, expected: str) -> None:
    """A violation planted in a module of ``assist`` is reported (the check can fail)."""
    planted = tmp_path / "planted.py"
    planted.write_text(source, encoding="utf-8")
    found = violations([("assistdlo.assist.planted", planted)])
    assert any(expected in v for v in found), found


# The top-level wiring that may take the whole aggregate (docs/architecture.md, "Each component
# takes its own numbers"): entry points, the loop, and the set-up of replay, online and study
# sessions (the online runner drives the loop and applies live changes to the aggregate; the sample
# recorder is the `sim record` session; a study design builds the Params of its trials).
# Everywhere else only `from_params` class methods, the wiring helpers beside each component,
# take it.
WIRING = {
    "assistdlo/params.py", "assistdlo/cli.py", "assistdlo/loop.py",
    "assistdlo/replay/run.py", "assistdlo/replay/batch.py",
    "assistdlo/online/session.py", "assistdlo/online/runner.py", "assistdlo/sim/recorder.py",
    "assistdlo/study/trial.py", "assistdlo/study/simulate.py", "assistdlo/study/design.py",
    "assistdlo/analysis/cli.py",
}


def _names_params(node: ast.AST | None) -> bool:
    """Whether an annotation mentions the aggregate ``Params`` (not ``PerceptionParams`` etc.)."""
    if node is None:
        return False
    if isinstance(node, ast.Constant) and isinstance(node.value, str):  # a quoted annotation
        return bool(re.search(r"(?<![\w.])(?:params\.)?Params\b", node.value))
    return any((isinstance(n, ast.Name) and n.id == "Params") or (isinstance(n, ast.Attribute) and n.attr == "Params")
               for n in ast.walk(node))


def whole_params_annotations(path: Path) -> list[int]:
    """Lines of ``path`` whose argument, return or variable annotation is the whole ``Params``."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if node.name == "from_params":
                continue
            args = [*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs,
                    *(a for a in (node.args.vararg, node.args.kwarg) if a)]
            lines += [a.lineno for a in args if _names_params(a.annotation)]
            if _names_params(node.returns):
                lines.append(node.lineno)
        elif isinstance(node, ast.AnnAssign) and _names_params(node.annotation):
            lines.append(node.lineno)
    return sorted(lines)


def test_only_the_wiring_takes_the_whole_params() -> None:
    bad = []
    for path in SOURCES:
        rel = path.relative_to(ROOT).as_posix()
        if rel in WIRING or rel.startswith("assistdlo/commands/"):
            continue
        bad += [f"{rel}:{line}" for line in whole_params_annotations(path)]
    assert not bad, ("components take their section or scalars, not the whole Params "
                     f"({len(bad)} annotations):\n" + "\n".join(bad))


def test_the_annotation_check_sees_params(tmp_path: Path) -> None:
    planted = tmp_path / "planted.py"
    planted.write_text("def f(p: 'Params', q: PerceptionParams) -> params.Params:\n    x: Params\n"
                       "def from_params(cls, params: Params):\n    pass\n")
    assert whole_params_annotations(planted) == [1, 1, 2]
