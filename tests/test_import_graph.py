"""The package's layout rules (docs/design.md §7), read from the source with ``ast``: no import circle,
data flows one way between packages, no private name crosses a module, no module over 600 lines.

Imports inside functions count as edges too (a lazy import is still a dependency). The checks run
on ``jaxcl/`` and, to show they can fail, on small fake packages written to ``tmp_path``.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "jaxcl"
MAX_LINES = 600

#: package → jaxcl packages it must not import (``None`` = nothing of jaxcl at all).
FORBIDDEN = {
    "metrics": None,
    "envs": {"maddpg", "training", "curriculum"},
    "curriculum": {"envs", "maddpg", "training"},
    # The learner sees slotted arrays and their sizes as numbers, never an env module.
    "maddpg": {"training", "envs"},
    "ppo": {"training", "envs", "maddpg"},
    # Analysis reads finished runs: it neither trains, rolls out nor calls back into the commands.
    "analysis": {"envs", "maddpg", "evaluation", "compare", "cli", "reproduce"},
}

#: package → the only modules of ``jaxcl.training`` it may import (the rest is training loops).
TRAINING_ALLOWED = {"analysis": {"jaxcl.training.runlog"}}


def module_files(root: Path) -> dict[str, Path]:
    """``{dotted module name: file}`` of every ``.py`` under ``root`` (a package folder)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: set[str]) -> str | None:
    """The longest known module that ``name`` (a dotted import target) is or lies in."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(root: Path) -> tuple[dict[str, set[str]], list[tuple[str, str, str]]]:
    """The import edges between the modules under ``root``, and the private names imported.

    Returns:
        ``(edges, private)``: ``edges[m]`` = the package's modules ``m`` imports (anywhere in the
        file, functions included); ``private`` = ``(importer, module, name)`` for every
        ``from module import _name`` across two modules of the package.
    """
    files = module_files(root)
    modules = set(files)
    top = root.name
    edges: dict[str, set[str]] = {m: set() for m in modules}
    private = []
    for mod, path in files.items():
        is_pkg = path.name == "__init__.py"
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] == top:
                        target = _resolve(alias.name, modules)
                        if target and target != mod:
                            edges[mod].add(target)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = mod if is_pkg else mod.rpartition(".")[0]
                    for _ in range(node.level - 1):
                        pkg = pkg.rpartition(".")[0]
                    base = f"{pkg}.{base}" if base else pkg
                if base.split(".")[0] != top:
                    continue
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    target = sub if sub in modules else _resolve(base, modules)
                    if target is None or target == mod:
                        continue
                    edges[mod].add(target)
                    if alias.name.startswith("_") and sub not in modules:
                        private.append((mod, target, alias.name))
    return edges, private


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One import circle as ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}  # 1 = on the DFS stack, 2 = done
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(edges.get(m, ())):
            if state.get(n) == 1:
                return stack[stack.index(n) :] + [n]
            if n not in state:
                found = visit(n)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def _package(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def layer_violations(edges: dict[str, set[str]]) -> list[str]:
    """``"importer -> imported"`` for every edge that :data:`FORBIDDEN` rules out."""
    bad = []
    for mod, targets in sorted(edges.items()):
        pkg = _package(mod)
        if pkg not in FORBIDDEN:
            continue
        rule = FORBIDDEN[pkg]
        for t in sorted(targets):
            other = _package(t)
            if other == pkg:
                continue
            if rule is None or other in rule:
                bad.append(f"{mod} -> {t}")
    return bad


def training_violations(edges: dict[str, set[str]]) -> list[str]:
    """``"importer -> imported"`` for every edge into ``jaxcl.training`` that
    :data:`TRAINING_ALLOWED` does not list for the importer's package."""
    bad = []
    for mod, targets in sorted(edges.items()):
        allowed = TRAINING_ALLOWED.get(_package(mod))
        if allowed is None:
            continue
        bad += [f"{mod} -> {t}" for t in sorted(targets)
                if _package(t) == "training" and t not in allowed]  # fmt: skip
    return bad


def long_modules(root: Path, limit: int = MAX_LINES) -> dict[str, int]:
    """``{module: line count}`` of the modules over ``limit`` lines."""
    counts = {m: len(p.read_text().splitlines()) for m, p in module_files(root).items()}
    return {m: n for m, n in counts.items() if n > limit}


# ---------------------------------------------------------------------------------- jaxcl itself


@pytest.fixture(scope="module")
def graph():
    return import_graph(ROOT)


