"""The daemon's resident memory: what it imports, and what a plan leaves behind.

Each check runs in a fresh interpreter, since what a process has imported, and what its
C allocator holds, depends on everything it did before: the daemon's imports leave
scipy.stats and scipy.optimize out (onboard.fusion.tracker, onboard.obstruction.scene),
with filterpy and the scene matcher working as before; and a closed imagination gives
its PyBullet world's memory back (onboard.obstruction.imagination).
"""

from __future__ import annotations

import json
import sys
import textwrap
from typing import Any

# What `onboard run` imports before READY (onboard.daemon.run.Daemon.start).
_DAEMON_IMPORTS = "import onboard.cli, onboard.daemon.run, onboard.transport.zenoh\n"


def _run(run_process: Any, code: str, timeout_s: float = 60.0) -> dict[str, Any]:
    """Run ``code`` in a fresh interpreter; the JSON document its last line prints."""
    r = run_process([sys.executable, "-c", textwrap.dedent(code)], timeout_s=timeout_s)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_tracker_imports_filterpy_without_scipy_stats(run_process: Any) -> None:
    doc = _run(
        run_process,
        """
        import json, sys
        import onboard.fusion.tracker
        from onboard.fusion import ObjectTracker
        from onboard.messages.types import MappedObject, ObjectMap
        out = {"stats_after_import": "scipy.stats" in sys.modules,
               "filterpy_stats_after_import": "filterpy.stats" in sys.modules}
        cov = tuple(float(v) for v in [1e-4 if i % 7 == 0 else 0.0 for i in range(36)])
        tracker = ObjectTracker()
        for k in range(5):
            m = MappedObject("a", "box", (0.1 + 0.001 * k, 0.2, 0.025), (0, 0, 0, 1), cov)
            tracker.observe(ObjectMap((m,)), 0.2 * k)
        e = tracker.estimates(1.0)[0]
        out["fused_x"] = e.position_m[0]
        out["stats_after_fusing"] = "scipy.stats" in sys.modules
        import filterpy
        out["norm_pdf"] = float(filterpy.stats.norm(0.0, 1.0).pdf(0.0))
        kf = onboard.fusion.tracker.KalmanFilter(dim_x=2, dim_z=2)
        kf.update([1.0, 1.0])
        out["log_likelihood"] = float(kf.log_likelihood)
        import filterpy.stats
        import scipy.stats
        out["stats_file"] = scipy.stats.__file__
        out["filterpy_stats_file"] = filterpy.stats.__file__
        out["same_norm"] = filterpy.stats.norm is scipy.stats.norm
        print(json.dumps(out))
        """,
    )
    assert not doc["stats_after_import"]
    assert not doc["filterpy_stats_after_import"]
    assert abs(doc["fused_x"] - 0.102) < 1e-3  # the mean of the five observations
    assert not doc["stats_after_fusing"]
    assert abs(doc["norm_pdf"] - 0.3989422804014327) < 1e-12  # filterpy.stats on first use
    # N(0, I + I) at y = (1, 1): -log(2π·2) - 1/2
    assert abs(doc["log_likelihood"] - (-2.8378770664093453)) < 1e-9
    assert doc["stats_file"].endswith("scipy/stats/__init__.py")  # the real modules later
    assert doc["filterpy_stats_file"].endswith("filterpy/stats/__init__.py")
    assert doc["same_norm"]


def test_an_earlier_import_of_scipy_stats_leaves_filterpy_as_usual(run_process: Any) -> None:
    doc = _run(
        run_process,
        """
        import json, sys
        import scipy.stats
        import onboard.fusion.tracker
        import filterpy.stats
        print(json.dumps({"norm": filterpy.stats.norm is scipy.stats.norm,
                          "file": filterpy.stats.__file__}))
        """,
    )
    assert doc["norm"]
    assert doc["file"].endswith("filterpy/stats/__init__.py")


