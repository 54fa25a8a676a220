"""The layers of ``onboard``, lowest first, as a test (docs/architecture.md, "Layers").

Every module of the package belongs to one layer and imports only from its own layer
and the layers below; on top of that:

* the planner (``onboard.planning``) imports nothing else of onboard, so it is tested
  against fakes and reused by any domain;
* ``onboard.recall`` never imports ``onboard.research`` (the research extra needs
  scikit-learn and matplotlib; the daemon loads only the PCA basis), and nothing but
  the top layer does;
* bench and the command line are the top layer: nothing below imports them.

A new module must be placed in :data:`LAYERS` (the test says so), which is where its
layer is decided.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import onboard

PACKAGE_DIR = Path(onboard.__file__).parent

# Layer of every top-level module or package of onboard, lowest first.
LAYERS: dict[str, int] = {
    # 0: the base that everything may use
    "__init__": 0,
    "errors": 0,
    "clock": 0,
    "geometry": 0,
    "paths": 0,
    "manifest": 0,
    "npz": 0,
    "console": 0,
    # 1: the robot, the physics, the objects; the wire and the recordings
    "epuck": 1,
    "physics": 1,
    "objects": 1,
    "hardware": 1,
    "messages": 1,
    "recording": 1,
    "transport": 1,
    # 2: the interaction protocol of §4.3 and its dataset
    "protocol": 2,
    "dataset": 2,
    # 3: the planner (imports nothing else of onboard: see below)
    "planning": 3,
    # 4: object recall (chapter 4)
    "recall": 4,
    # 5: the chapter-4 comparison, an offline extra
    "research": 5,
    # 6: clearing obstructions (§3.1)
    "obstruction": 6,
    # 7: acting on the robot
    "control": 7,
    "fusion": 7,
    "swarm": 7,
    # 8: the daemon
    "daemon": 8,
    # 9: the top layer
    "bench": 9,
    "cli": 9,
    "__main__": 9,
}
TOP = 9


def _module_of(path: Path) -> str:
    rel = path.relative_to(PACKAGE_DIR).with_suffix("")
    return ".".join(("onboard", *rel.parts)).removesuffix(".__init__")


def _part(module: str) -> str:
    """The top-level part of an onboard module name (``onboard.obstruction.x`` →
    ``obstruction``; the package itself → ``__init__``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _onboard_imports(path: Path) -> list[tuple[int, str]]:
    """Every onboard module a source imports (module level or inside a function),
    relative imports resolved."""
    module = _module_of(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.append((node.lineno, name))
    return [(line, m) for line, m in found if m == "onboard" or m.startswith("onboard.")]


SOURCES = sorted(PACKAGE_DIR.rglob("*.py"))
EDGES = [
    (path, line, _part(_module_of(path)), _part(target))
    for path in SOURCES
    for line, target in _onboard_imports(path)
]


def _where(path: Path, line: int) -> str:
    return f"{path.relative_to(PACKAGE_DIR.parent)}:{line}"


def test_every_module_has_a_layer():
    unplaced = sorted({_part(_module_of(p)) for p in SOURCES} - set(LAYERS))
    assert not unplaced, f"place these in LAYERS of tests/test_layers.py: {unplaced}"


def test_no_module_imports_a_higher_layer():
    up = [
        f"{_where(p, line)}: {src} (layer {LAYERS[src]}) imports {dst} (layer {LAYERS[dst]})"
        for p, line, src, dst in EDGES
        if src in LAYERS and dst in LAYERS and LAYERS[dst] > LAYERS[src]
    ]
    assert not up, "\n".join(up)


def test_the_planner_imports_nothing_else_of_onboard():
    out = [f"{_where(p, line)}: {dst}" for p, line, src, dst in EDGES if src == "planning"]
    assert all(": planning" in o for o in out), "\n".join(o for o in out if ": planning" not in o)


def test_recall_never_imports_research_and_only_the_top_layer_does():
    bad = [
        f"{_where(p, line)}: {src} imports research"
        for p, line, src, dst in EDGES
        if dst == "research" and src != "research" and LAYERS.get(src) != TOP
    ]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("top", ["bench", "cli"])
def test_nothing_below_the_top_layer_imports_bench_or_the_cli(top):
    bad = [
        f"{_where(p, line)}: {src} imports {top}"
        for p, line, src, dst in EDGES
        if dst == top and LAYERS.get(src) != TOP
    ]
    assert not bad, "\n".join(bad)


def test_the_layer_check_sees_upward_and_relative_imports(tmp_path, monkeypatch):
    """The scan itself: a planner module importing obstruction, relatively or not, is an
    upward edge (so the tests above can fail)."""
    fake = tmp_path / "onboard"
    (fake / "planning").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    probe = fake / "planning" / "probe.py"
    probe.write_text(
        "from ..obstruction import session\nimport onboard.cli\n"
        "def f():\n    from onboard.research import x\n"
    )
    monkeypatch.setattr(f"{__name__}.PACKAGE_DIR", fake)
    assert [m for _, m in _onboard_imports(probe)] == [
        "onboard.obstruction",
        "onboard.cli",
        "onboard.research",
    ]
    assert _part(_module_of(probe)) == "planning"
