"""Rotations of onboard/geometry.py: known values, round trips, agreement with PyBullet."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.geometry import (
    quat_from_yaw,
    quat_multiply,
    quat_to_matrix,
    quats_from_yaw,
    quats_multiply,
)

ANGLE = st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False)
EULER = st.tuples(ANGLE, ANGLE, ANGLE)


def rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pybullet_matrix(q) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)


def assert_same_quaternion(q, ref, atol: float) -> None:
    """q and −q are one rotation."""
    q, ref = np.asarray(q), np.asarray(ref)
    assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) <= atol, (q, ref)


def test_known_values():
    assert quat_from_yaw(0.0) == (0.0, 0.0, 0.0, 1.0)
    x, y, z, w = quat_from_yaw(math.pi)
    assert (x, y) == (0.0, 0.0) and z == pytest.approx(1.0) and w == pytest.approx(0.0)
    np.testing.assert_allclose(
        quat_to_matrix(quat_from_yaw(math.pi / 2)), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15
    )
    half = math.sqrt(0.5)  # a quarter turn about +x takes +y to +z
    np.testing.assert_allclose(
        quat_to_matrix((half, 0, 0, half)) @ [0, 1, 0], [0, 0, 1], atol=1e-15
    )
    assert np.array_equal(quat_to_matrix((0.0, 0.0, 0.0, 1.0)), np.eye(3))


def test_the_matrix_normalises_the_quaternion_and_rejects_a_null_one():
    np.testing.assert_allclose(
        quat_to_matrix((0.0, 0.0, 2.0, 2.0)), quat_to_matrix(quat_from_yaw(math.pi / 2))
    )
    for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (math.inf, 0.0, 0.0, 1.0)):
        with pytest.raises(ValueError, match="unit quaternion"):
            quat_to_matrix(bad)


@given(ANGLE)
def test_the_yaw_quaternion_is_the_rotation_about_z(yaw):
    np.testing.assert_allclose(quat_to_matrix(quat_from_yaw(yaw)), rz(yaw), atol=1e-12)


@given(EULER)
def test_the_matrix_agrees_with_pybullet(euler):
    q = p.getQuaternionFromEuler(euler)
    np.testing.assert_allclose(quat_to_matrix(q), pybullet_matrix(q), rtol=0, atol=1e-12)


@given(ANGLE)
def test_the_yaw_quaternion_agrees_with_pybullet_up_to_sign(yaw):
    assert_same_quaternion(quat_from_yaw(yaw), p.getQuaternionFromEuler((0.0, 0.0, yaw)), 1e-12)


@given(EULER, EULER)
def test_multiply_composes_rotations_b_first(ea, eb):
    a, b = p.getQuaternionFromEuler(ea), p.getQuaternionFromEuler(eb)
    ab = quat_multiply(a, b)
    np.testing.assert_allclose(
        quat_to_matrix(ab), quat_to_matrix(a) @ quat_to_matrix(b), rtol=0, atol=1e-12
    )
    _, ref = p.multiplyTransforms((0, 0, 0), a, (0, 0, 0), b)
    assert_same_quaternion(ab, ref, 1e-6)  # PyBullet rounds this one to float32


@given(ANGLE, ANGLE)
def test_yaws_add_and_a_rotation_times_its_inverse_is_the_identity(y1, y2):
    np.testing.assert_allclose(
        quat_to_matrix(quat_multiply(quat_from_yaw(y1), quat_from_yaw(y2))),
        quat_to_matrix(quat_from_yaw(y1 + y2)),
        atol=1e-12,
    )
    x, y, z, w = quat_from_yaw(y1)
    np.testing.assert_allclose(
        quat_multiply((x, y, z, w), (-x, -y, -z, w)), (0, 0, 0, 1), atol=1e-15
    )


def test_the_vectorised_yaw_quaternions_keep_the_shape_and_agree():
    yaws = np.random.default_rng(0).uniform(-4.0, 4.0, size=(3, 5))
    qs = quats_from_yaw(yaws)
    assert qs.shape == (3, 5, 4)
    for idx in np.ndindex(yaws.shape):
        np.testing.assert_allclose(qs[idx], quat_from_yaw(float(yaws[idx])), rtol=0, atol=1e-15)


def test_the_vectorised_product_broadcasts_and_gives_the_same_numbers():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 1, 4))
    b = rng.normal(size=(1, 5, 4))
    ab = quats_multiply(a, b)
    assert ab.shape == (3, 5, 4)
    for i, j in np.ndindex(3, 5):
        one = quat_multiply(tuple(a[i, 0]), tuple(b[0, j]))
        assert tuple(ab[i, j]) == one  # the same formula: equal to the bit
