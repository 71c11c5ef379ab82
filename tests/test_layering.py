"""The package's shape, read from the source with ``ast`` (nothing imported): its layering
(docs/design.md#layering: a module imports only from its own tier or a lower one, function-level
imports included) and functions short enough to read in one sitting."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxplore"

# Lowest first. A module's tier is that of the longest prefix of its dotted name listed here.
TIERS = [
    ["validation", "files"],
    ["config"],
    ["sim"],
    ["policy", "scorer"],
    ["training"],
    ["study"],
    ["bridge"],
    ["soft"],
    ["gym", "cli", "__main__"],
]
TIER_OF = {name: i for i, names in enumerate(TIERS) for name in names}


def tier(dotted: str) -> int:
    """The tier of module ``jaxplore.<dotted>``; KeyError for a module no tier lists."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in TIER_OF:
            return TIER_OF[".".join(parts[:n])]
    raise KeyError(f"jaxplore.{dotted} is in no tier: add it to TIERS")


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def jaxplore_imports(tree: ast.AST) -> list[tuple[int, str]]:
    """``(line, dotted name under jaxplore)`` of every import of a jaxplore module in ``tree``."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("jaxplore.")]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "jaxplore":  # from jaxplore import sim, config, ...
                found += [(node.lineno, f"jaxplore.{a.name}") for a in node.names]
            elif node.module.startswith("jaxplore."):
                found.append((node.lineno, node.module))
    return [(line, name.removeprefix("jaxplore.")) for line, name in found]


SOURCES = sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE)


def test_every_module_has_a_tier():
    assert len(SOURCES) > 40
    for path in SOURCES:
        tier(module_name(path))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: module_name(p))
def test_no_import_runs_up_a_tier(path):
    name = module_name(path)
    upward = [
        f"line {line}: jaxplore.{target} (tier {tier(target)} > {tier(name)})"
        for line, target in jaxplore_imports(ast.parse(path.read_text()))
        if tier(target) > tier(name)
    ]
    assert not upward, f"jaxplore.{name} imports from a higher tier: {upward}"


def test_the_checker_sees_an_upward_import():
    """A hand-made module of the simulator that imports a study is caught, a lazy import too."""
    src = "from jaxplore.sim import grid\ndef f():\n    from jaxplore.study import evaluation\n"
    targets = [t for _, t in jaxplore_imports(ast.parse(src))]
    assert sorted(targets) == ["sim", "study"]
    assert max(tier(t) for t in targets) > tier("sim.env")


MAX_FUNCTION_LINES = 80


def test_no_function_is_longer_than_a_screen():
    """Every function and method in jaxplore/ fits in 80 lines (docstring included), so each can be
    read in one sitting."""
    long = []
    for path in SOURCES + [PACKAGE / "__init__.py"]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, long
