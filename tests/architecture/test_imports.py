"""The house's import rule (``docs/design.md`` §9), checked by walking every import of both
packages: each wing imports only the wings beneath it, no two modules import each other
(directly or round a circle, type-only imports included), and the light entry points (the wire,
the network and certificate tools, the ``rfloc`` command's help) load no numba and no kernels.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("rfloc_agent", "radio_emulator")

WIRE, NET, ESTIMATOR, AGENT = (
    "rfloc_agent.wire",
    "rfloc_agent.net",
    "rfloc_agent.estimator",
    "rfloc_agent",
)
WORLD, EVALUATION, SWEEP, EMULATOR, TOOLS, COMMAND = (
    "radio_emulator.world",
    "radio_emulator.evaluation",
    "radio_emulator.sweep",
    "radio_emulator.emulator",
    "radio_emulator.tools",
    "radio_emulator",
)
ARGTYPES = "rfloc_agent.argtypes"
MAY_IMPORT: dict[str, set[str]] = {
    WIRE: set(),
    ARGTYPES: set(),
    NET: {WIRE, ARGTYPES},
    ESTIMATOR: {WIRE},
    AGENT: {WIRE, NET, ESTIMATOR, ARGTYPES},
    WORLD: {WIRE, ESTIMATOR},
    EVALUATION: {WIRE, ESTIMATOR, AGENT, WORLD, ARGTYPES},
    SWEEP: {WIRE, ESTIMATOR, AGENT, WORLD, EVALUATION, ARGTYPES},
    EMULATOR: {WIRE, NET, ESTIMATOR, WORLD, EVALUATION, ARGTYPES},
    TOOLS: {WIRE, NET, ESTIMATOR, AGENT, WORLD, EVALUATION, EMULATOR, ARGTYPES},
    COMMAND: {TOOLS, SWEEP},
}
"""The rule: which wings each wing's modules may import, besides their own wing's."""


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


MODULES = _modules()


def wing_of(module: str) -> str:
    """The wing a module belongs to: the longest wing name that is it or a package above it."""
    return max((w for w in MAY_IMPORT if module == w or module.startswith(w + ".")), key=len)


def imports_of(module: str) -> set[str]:
    """The rfloc modules ``module`` imports anywhere in its file (module level, functions and
    ``if TYPE_CHECKING:`` blocks alike), as module names."""
    path = MODULES[module]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        found.update(name for name in names if name in MODULES and name != module)
    return found


GRAPH = {module: imports_of(module) for module in MODULES}


def test_every_module_belongs_to_a_wing_and_the_walk_sees_the_imports():
    assert len(MODULES) >= 50
    assert {wing_of(m) for m in MODULES} == set(MAY_IMPORT)
    # the walk finds what is there: the core imports the profiles, the emulator the medium
    assert "rfloc_agent.estimator.profiles" in GRAPH["rfloc_agent.estimator.core"]
    assert "radio_emulator.world.medium" in GRAPH["radio_emulator.emulator.runtime"]


@pytest.mark.parametrize("wing", sorted(MAY_IMPORT))
def test_each_wing_imports_only_the_wings_beneath_it(wing):
    allowed = MAY_IMPORT[wing] | {wing}
    wrong = sorted(
        f"{module} imports {target}"
        for module, targets in GRAPH.items()
        if wing_of(module) == wing
        for target in targets
        if wing_of(target) not in allowed
    )
    assert not wrong, "\n".join(wrong)


def test_the_rule_itself_has_no_circle():
    def below(wing: str, seen: tuple[str, ...] = ()) -> None:
        assert wing not in seen, " -> ".join((*seen, wing))
        for lower in MAY_IMPORT[wing]:
            below(lower, (*seen, wing))

    for wing in MAY_IMPORT:
        below(wing)


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_modules_import_each_other():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _circles(GRAPH) == []


LIGHT = (
    "rfloc_agent",
    "rfloc_agent.wire.messages",
    "rfloc_agent.wire.protocol",
    "rfloc_agent.wire.tdma",
    "rfloc_agent.net.transport",
    "rfloc_agent.net.security",
    "rfloc_agent.net.certs_cli",
)
"""Modules that a process may import without paying for the estimator's numerical kernels."""


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys\n{statement}\nprint(' '.join(sorted(sys.modules)))"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr
    return set(done.stdout.split())


def test_the_wire_and_the_certificate_tools_load_no_numba_and_no_kernels():
    loaded = _loaded_after("import " + ", ".join(LIGHT))
    assert set(LIGHT) <= loaded
    heavy = sorted(m for m in loaded if m.split(".")[0] in ("numba", "llvmlite"))
    kernels = sorted(m for m in loaded if m.startswith(ESTIMATOR))
    assert not heavy and not kernels, (heavy[:5], kernels)
    # and the check can fail: the estimator's core does load its kernels
    assert "rfloc_agent.estimator.jit" in _loaded_after("import rfloc_agent.estimator.core")


def _is_main_guard(node: ast.stmt) -> bool:
    return (
        isinstance(node, ast.If)
        and isinstance(node.test, ast.Compare)
        and isinstance(node.test.left, ast.Name)
        and node.test.left.id == "__name__"
    )


def test_a_main_guard_is_the_last_statement_of_its_module():
    """``python -m module`` runs the guard where it stands: a function defined after it does
    not exist yet (``python -m radio_emulator.tools.launch --view`` raised ``NameError``)."""
    guarded = []
    for module, path in MODULES.items():
        body = ast.parse(path.read_text(encoding="utf-8")).body
        guards = [k for k, node in enumerate(body) if _is_main_guard(node)]
        if guards:
            guarded.append(module)
            assert guards == [len(body) - 1], f"{module}: statements after the __main__ guard"
    assert "radio_emulator.tools.launch" in guarded and "rfloc_agent.cli" in guarded
