"""The fused object map (onboard.fusion): convergence, growing uncertainty, the yaw on
the circle, following a pushed object, tilt, determinism and the planning scene."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.errors import OnboardError
from onboard.fusion import FusionError, ObjectEstimate, ObjectTracker
from onboard.geometry import quat_from_yaw, quat_multiply, quat_to_matrix, yaw_from_quat
from onboard.messages.types import MappedObject, ObjectMap
from onboard.objects import box_spec

SIGMA_M = 0.005
SIGMA_RAD = 0.05
PERIOD_S = 0.2  # object maps at 5 Hz
BOX = box_spec("box", (0.04, 0.1, 0.025))


def _cov(sigma_m: float = SIGMA_M, sigma_rad: float = SIGMA_RAD) -> tuple[float, ...]:
    return tuple(np.diag([sigma_m**2] * 3 + [sigma_rad**2] * 3).ravel().tolist())


def _obs(
    object_id: str,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    *,
    z_m: float = 0.025,
    tilt=(0.0, 0.0, 0.0, 1.0),
    catalogue_id: str = "box",
) -> MappedObject:
    q = quat_multiply(quat_from_yaw(yaw_rad), tilt)
    return MappedObject(object_id, catalogue_id, (x_m, y_m, z_m), q, _cov())


def _noisy(rng: np.random.Generator, object_id: str, x_m, y_m, yaw_rad) -> MappedObject:
    dx, dy = rng.normal(0.0, SIGMA_M, 2)
    return _obs(object_id, x_m + dx, y_m + dy, yaw_rad + rng.normal(0.0, SIGMA_RAD))


def _var(e: ObjectEstimate, i: int) -> float:
    return e.covariance[i * 6 + i]


def _yaw(e: ObjectEstimate) -> float:
    return yaw_from_quat(e.orientation_xyzw)


def _feed(tracker: ObjectTracker, seed: int, n: int, truth: dict[str, tuple]) -> float:
    rng = np.random.default_rng(seed)
    t_s = 0.0
    for k in range(n):
        t_s = k * PERIOD_S
        objects = tuple(_noisy(rng, oid, *pose) for oid, pose in sorted(truth.items()))
        tracker.observe(ObjectMap(objects), t_s)
    return t_s


def test_estimate_converges_to_the_true_pose_like_one_over_sqrt_n():
    truth = {f"o{i:02d}": (0.01 * i, -0.2 + 0.005 * i, 0.1 * i - 3.0) for i in range(64)}
    rms = {}
    for n in (4, 64):
        # The gate off: this is the average (the gate's own rate is tested below).
        tracker = ObjectTracker(
            process_noise_xy_m2_s=0.0, process_noise_yaw_rad2_s=0.0, gate_chi2=math.inf
        )
        t_s = _feed(tracker, seed=7, n=n, truth=truth)
        es = tracker.estimates(t_s)
        assert [e.object_id for e in es] == sorted(truth)
        err = [(e.position_m[0] - truth[e.object_id][0]) for e in es]
        err += [(e.position_m[1] - truth[e.object_id][1]) for e in es]
        rms[n] = math.sqrt(np.mean(np.square(err)))
        yaw_err = [math.remainder(_yaw(e) - truth[e.object_id][2], math.tau) for e in es]
        assert math.sqrt(np.mean(np.square(yaw_err))) < 2.5 * SIGMA_RAD / math.sqrt(n)
        # Without process noise the posterior is exactly the mean of n observations.
        assert _var(es[0], 0) == pytest.approx(SIGMA_M**2 / n, rel=1e-9)
        assert _var(es[0], 5) == pytest.approx(SIGMA_RAD**2 / n, rel=1e-9)
        assert all(e.observations == n for e in es)
    assert rms[64] < 2.0 * SIGMA_M / 8
    assert 3.0 < rms[4] / rms[64] < 5.5  # sqrt(64 / 4) = 4


def test_covariance_grows_while_unobserved_and_shrinks_on_observation():
    q_xy, q_yaw = 1e-6, 1e-4
    tracker = ObjectTracker(process_noise_xy_m2_s=q_xy, process_noise_yaw_rad2_s=q_yaw)
    t_s = _feed(tracker, seed=1, n=10, truth={"a": (0.1, 0.2, 0.3)})
    (seen,) = tracker.estimates(t_s)
    (later,) = tracker.estimates(t_s + 100.0)
    assert later.position_m == seen.position_m  # the estimate stays where it was seen
    assert later.orientation_xyzw == seen.orientation_xyzw
    assert _var(later, 0) == pytest.approx(_var(seen, 0) + 100.0 * q_xy)
    assert _var(later, 5) == pytest.approx(_var(seen, 5) + 100.0 * q_yaw)
    assert later.last_seen_s == seen.last_seen_s == t_s
    tracker.predict_to(t_s + 100.0)  # the same, applied to the filter
    (predicted,) = tracker.estimates(t_s + 100.0)
    assert _var(predicted, 0) == pytest.approx(_var(later, 0))
    tracker.observe(ObjectMap((_obs("a", 0.1, 0.2, 0.3),)), t_s + 100.0)
    (observed,) = tracker.estimates(t_s + 100.0)
    assert _var(observed, 0) < min(_var(later, 0), SIGMA_M**2)
    assert _var(observed, 5) < min(_var(later, 5), SIGMA_RAD**2)
    assert observed.last_seen_s == t_s + 100.0
    assert tracker.resets == 0  # 1 cm of grown uncertainty explains a small offset


@pytest.mark.parametrize("true_yaw", [math.pi - 0.01, -math.pi + 0.01, math.pi])
def test_yaw_near_plus_minus_pi_averages_on_the_circle(true_yaw):
    tracker = ObjectTracker(process_noise_xy_m2_s=0.0, process_noise_yaw_rad2_s=0.0)
    t_s = _feed(tracker, seed=3, n=100, truth={"a": (0.0, 0.0, true_yaw)})
    (e,) = tracker.estimates(t_s)
    assert abs(math.remainder(_yaw(e) - true_yaw, math.tau)) < 3 * SIGMA_RAD / 10
    assert tracker.resets == 0


def test_yaw_observations_either_side_of_pi_average_to_pi_not_zero():
    tracker = ObjectTracker()
    tracker.observe(ObjectMap((_obs("a", 0.0, 0.0, math.pi - 0.02),)), 0.0)
    tracker.observe(ObjectMap((_obs("a", 0.0, 0.0, -math.pi + 0.02),)), 0.0)
    (e,) = tracker.estimates(0.0)
    assert abs(abs(_yaw(e)) - math.pi) < 1e-9


def test_a_pushed_object_is_followed_at_once():
    tracker = ObjectTracker()
    t_s = _feed(tracker, seed=5, n=20, truth={"a": (0.3, 0.0, 0.5), "b": (0.5, 0.1, 0.0)})
    tracker.observe(ObjectMap((_obs("a", 0.35, 0.0, 0.5), _obs("b", 0.5, 0.1, 0.0))), t_s)
    a, b = tracker.estimates(t_s)
    assert a.position_m[:2] == pytest.approx((0.35, 0.0), abs=1e-12)  # 5 cm: a push
    assert _yaw(a) == pytest.approx(0.5, abs=1e-12)
    assert a.observations == 1
    assert _var(a, 0) == pytest.approx(SIGMA_M**2)
    assert b.observations == 21  # b was not pushed: averaged as before
    assert tracker.resets == 1


def test_without_the_gate_a_push_would_be_averaged():
    tracker = ObjectTracker(gate_chi2=math.inf)
    t_s = _feed(tracker, seed=5, n=20, truth={"a": (0.3, 0.0, 0.5)})
    tracker.observe(ObjectMap((_obs("a", 0.35, 0.0, 0.5),)), t_s)
    (a,) = tracker.estimates(t_s)
    assert a.position_m[0] < 0.31
    assert tracker.resets == 0


def test_the_gate_resets_about_one_in_a_thousand_observations_of_unmoved_objects():
    truth = {f"o{i:02d}": (0.01 * i, 0.0, 0.05 * i) for i in range(64)}
    tracker = ObjectTracker(process_noise_xy_m2_s=0.0, process_noise_yaw_rad2_s=0.0)
    _feed(tracker, seed=13, n=200, truth=truth)
    assert 2 <= tracker.resets <= 30  # 12 800 observations: 12.8 expected


def test_small_noise_is_not_a_reset():
    tracker = ObjectTracker()
    t_s = _feed(tracker, seed=11, n=50, truth={"a": (0.0, 0.0, 0.0)})
    assert tracker.resets == 0
    # A deviation of 3 sigma in x: squared Mahalanobis distance about 9 < the gate.
    tracker.observe(ObjectMap((_obs("a", 3 * SIGMA_M, 0.0, 0.0),)), t_s)
    assert tracker.resets == 0
    (e,) = tracker.estimates(t_s)
    assert e.observations == 51


def test_reset_by_the_daemon_keeps_the_object_and_takes_the_next_observation():
    tracker = ObjectTracker()
    t_s = _feed(tracker, seed=2, n=10, truth={"a": (0.0, 0.0, 0.0)})
    (before,) = tracker.estimates(t_s)
    tracker.reset("a")
    (moved,) = tracker.estimates(t_s)
    assert moved.position_m == before.position_m  # still in the map for planning
    assert _var(moved, 0) > 100 * _var(before, 0)
    tracker.observe(ObjectMap((_obs("a", 0.012, 0.0, 0.1),)), t_s + 1.0)
    (after,) = tracker.estimates(t_s + 1.0)
    assert after.position_m[:2] == pytest.approx((0.012, 0.0), abs=1e-12)
    assert after.observations == 1
    assert tracker.resets == 0  # not a gate reset: the daemon said so
    with pytest.raises(FusionError, match="'nope' has never been observed"):
        tracker.reset("nope")
    tracker.forget(["a"])
    assert tracker.estimates(t_s) == ()


def test_estimates_are_deterministic_for_a_seed():
    truth = {"a": (0.1, 0.0, 3.1), "b": (-0.1, 0.2, -1.0)}
    runs = []
    for seed in (4, 4, 5):
        tracker = ObjectTracker()
        t_s = _feed(tracker, seed=seed, n=30, truth=truth)
        runs.append(tracker.estimates(t_s))
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def _turn_about_vertical(q_from, q_to) -> float:
    """The angle of the rotation about the vertical that takes q_from to q_to (asserting
    that it is one)."""
    m = quat_to_matrix(q_to) @ quat_to_matrix(q_from).T
    np.testing.assert_allclose(m[2], [0.0, 0.0, 1.0], atol=1e-9)
    return math.atan2(m[1, 0], m[0, 0])


@pytest.mark.parametrize(
    "tilt",
    [
        (math.sin(0.15), 0.0, 0.0, math.cos(0.15)),  # leaning 0.3 rad about x
        (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)),  # lying, x axis down
        (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)),  # lying, y axis up
    ],
)
def test_a_tilted_object_keeps_its_tilt_and_takes_the_fused_yaw(tilt):
    tracker = ObjectTracker(process_noise_xy_m2_s=0.0, process_noise_yaw_rad2_s=0.0)
    rng = np.random.default_rng(9)
    yaws = 1.0 + rng.normal(0.0, SIGMA_RAD, 20)
    for k, yaw in enumerate(yaws):
        obs = _obs("a", 0.0, 0.0, yaw, z_m=0.04, tilt=tilt)
        tracker.observe(ObjectMap((obs,)), k * PERIOD_S)
    (e,) = tracker.estimates(19 * PERIOD_S)
    assert e.position_m[2] == 0.04
    fused_yaw = _turn_about_vertical(tilt, e.orientation_xyzw)  # the tilt is kept
    assert fused_yaw == pytest.approx(float(np.mean(yaws)), abs=1e-9)
    assert tracker.resets == 0


def test_one_observation_gives_back_its_own_orientation():
    rng = np.random.default_rng(21)
    for q in rng.normal(size=(50, 4)):
        q_xyzw = tuple(float(c) for c in q / np.linalg.norm(q))
        tracker = ObjectTracker()
        tracker.observe(ObjectMap((MappedObject("a", "box", (0, 0, 0.03), q_xyzw, _cov()),)), 0)
        (e,) = tracker.estimates(0.0)
        np.testing.assert_allclose(
            quat_to_matrix(e.orientation_xyzw), quat_to_matrix(q_xyzw), atol=1e-12
        )


def test_an_object_tipped_over_is_re_initialised():
    tracker = ObjectTracker()
    tracker.observe(ObjectMap((_obs("a", 0.0, 0.0, 0.3),)), 0.0)
    x_down = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))
    tracker.observe(ObjectMap((_obs("a", 0.0, 0.0, 0.3, tilt=x_down),)), 0.2)
    (e,) = tracker.estimates(0.2)
    assert tracker.resets == 1
    assert e.observations == 1
    assert _turn_about_vertical(x_down, e.orientation_xyzw) == pytest.approx(0.3)


def test_to_placed_builds_the_planning_objects_in_the_given_order():
    tracker = ObjectTracker()
    tracker.observe(ObjectMap((_obs("b", 0.2, 0.1, 0.4), _obs("a", -0.2, 0.0, 0.0))), 0.0)
    placed = tracker.to_placed({"box": BOX}, ["b", "a"])
    assert [p.spec for p in placed] == [BOX, BOX]
    assert [p.position_m[:2] for p in placed] == [(0.2, 0.1), (-0.2, 0.0)]
    assert yaw_from_quat(placed[0].orientation_xyzw) == pytest.approx(0.4)
    assert [p.position_m[0] for p in tracker.to_placed({"box": BOX})] == [-0.2, 0.2]


def test_an_unknown_object_model_is_a_clear_error():
    tracker = ObjectTracker()
    tracker.observe(ObjectMap((_obs("a", 0.0, 0.0, 0.0, catalogue_id="mesh-duck"),)), 0.0)
    with pytest.raises(FusionError, match="'a' was identified as model 'mesh-duck'") as info:
        tracker.to_placed({"box": BOX})
    assert isinstance(info.value, OnboardError)
    assert "configure the scene" in str(info.value)
    with pytest.raises(FusionError, match="'c' has never been observed"):
        tracker.to_placed({"box": BOX}, ["c"])


def test_unidentified_observations_and_degenerate_covariances_are_handled():
    tracker = ObjectTracker()
    zero = (0.0,) * 36
    unidentified = MappedObject("u", "", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), _cov())
    exact = MappedObject("a", "box", (0.1, 0.0, 0.02), (0.0, 0.0, 0.0, 1.0), zero)
    tracker.observe(ObjectMap((unidentified, exact)), 0.0)
    tracker.observe(ObjectMap((exact,)), 0.2)
    (e,) = tracker.estimates(0.2)
    assert e.object_id == "a"
    assert e.position_m == (0.1, 0.0, 0.02)
    assert all(math.isfinite(c) for c in e.covariance)
