"""What an object is: :class:`ObjectSpec`, the one description every body is built from.

A spec holds everything needed to build one object, in SI units, and is
JSON-serialisable (dataset manifests, object-map messages and plans carry it). Mass is
volume × :data:`DENSITY_KG_M3` (thesis §4.3, "Description of Dataset Generation and
Format").

Frames. The body frame of every object has its origin at the centre of mass and its
axes on the axes of the object's bounding box (the mesh file's axes, scaled). The
bounding box is axis-aligned in that frame and may be offset from the centre of mass
by ``bbox_center_m``.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np

from onboard.errors import ObjectLoadError

__all__ = [
    "DEFAULT_LATERAL_FRICTION",
    "DENSITY_KG_M3",
    "ObjectSpec",
    "Vec3",
    "pybullet_data_path",
    "vec3",
]

DENSITY_KG_M3 = 200.0
"""Density of every object of the dataset (thesis §4.3)."""

DEFAULT_LATERAL_FRICTION = 0.5
"""Coulomb friction coefficient given to every object (PyBullet's default). One value
for all sets on purpose: the responses then differ by shape and mass only, and the
contact parameters of the pybullet_data URDFs (1.0 for random_urdfs) are ignored."""

_KINDS = ("box", "sphere", "mesh")
_SETS = ("primitive", "complex", "user")
_VOLUME_METHODS = ("analytic", "mesh", "convex_hull")

Vec3 = tuple[float, float, float]
"""Three floats: a point or vector in metres, half extents, or per-axis scale factors."""


@dataclass(frozen=True)
class ObjectSpec:
    """Everything needed to build one object, in SI units, JSON-serialisable.

    The body frame's origin is the centre of mass; ``bbox_*`` describe the
    axis-aligned bounding box in that frame (for meshes: of the mesh's vertices).
    """

    object_id: str  # stable across runs and machines, e.g. "prim-box-0007", "mesh-duck"
    set_name: str  # "primitive" | "complex" | "user"
    kind: str  # "box" | "sphere" | "mesh"
    volume_m3: float  # the object's volume (see volume_method)
    mass_kg: float  # volume_m3 * density_kg_m3
    bbox_half_extents_m: Vec3  # half extents of the bbox, body frame
    bbox_center_m: Vec3  # bbox centre minus centre of mass, body frame
    volume_method: str  # "analytic" (primitives) | "mesh" (signed tetrahedra) | "convex_hull"
    hull_volume_m3: float  # volume of the shape PyBullet simulates (= volume for primitives)
    density_kg_m3: float = DENSITY_KG_M3
    lateral_friction: float = DEFAULT_LATERAL_FRICTION
    half_extents_m: Vec3 | None = None  # boxes
    radius_m: float | None = None  # spheres
    mesh_path: str | None = None  # meshes: absolute path of the OBJ file
    mesh_scale: Vec3 | None = None  # meshes: per-axis scale applied to the OBJ's units
    mesh_offset_m: Vec3 | None = None  # meshes: the OBJ origin in the body frame (scaled)
    mesh_sha256: str | None = None  # meshes: sha256 of the OBJ file's bytes
    source: str = ""  # provenance, human readable (e.g. "pybullet_data/duck_vhacd.obj")

    def __post_init__(self) -> None:
        def bad(what: str) -> ObjectLoadError:
            return ObjectLoadError(
                what, subject=self.object_id or "<no id>", hint="fix the object specification"
            )

        if not self.object_id or not isinstance(self.object_id, str):
            raise bad("object_id must be a non-empty string")
        if self.set_name not in _SETS:
            raise bad(f"set_name {self.set_name!r} is not one of {_SETS}")
        if self.kind not in _KINDS:
            raise bad(f"kind {self.kind!r} is not one of {_KINDS}")
        if self.volume_method not in _VOLUME_METHODS:
            raise bad(f"volume_method {self.volume_method!r} is not one of {_VOLUME_METHODS}")
        for name in ("volume_m3", "mass_kg", "hull_volume_m3", "density_kg_m3"):
            if not _positive(getattr(self, name)):
                raise bad(f"{name} must be a positive finite number")
        if not (_finite(self.lateral_friction) and self.lateral_friction >= 0):
            raise bad("lateral_friction must be a non-negative finite number")
        if not _is_vec3(self.bbox_half_extents_m, positive=True):
            raise bad("bbox_half_extents_m must be three positive finite numbers")
        if not _is_vec3(self.bbox_center_m):
            raise bad("bbox_center_m must be three finite numbers")
        if self.kind == "box" and not _is_vec3(self.half_extents_m, positive=True):
            raise bad("a box needs half_extents_m: three positive finite numbers")
        if self.kind == "sphere" and not _positive(self.radius_m):
            raise bad("a sphere needs a positive radius_m")
        if self.kind == "mesh":
            if not self.mesh_path or not os.path.isabs(self.mesh_path):
                raise bad("a mesh needs an absolute mesh_path")
            if not _is_vec3(self.mesh_scale, positive=True):
                raise bad("a mesh needs mesh_scale: three positive finite numbers")
            if not _is_vec3(self.mesh_offset_m):
                raise bad("a mesh needs mesh_offset_m: three finite numbers")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists); inverse of :meth:`from_dict`."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ObjectSpec:
        """Rebuild a spec from :meth:`to_dict` output (a manifest, an object-map message).

        A pybullet_data mesh recorded on another machine is re-rooted onto this
        machine's pybullet_data. Raises ObjectLoadError on missing, unknown or invalid
        fields.
        """
        subject = str(data.get("object_id", "<no id>")) if isinstance(data, dict) else "<?>"
        if not isinstance(data, dict):
            raise ObjectLoadError("an object spec must be a JSON object", subject=subject)
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ObjectLoadError(
                f"unknown object spec fields {unknown}",
                subject=subject,
                hint=f"valid fields: {sorted(names)}",
            )
        kwargs = {}
        for k, v in data.items():
            kwargs[k] = tuple(float(x) for x in v) if isinstance(v, list) else v
        path = kwargs.get("mesh_path")
        if isinstance(path, str) and not os.path.exists(path) and "pybullet_data" in path:
            rel = path.replace("\\", "/").split("pybullet_data/", 1)[-1]
            local = os.path.join(pybullet_data_path(), rel)
            if os.path.exists(local):
                kwargs["mesh_path"] = local
        try:
            return cls(**kwargs)
        except TypeError as exc:  # missing required fields
            raise ObjectLoadError(f"incomplete object spec ({exc})", subject=subject) from exc

    def digest(self) -> str:
        """sha256 of the spec without machine-specific paths: two specs with the same
        id and digest denote the same object (lets a resumed dataset check its ids)."""
        d = self.to_dict()
        d.pop("mesh_path")
        text = repr(sorted(d.items()))
        return hashlib.sha256(text.encode()).hexdigest()


def _finite(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _positive(x: object) -> bool:
    return _finite(x) and x > 0  # type: ignore[operator]


def _is_vec3(v: object, *, positive: bool = False) -> bool:
    if not isinstance(v, tuple) or len(v) != 3:
        return False
    return all((_positive(x) if positive else _finite(x)) for x in v)


def vec3(a: Sequence[float] | np.ndarray) -> Vec3:
    """The first three entries of ``a`` as a tuple of Python floats."""
    return (float(a[0]), float(a[1]), float(a[2]))


@lru_cache(maxsize=1)
def pybullet_data_path() -> str:
    """The directory of the pybullet_data package: the meshes of the complex set, and
    where :meth:`ObjectSpec.from_dict` re-roots a path recorded on another machine."""
    import pybullet_data

    return os.path.abspath(pybullet_data.getDataPath())
