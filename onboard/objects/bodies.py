"""PyBullet bodies of objects: :func:`build_body`, the one way an object enters a world.

The dataset generator (sim_hw) and the onboard physics imagination both build every
pushed object from its :class:`~onboard.objects.spec.ObjectSpec` here. A box is a
``GEOM_BOX``, a sphere a ``GEOM_SPHERE``, a mesh a ``GEOM_MESH`` (one convex hull per
OBJ group: the only mesh collision a dynamic body gets); mass and lateral friction come
from the spec. :func:`build_body` places the *bounding-box centre* where asked, while
PyBullet reports the body frame (the centre of mass).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from onboard.console import native_stdout_captured
from onboard.errors import ObjectLoadError
from onboard.geometry import quat_to_matrix
from onboard.objects.spec import ObjectSpec

__all__ = ["ShapeCache", "build_body"]


class ShapeCache:
    """Collision shapes already created, per (client id, object id, digest).

    Creating a mesh shape costs up to ~30 ms (the soccer ball); the dataset builds
    the same object 120 times, so reuse pays. PyBullet's ``resetSimulation`` destroys
    every shape of the client and numbers new shapes from 0 again, so a stale entry
    would silently give another object's shape: call :meth:`forget` for the client
    right after every ``resetSimulation`` (and on disconnect). Removing a body does
    not destroy its shape, so reuse after ``removeBody`` is fine.
    """

    def __init__(self) -> None:
        self._shapes: dict[tuple[int, str, str], int] = {}

    def get(self, client_id: int, spec: ObjectSpec) -> int | None:
        return self._shapes.get((client_id, spec.object_id, spec.digest()))

    def put(self, client_id: int, spec: ObjectSpec, shape_id: int) -> None:
        self._shapes[(client_id, spec.object_id, spec.digest())] = shape_id

    def forget(self, client_id: int) -> None:
        """Drop every shape of ``client_id`` (call after resetSimulation)."""
        for key in [k for k in self._shapes if k[0] == client_id]:
            del self._shapes[key]

    def __len__(self) -> int:
        return len(self._shapes)


def _pybullet_reason(lines: Sequence[str]) -> str:
    """PyBullet's own words for refusing a mesh, without its source locations."""
    for line in lines:
        text = line.strip().lstrip(":").strip()
        if text and not text.startswith("b3Warning") and "createCollisionShape failed" not in text:
            return text
    return ""


def _create_collision_shape(client_id: int, spec: ObjectSpec) -> int:
    import pybullet as p

    if spec.kind == "box":
        shape = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=list(spec.half_extents_m), physicsClientId=client_id
        )
    elif spec.kind == "sphere":
        shape = p.createCollisionShape(
            p.GEOM_SPHERE, radius=spec.radius_m, physicsClientId=client_id
        )
    else:
        # Without GEOM_FORCE_CONCAVE_TRIMESH PyBullet makes one convex hull per OBJ
        # group (a compound), the only mesh collision a dynamic body gets. The
        # collision frame offset puts the centre of mass at the body frame origin.
        if not os.path.exists(str(spec.mesh_path)):
            raise ObjectLoadError(
                "mesh file not found", subject=str(spec.mesh_path), hint="check the path"
            )
        # PyBullet prints its complaint about a mesh on the process' stdout, where it
        # would corrupt a --json document; the ObjectLoadError below says it instead.
        with native_stdout_captured() as said:
            try:
                shape = p.createCollisionShape(
                    p.GEOM_MESH,
                    fileName=spec.mesh_path,
                    meshScale=list(spec.mesh_scale),
                    collisionFramePosition=list(spec.mesh_offset_m),
                    physicsClientId=client_id,
                )
            except p.error:  # PyBullet raises instead of returning -1 for some bad meshes
                shape = -1
    if shape < 0:
        reason = _pybullet_reason(said) if spec.kind == "mesh" else ""
        raise ObjectLoadError(
            "PyBullet could not create the collision shape" + (f": {reason}" if reason else ""),
            subject=str(spec.mesh_path) if spec.kind == "mesh" else spec.object_id,
            hint="check the mesh file loads in PyBullet",
        )
    return shape


def _create_visual_shape(client_id: int, spec: ObjectSpec, rgba: Sequence[float]) -> int:
    import pybullet as p

    colour = list(rgba)
    if spec.kind == "box":
        return p.createVisualShape(
            p.GEOM_BOX, halfExtents=list(spec.half_extents_m), rgbaColor=colour,
            physicsClientId=client_id,
        )  # fmt: skip
    if spec.kind == "sphere":
        return p.createVisualShape(
            p.GEOM_SPHERE, radius=spec.radius_m, rgbaColor=colour, physicsClientId=client_id
        )
    return p.createVisualShape(
        p.GEOM_MESH,
        fileName=spec.mesh_path,
        meshScale=list(spec.mesh_scale),
        visualFramePosition=list(spec.mesh_offset_m),
        rgbaColor=colour,
        physicsClientId=client_id,
    )


def build_body(
    client_id: int,
    spec: ObjectSpec,
    position_m: Sequence[float],
    orientation_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    *,
    shapes: ShapeCache | None = None,
    rgba: Sequence[float] | None = None,
) -> int:
    """Create the PyBullet body of ``spec`` in ``client_id`` and return its id.

    The *bounding-box centre* lands at ``position_m`` (world, m) with the body rotated
    by ``orientation_xyzw``: the body frame origin (the centre of mass) goes to
    ``position_m - R · bbox_center_m``. Mass and lateral friction come from the spec.
    Pass a :class:`ShapeCache` to reuse collision shapes (see its resetSimulation
    rule); ``rgba`` adds a coloured visual shape (none by default: DIRECT clients do
    not render, and the GUI then draws the collision shape).
    """
    import pybullet as p

    rotation = quat_to_matrix(orientation_xyzw)
    base = np.asarray(position_m, dtype=float) - rotation @ np.asarray(spec.bbox_center_m)
    shape = shapes.get(client_id, spec) if shapes is not None else None
    if shape is None:
        shape = _create_collision_shape(client_id, spec)
        if shapes is not None:
            shapes.put(client_id, spec, shape)
    visual = -1 if rgba is None else _create_visual_shape(client_id, spec, rgba)
    body = p.createMultiBody(
        baseMass=spec.mass_kg,
        baseCollisionShapeIndex=shape,
        baseVisualShapeIndex=visual,
        basePosition=base.tolist(),
        baseOrientation=list(orientation_xyzw),
        physicsClientId=client_id,
    )
    if body < 0:
        raise ObjectLoadError("PyBullet could not create the body", subject=spec.object_id)
    p.changeDynamics(body, -1, lateralFriction=spec.lateral_friction, physicsClientId=client_id)
    return body