def test_the_graph_sees_the_package(graph):
    edges, _ = graph
    # Sanity: known edges are found, including a lazy import inside a function.
    assert "jaxcl.training.host" in edges["jaxcl.training.dispatch"]
    assert "jaxcl.training" in edges["jaxcl.compare"]
    assert "jaxcl.envs.jax_rollout" in edges["jaxcl.validation.runner"]  # inside score_tasks


def test_no_import_cycle(graph):
    edges, _ = graph
    assert find_cycle(edges) is None


def test_packages_import_downwards_only(graph):
    edges, _ = graph
    assert layer_violations(edges) == []


def test_analysis_reads_runs_and_imports_no_training_loop(graph):
    edges, _ = graph
    analysis = {m for m in edges if _package(m) == "analysis"}
    assert {"jaxcl.analysis.summaries", "jaxcl.analysis.outcomes"} <= analysis
    assert "jaxcl.training.runlog" in edges["jaxcl.analysis.summaries"]  # the log reader only
    assert training_violations(edges) == []


def test_no_private_name_crosses_a_module(graph):
    _, private = graph
    assert private == []


def test_no_module_over_600_lines():
    assert long_modules(ROOT) == {}


# ------------------------------------------------------------------ the checks can fail at all


def _fake_package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "jaxcl"
    for rel, text in {"__init__.py": "", **files}.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_a_cycle_through_a_lazy_import_is_found(tmp_path):
    root = _fake_package(
        tmp_path,
        {
            "training/__init__.py": "",
            "training/a.py": "from jaxcl.training.b import f\n",
            "training/b.py": "def f():\n    from jaxcl.training import a\n",
        },
    )
    edges, _ = import_graph(root)
    assert find_cycle(edges) == ["jaxcl.training.a", "jaxcl.training.b", "jaxcl.training.a"]


def test_an_upward_import_and_a_private_name_are_found(tmp_path):
    root = _fake_package(
        tmp_path,
        {
            "envs/__init__.py": "",
            "envs/x.py": "from jaxcl.maddpg.slots import _helper\n",
            "maddpg/__init__.py": "",
            "maddpg/slots.py": "import jaxcl.training\n",
            "metrics/__init__.py": "from . import kernels\nfrom ..tasks import T\n",
            "metrics/kernels.py": "",
            "tasks.py": "T = 1\n",
            "training/__init__.py": "",
        },
    )
    edges, private = import_graph(root)
    assert layer_violations(edges) == [
        "jaxcl.envs.x -> jaxcl.maddpg.slots",
        "jaxcl.maddpg.slots -> jaxcl.training",
        "jaxcl.metrics -> jaxcl.tasks",
    ]
    assert private == [("jaxcl.envs.x", "jaxcl.maddpg.slots", "_helper")]
    assert "jaxcl.metrics.kernels" in edges["jaxcl.metrics"]  # relative imports resolve


def test_the_learner_importing_an_env_module_is_found(tmp_path):
    root = _fake_package(
        tmp_path,
        {
            "envs/__init__.py": "",
            "envs/slots.py": "OBS_DIM = 31\n",
            "maddpg/__init__.py": "",
            "maddpg/config.py": "def f():\n    from jaxcl.envs.slots import OBS_DIM\n",
        },
    )
    edges, _ = import_graph(root)
    assert layer_violations(edges) == ["jaxcl.maddpg.config -> jaxcl.envs.slots"]


def test_an_analysis_import_of_a_training_loop_or_the_commands_is_found(tmp_path):
    root = _fake_package(
        tmp_path,
        {
            "analysis/__init__.py": "",
            "analysis/a.py": "from jaxcl.training.runlog import read_jsonl\n",
            "analysis/b.py": "def f():\n    from jaxcl.training.host import Trainer\n",
            "analysis/c.py": "import jaxcl.compare\nfrom jaxcl.envs import spread\n",
            "compare.py": "",
            "envs/__init__.py": "",
            "envs/spread.py": "",
            "training/__init__.py": "",
            "training/host.py": "",
            "training/runlog.py": "",
        },
    )
    edges, _ = import_graph(root)
    assert training_violations(edges) == ["jaxcl.analysis.b -> jaxcl.training.host"]
    assert layer_violations(edges) == [
        "jaxcl.analysis.c -> jaxcl.compare",
        "jaxcl.analysis.c -> jaxcl.envs.spread",
    ]


def test_a_long_module_is_found(tmp_path):
    root = _fake_package(tmp_path, {"big.py": "x = 1\n" * (MAX_LINES + 1)})
    assert long_modules(root) == {"jaxcl.big": MAX_LINES + 1}
