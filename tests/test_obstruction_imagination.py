"""The imagination, the obstruction domain, onboard plan and sim-hw's plan execution."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from onboard.errors import ConfigError
from onboard.geometry import Pose2D
from onboard.objects import box_spec
from onboard.obstruction.actions import PushAction
from onboard.obstruction.arena import Arena
from onboard.obstruction.domain import ObstructionDomain
from onboard.obstruction.imagination import Imagination
from onboard.obstruction.plan import load_scene, plan_actions
from onboard.obstruction.session import PlanningSession, PlanRequest
from onboard.obstruction.world import ObstructionScene, resting_pose
from sim_hw.execute import execute_plan

ARENA = Arena.corridor(1.2, 0.3, arena_width_m=0.5)
BOX = box_spec("test-box", (0.04, 0.1, 0.025))  # 8 × 20 × 5 cm, 0.16 kg
SMALL = box_spec("test-small", (0.03, 0.05, 0.025))


@pytest.fixture(scope="module")
def scene() -> ObstructionScene:
    return ObstructionScene(
        "test-two",
        ARENA,
        (resting_pose(BOX, 0.0, 0.04), resting_pose(SMALL, 0.075, -0.09)),  # 5 mm apart
        (Pose2D(-0.45, 0.0, 0.0),),
    )


def test_a_push_is_deterministic_and_independent_of_earlier_pushes(scene):
    a, b = PushAction(0, 0, 0.3, 2.0), PushAction(1, 0, 0.0, 2.0)
    with Imagination(scene) as im:
        s0 = im.initial_state()
        first = im.push(s0, a).state
        im.push(s0, b)
        im.push(first, b)
        again = im.push(s0, a).state
    assert first == again
    with Imagination(scene) as fresh:
        assert fresh.push(fresh.initial_state(), a).state == first


def test_a_push_moves_its_object_along_the_push_direction(scene):
    with Imagination(scene) as im:
        s0 = im.initial_state()
        out = im.push(s0, PushAction(0, 0, 0.0, 2.0))
    assert out.reached
    dx = out.state.positions_m[0][0] - s0.positions_m[0][0]
    assert dx > 0.05
    assert out.push_m > 0.05 and out.drive_m > 0.3


def test_a_push_whose_approach_pose_cannot_be_reached_changes_nothing(scene):
    with Imagination(scene) as im:
        s0 = im.initial_state()
        out = im.push(s0, PushAction(0, 2, 0.0, 2.0))  # from the far side: blocked
    assert not out.reached
    assert out.state == s0


def test_domain_keys_quantise_poses_and_unreachable_pushes_are_noops(scene):
    with Imagination(scene) as im:
        d = ObstructionDomain(im)
        s0 = d.initial_state()
        assert d.key(s0) == d.key(im.initial_state())
        t = d.apply(s0, PushAction(0, 2, 0.0, 2.0))
        assert d.key(t.state) == d.key(s0) and t.cost == 0.0
        assert len(d.actions(s0)) == 2 * 4 * 3
        assert d.utility(s0) < 1.0 and not d.is_goal(s0)


def test_a_seeded_plan_with_an_iteration_budget_is_reproducible(scene):
    request = PlanRequest(scene=scene, algo="tts", budget_s=None, iterations=12, seed=3)
    a = PlanningSession().plan(request)
    b = PlanningSession().plan(request)
    assert a.actions == b.actions and a.predicted_state == b.predicted_state
    assert a.stats.iterations == b.stats.iterations == 12
    assert a.stats.nodes == b.stats.nodes
    assert a.to_dict()["actions"] == b.to_dict()["actions"]


def test_a_time_budget_is_measured_on_the_sessions_clock(scene):
    """A clock that never moves never ends a time budget: only the iterations do."""
    from onboard.clock import ManualClock

    request = PlanRequest(scene=scene, algo="tts", budget_s=1e-9, iterations=5, seed=0)
    result = PlanningSession(clock=ManualClock()).plan(request)
    assert result.stats.iterations == 5 and result.wall_s == 0.0


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"budget_s": None, "iterations": None}, "budget_s"),
        ({"budget_s": float("nan")}, "budget_s"),
        ({"iterations": 0}, "iterations"),
        ({"budget_m": -1.0}, "budget_m"),
        ({"min_recall_q": 1.5}, "min_recall_q"),
        ({"algo": "astar"}, "algo"),
        ({"algo": "ebtts"}, "memory"),
        ({"remember_mode": "all"}, "remember_mode"),
    ],
)
def test_a_bad_plan_request_names_its_field(scene, change, field):
    from onboard.obstruction.session import PlanRequestError

    with pytest.raises(PlanRequestError) as err:
        PlanningSession().plan(PlanRequest(scene=scene, **{"iterations": 1, **change}))
    assert err.value.field == field


def test_remembering_without_a_recall_model_is_refused(scene):
    from onboard.obstruction.session import PlanRequestError

    session = PlanningSession()
    with pytest.raises(PlanRequestError, match="recall model"):
        session.empty_memory()


def test_plan_cli_prints_the_plan_and_draws_it(cli, scene, tmp_path):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene.to_dict()))
    png = tmp_path / "plan.png"
    r = cli(
        "onboard", "plan", "--scenario", str(path), "--algo", "tts",
        "--iterations", "20", "--budget-s", "60", "--json", "--png", str(png),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["scenario"] == "test-two" and doc["initial_utility"] < 1.0
    assert doc["predicted_utility"] >= doc["initial_utility"]
    for act in doc["actions"]:
        assert {"object_id", "direction", "offset", "duration_s"} <= set(act)
    assert png.stat().st_size > 5000


def test_unknown_scenario_names_the_file_and_the_known_ones(tmp_path):
    (tmp_path / "one-box.json").write_text("{}")  # only its name is listed
    with pytest.raises(ConfigError, match="no scenario 'nope'") as err:
        load_scene("nope", tmp_path)
    assert err.value.subject == str(tmp_path / "nope.json")
    assert err.value.hint == f"known in {tmp_path}: one-box"


def test_execution_drives_to_the_approach_pose_and_pushes(scene):
    plan = {"actions": [{"object_index": 0, "direction": 0, "offset": 0.3, "duration_s": 2.0}]}
    rep = execute_plan(scene, plan_actions(scene, plan))
    (push,) = rep.pushes
    assert push["reachable"] and push["arrived"]
    assert push["approach_error_m"] < 0.02
    assert rep.achieved_utility > rep.initial_utility


def test_a_plan_that_does_not_fit_the_scene_is_rejected(scene):
    message = "object_index 7 does not fit the scene: it has 2 objects"
    with pytest.raises(ConfigError, match=message):
        plan_actions(
            scene,
            {"actions": [{"object_index": 7, "direction": 0, "offset": 0.0, "duration_s": 1.0}]},
        )


def test_execute_cli_reports_the_outcome_of_a_plan_for_a_suite_scenario(cli, tmp_path):
    from sim_hw.scenarios import scenario

    push = {"object_index": 0, "object_id": "box-plank", "direction": 0, "offset": -0.3}
    plan = tmp_path / "plan.json"
    plan.write_text(
        json.dumps(
            {
                "format_version": 2,
                "scenario": "one-box",
                "scene_sha256": scenario("one-box").fingerprint(),
                "predicted_utility": 1.5,
                "actions": [{**push, "duration_s": 2.0}],
            }
        )
    )
    r = cli("sim-hw", "execute", "--scenario", "one-box", "--plan", str(plan), "--json")
    assert r.returncode in (0, 1), r.stderr
    doc = json.loads(r.stdout)
    assert r.returncode == (0 if doc["passable"] else 1)
    assert doc["scenario"] == "one-box" and doc["predicted_utility"] == 1.5
    assert doc["achieved_utility"] > doc["initial_utility"]


def test_the_exported_scenarios_in_models_are_the_suite(tmp_path):
    from pathlib import Path

    from sim_hw.scenarios import scenario, scenario_names

    shipped = Path(__file__).resolve().parents[1] / "models" / "scenarios"
    assert sorted(p.stem for p in shipped.glob("*.json")) == sorted(scenario_names())

    def portable(scene):  # mesh paths are where pybullet_data lies on this machine
        d = scene.to_dict()
        for o in d["objects"]:
            o["spec"].pop("mesh_path", None)
        return d

    for name in scenario_names():
        shipped_scene = load_scene(name, shipped)
        assert portable(shipped_scene) == portable(scenario(name))
        assert all(
            Path(o.spec.mesh_path).exists() for o in shipped_scene.objects if o.spec.mesh_path
        )


@pytest.fixture(scope="module")
def session():
    """A planning session with the shipped recall model, shared so that each object is
    probed once."""
    from onboard.recall.model import load_model

    return PlanningSession(load_model(Path(__file__).resolve().parents[1] / "models"))


@pytest.fixture(scope="module")
def rrvs(session):
    return session.rrvs


def test_a_solved_scene_is_remembered_and_recalled_for_a_similar_one(tmp_path, session, rrvs):
    from onboard.obstruction.ebtts import provider
    from onboard.obstruction.ebtts import scene_key as key_of
    from sim_hw.scenarios import scenario

    memory = session.empty_memory()
    one = scenario("one-box")
    result = session.plan(
        PlanRequest(
            scene=one, algo="tts", budget_s=None, iterations=15, seed=0,
            remember_into=memory, remember_mode="root", memory_id="one-box",
        )
    )  # fmt: skip
    assert result.reaches_goal and result.remembered == ("one-box#0",)
    stats = memory["one-box#0"].action_stats
    assert stats and all(v >= 1 and 0.0 <= r <= 1.0 for v, r in stats.values())
    assert not memory.add_solved(key_of(one, rrvs), stats)  # a duplicate is not retained
    path = memory.save(tmp_path / "mem.json")
    offset = scenario("box-offset")
    exp = provider(type(memory).load(path), offset, rrvs)
    with Imagination(offset) as im:
        s0 = im.initial_state()
        recall = exp.recall(s0, "root")
    assert recall is not None and recall.quality > 0.5
    assert set(recall.scores) <= {
        a.name for a in ObstructionDomain(Imagination(offset)).actions(s0)
    }


@pytest.mark.slow
def test_bench_obstruction_reports_every_scenario_budget_and_algorithm(cli):
    r = cli(
        "onboard", "bench", "obstruction", "--names", "one-box,box-offset", "--budgets", "1",
        "--seeds", "1", "--algos", "tts,ebtts", "--memory-budget-s", "2", "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    keys = {(row["scenario"], row["algo"]) for row in doc["rows"]}
    assert keys == {(s, a) for s in ("one-box", "box-offset") for a in ("tts", "ebtts")}
    ebtts = [row for row in doc["rows"] if row["algo"] == "ebtts"]
    # Leave-one-out: a scenario never recalls itself.
    assert all(
        all(not m.startswith(row["scenario"] + "#") for m in row["memories"]) for row in ebtts
    )
    for row in doc["rows"]:
        assert row["solved"] <= row["seeds"]
        assert len(row["pushes"]) == row["solved"]


def test_the_seed_experience_memory_loads_and_recalls_a_suite_scenario(rrvs):
    from onboard.obstruction.ebtts import scene_key
    from onboard.obstruction.experience import ExperienceMemory
    from sim_hw.scenarios import scenario

    root = Path(__file__).resolve().parents[1] / "models"
    memory = ExperienceMemory.load(root / "experience.json")
    assert len(memory) >= 8
    best, q = memory.best_q(scene_key(scenario("rubble"), rrvs))
    assert best is not None and q > 0.9


@pytest.mark.slow
def test_a_remembered_plan_transfers_to_look_alike_objects(tmp_path, session, rrvs):
    """The knowledge transfer of thesis §3.1: two-boxes solved once, its solution's
    scenes remembered; lookalike (every object replaced by one that responds alike) is
    then solved with a fraction of TTS's imagined pushes."""
    from onboard.obstruction.ebtts import remember_plan
    from onboard.obstruction.experience import ExperienceMemory
    from sim_hw.scenarios import scenario

    memory = session.empty_memory()
    original = scenario("two-boxes")
    first = session.plan(
        PlanRequest(
            scene=original, algo="tts", budget_s=None, iterations=120, seed=0,
            remember_into=memory, memory_id="two-boxes", include_tree=True,
        )
    )  # fmt: skip
    assert first.reaches_goal
    assert first.remembered == tuple(f"two-boxes#{k}" for k in range(len(first.actions)))
    for k, action in enumerate(first.actions):  # each scene keeps the plan's move at 1
        assert memory[f"two-boxes#{k}"].action_stats[action.name].mean_reward == 1.0
    # Offering the same plan again retains nothing.
    again_kept = remember_plan(
        memory, original, first.tree, first.actions, rrvs, reaches_goal=True, memory_id="again"
    )
    assert again_kept == []
    memory = ExperienceMemory.load(memory.save(tmp_path / "memory.json"))  # persists
    lookalike = scenario("lookalike")
    pushes = {}
    for algo in ("tts", "ebtts"):
        plan = session.plan(
            PlanRequest(
                scene=lookalike, algo=algo, budget_s=None, iterations=300, seed=0,
                memory=memory, stop_on_goal=True,
            )
        )  # fmt: skip
        assert plan.reaches_goal, algo
        pushes[algo] = plan.imagined_pushes
    assert pushes["ebtts"] * 5 <= pushes["tts"], pushes
    assert plan.recall is not None and plan.recall.recalled and plan.recall.q > 0.9
    again = session.plan(
        PlanRequest(
            scene=lookalike, algo="ebtts", budget_s=None, iterations=300, seed=0,
            memory=memory, stop_on_goal=True,
        )
    )  # fmt: skip
    assert again.imagined_pushes == pushes["ebtts"]  # seeded EBTTS is reproducible
    assert again.actions == plan.actions
    # The session kept the recalls of the first EBTTS plan: the replan runs none anew.
    assert plan.recalls_run > 0 and again.recalls_run == 0
    assert again.recalls_cached >= plan.recalls_run


def test_the_benchmark_table_shows_every_algorithm_and_what_ebtts_recalled():
    from onboard.bench.obstruction import markdown_table

    def row(algo, solved, pushes, recall=None):
        return {
            "scenario": "two-boxes",
            "budget_s": 2.0,
            "algo": algo,
            "seeds": 3,
            "solved": solved,
            "median_pushes_to_first_solution": pushes,
            "executed_utility": [1.2] * solved,
            "executed_passable": solved,
            "root_recall": recall,
        }

    doc = {
        "min_recall_q": 0.6,
        "rows": [
            row("uct", 0, None),
            row("tts", 3, 21),
            row("ebtts", 3, 4, {"memory_id": "lookalike#0", "q": 0.995}),
        ],
    }
    lines = markdown_table(doc).splitlines()
    assert lines[0].startswith("| scenario | budget | UCT solved")
    assert lines[2] == (
        "| two-boxes | 2 s | 0/3 · — | 3/3 · 21 | 3/3 · 4 | 0/0 · 3/3 · 3/3 | lookalike#0 (0.99) |"
    )
    doc["rows"][2]["root_recall"]["q"] = 0.5
    assert markdown_table(doc).splitlines()[2].endswith("(0.50, below: none) |")