def test_the_scene_matcher_assigns_as_scipy_without_importing_scipy_optimize(
    run_process: Any,
) -> None:
    doc = _run(
        run_process,
        """
        import json, sys
        import numpy as np
        from onboard.obstruction import scene
        out = {"optimize_after_import": "scipy.optimize" in sys.modules}
        rng = np.random.default_rng(3)
        costs = [rng.random(shape) for shape in ((4, 4), (5, 2), (2, 6), (1, 1))]
        costs.append(np.array([[1.0, 1.0], [1.0, 1.0]]))  # ties
        mine = [[a.tolist() for a in scene.linear_sum_assignment(c, maximize=m)]
                for c in costs for m in (False, True)]
        out["optimize_after_use"] = "scipy.optimize" in sys.modules
        from scipy.optimize import linear_sum_assignment
        out["same"] = mine == [[a.tolist() for a in linear_sum_assignment(c, maximize=m)]
                               for c in costs for m in (False, True)]
        print(json.dumps(out))
        """,
    )
    assert doc == {"optimize_after_import": False, "optimize_after_use": False, "same": True}


def test_a_daemon_plan_with_recall_imports_neither_scipy_stats_nor_optimize(
    run_process: Any,
) -> None:
    doc = _run(
        run_process,
        _DAEMON_IMPORTS
        + """
import json, sys
from onboard.obstruction import scene as scene_module
from onboard.obstruction.experience import ExperienceMemory
from onboard.obstruction.plan import load_scene
from onboard.obstruction.session import PlanningSession, PlanRequest
from onboard.paths import models_dir
from onboard.recall.model import load_model

out = {"at_start": sorted(m for m in ("scipy.stats", "scipy.optimize") if m in sys.modules)}
assigned = []
lsa = scene_module.linear_sum_assignment
scene_module.linear_sum_assignment = lambda *a, **k: assigned.append(1) or lsa(*a, **k)
model = load_model(models_dir())
memory = ExperienceMemory.load(models_dir() / "experience.json", dimensions=model.n_components)
result = PlanningSession(model).plan(
    PlanRequest(scene=load_scene("one-box"), algo="ebtts", budget_s=None, iterations=2,
                memory=memory)
)
out["recalled_from"] = result.recall.memory_id
out["assignments"] = len(assigned)
out["after_plan"] = sorted(m for m in ("scipy.stats", "scipy.optimize") if m in sys.modules)
print(json.dumps(out))
""",
        timeout_s=120.0,
    )
    assert doc["at_start"] == []
    assert doc["recalled_from"] is not None
    assert doc["assignments"] > 0  # the plan matched scenes
    assert doc["after_plan"] == []


def test_a_plan_gives_the_memory_of_its_physics_worlds_back(run_process: Any) -> None:
    # Its probing worlds and its imagination free about 38 MB each when they close; on
    # this scene glibc kept 39 MB of it in its heap (measured) until asked to trim.
    doc = _run(
        run_process,
        """
        import json
        from onboard.obstruction.experience import ExperienceMemory
        from onboard.obstruction.plan import load_scene
        from onboard.obstruction.session import PlanningSession, PlanRequest
        from onboard.paths import models_dir
        from onboard.recall.model import load_model

        def anon_mb():  # not the code pages the physics leaves mapped
            for line in open("/proc/self/status"):
                if line.startswith("RssAnon:"):
                    return int(line.split()[1]) * 1024 / 1e6

        model = load_model(models_dir())
        memory = ExperienceMemory.load(
            models_dir() / "experience.json", dimensions=model.n_components
        )
        request = PlanRequest(scene=load_scene("three-objects"), algo="ebtts", budget_s=None,
                              iterations=2, memory=memory)
        before = anon_mb()
        result = PlanningSession(model).plan(request)
        print(json.dumps({"before": before, "after": anon_mb(), "pushes": result.imagined_pushes}))
        """,
    )
    assert doc["pushes"] > 0
    assert doc["after"] < doc["before"] + 10.0, doc
