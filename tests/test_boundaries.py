"""``onboard`` never imports ``sim_hw`` (docs/architecture.md, "What runs where"): on a
real robot sim_hw is not installed."""

from __future__ import annotations

import ast
import json
import textwrap
from pathlib import Path

import onboard

PACKAGE_DIR = Path(onboard.__file__).parent
SOURCES = sorted(PACKAGE_DIR.rglob("*.py"))


def _imports_of(path: Path) -> list[tuple[int, str]]:
    """Every module an onboard source file imports, statically or by a literal name."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Call):
            name = getattr(node.func, "attr", getattr(node.func, "id", ""))
            if name in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    found.append((node.lineno, arg.value))
    return found


def test_the_scan_finds_the_onboard_sources():
    names = {p.relative_to(PACKAGE_DIR).as_posix() for p in SOURCES}
    assert {"__init__.py", "epuck.py", "protocol.py", "dataset.py"} <= names


def test_scan_detects_every_import_form(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import sim_hw\nimport os, sim_hw.hardware as h\nfrom sim_hw.selftest import x\n"
        "import importlib\nimportlib.import_module('sim_hw.cli')\n__import__('sim_hw')\n"
    )
    hits = [m for _, m in _imports_of(probe) if m.split(".")[0] == "sim_hw"]
    assert hits == ["sim_hw", "sim_hw.hardware", "sim_hw.selftest", "sim_hw.cli", "sim_hw"]


def test_no_onboard_source_imports_sim_hw():
    offenders = [
        f"{path.relative_to(PACKAGE_DIR.parent)}:{line}: {module}"
        for path in SOURCES
        for line, module in _imports_of(path)
        if module.split(".")[0] == "sim_hw"
    ]
    assert not offenders, "\n".join(offenders)


_IMPORT_ALL_WITHOUT_SIM_HW = textwrap.dedent(
    """
    import importlib, importlib.abc, json, pkgutil, sys

    class NoSimHw(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "sim_hw" or name.startswith("sim_hw."):
                raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
            return None

    sys.meta_path.insert(0, NoSimHw())
    import onboard
    failed, imported = {}, []
    for info in pkgutil.walk_packages(onboard.__path__, "onboard."):
        if info.name.endswith(".__main__"):
            continue  # importing it runs the command line; run below instead
        try:
            importlib.import_module(info.name)
            imported.append(info.name)
        except BaseException as exc:
            failed[info.name] = f"{type(exc).__name__}: {exc}"
    import runpy
    sys.argv = ["onboard", "--help"]
    try:
        runpy.run_module("onboard", run_name="__main__")
        failed["onboard.__main__"] = "did not exit"
    except SystemExit as exc:
        if exc.code != 0:
            failed["onboard.__main__"] = f"onboard --help exited {exc.code}"
    blocked_ok = False
    try:
        import sim_hw  # noqa: F401
    except ModuleNotFoundError:
        blocked_ok = True
    leaked = sorted(m for m in sys.modules if m.split(".")[0] == "sim_hw")
    sys.stdout = sys.__stdout__
    print("RESULT " + json.dumps({"imported": imported, "failed": failed, "leaked": leaked,
                      "blocked_ok": blocked_ok}))
    """
)


def test_every_onboard_module_imports_with_sim_hw_unimportable(python_argv, run_process):
    # A fresh process: this one has imported sim_hw already.
    argv = [*python_argv, "-c", _IMPORT_ALL_WITHOUT_SIM_HW]
    proc = run_process(argv, timeout_s=120, cwd=PACKAGE_DIR.parent)
    assert proc.returncode == 0, proc.stderr
    (line,) = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    result = json.loads(line.removeprefix("RESULT "))
    assert result["blocked_ok"], "the blocker did not block sim_hw"
    assert not result["failed"], result["failed"]
    assert not result["leaked"]
    # Every source file was reached (the walk does not silently skip a folder).
    expected = {
        "onboard." + p.relative_to(PACKAGE_DIR).with_suffix("").as_posix().replace("/", ".")
        for p in SOURCES
        if p.name not in ("__init__.py", "__main__.py")
    }
    assert expected <= set(result["imported"])


def test_no_recall_source_imports_research():
    # onboard.recall is what the daemon runs (numpy only); onboard.research is the offline
    # comparison with scikit-learn and matplotlib, and imports recall, never the reverse.
    recall = [p for p in SOURCES if p.relative_to(PACKAGE_DIR).parts[0] == "recall"]
    assert {"fit.py", "metric.py", "model.py"} <= {p.name for p in recall}
    offenders = [
        f"{path.relative_to(PACKAGE_DIR.parent)}:{line}: {module}"
        for path in recall
        for line, module in _imports_of(path)
        if module == "onboard.research" or module.startswith("onboard.research.")
    ]
    assert not offenders, "\n".join(offenders)
