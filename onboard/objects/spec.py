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
from dataclasses import MISSING, asdict, dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np

from onboard.errors import ObjectLoadError
from onboard.manifest import json_type

__all__ = [
    "DEFAULT_LATERAL_FRICTION",
    "DENSITY_KG_M3",
    "MAX_LATERAL_FRICTION",
    "MAX_MASS_KG",
    "MIN_HALF_EXTENT_M",
    "MIN_MASS_KG",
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

MAX_MASS_KG = 300.0
"""Heaviest object a spec document may describe: about 100 × the heaviest object the
catalogue makes (a 25 cm cube, 3.1 kg). Beyond it the push costs overflow and the
physics is meaningless for an e-puck."""

MIN_MASS_KG = 1e-5
"""Lightest object a spec document may describe: about 1/100 of the lightest object the
catalogue makes (a 2 cm cube, 1.6 g)."""

MIN_HALF_EXTENT_M = 5e-4
"""Thinnest half extent of a bounding box a spec document may describe (1 mm thick; the
thinnest catalogue object, the domino, is 6 mm)."""

MAX_LATERAL_FRICTION = 10.0
"""Largest friction coefficient a spec document may give (every catalogue object has
:data:`DEFAULT_LATERAL_FRICTION`; rubber on concrete is about 1)."""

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
    def from_dict(cls, data: Any) -> ObjectSpec:
        """Rebuild a spec from :meth:`to_dict` output (a manifest, an object-map message,
        a scene file); total: any JSON value gives a spec or an ObjectLoadError.

        A pybullet_data mesh recorded on another machine is re-rooted onto this
        machine's pybullet_data. Raises ObjectLoadError on missing, unknown or invalid
        fields, and on a document that does not describe one buildable object (see
        :func:`_check_document`: the limits, the kind's own fields, the mesh file).
        """
        if not isinstance(data, dict):
            raise ObjectLoadError(
                f"an object spec must be a JSON object, not {json_type(data)}",
                subject="<?>",
                hint=_SPEC_HINT,
            )
        oid = data.get("object_id")
        subject = oid if isinstance(oid, str) and oid and oid.isprintable() else "<no id>"
        names = {f.name for f in fields(cls)}
        unknown = sorted(map(str, set(data) - names))
        if unknown:
            raise ObjectLoadError(
                f"unknown object spec fields {unknown}",
                subject=subject,
                hint=f"valid fields: {sorted(names)}",
            )
        required = [
            f.name
            for f in fields(cls)
            if f.default is MISSING and f.default_factory is MISSING  # type: ignore[misc]
        ]
        missing = [k for k in required if k not in data]
        if missing:
            raise ObjectLoadError(
                f"incomplete object spec: no {', '.join(missing)}", subject=subject, hint=_SPEC_HINT
            )
        kwargs = {k: _field_value(k, v, subject) for k, v in data.items()}
        for name in ("object_id", "mesh_path"):
            # Both are printed in messages and outputs, one line each.
            value = kwargs.get(name)
            if isinstance(value, str) and not value.isprintable():
                raise ObjectLoadError(
                    f"{name} {value[:40]!r} holds control characters",
                    subject="<no id>",
                    hint=_SPEC_HINT,
                )
        path = kwargs.get("mesh_path")
        if isinstance(path, str) and not os.path.exists(path) and "pybullet_data" in path:
            rel = path.replace("\\", "/").split("pybullet_data/", 1)[-1]
            local = os.path.join(pybullet_data_path(), rel)
            if os.path.exists(local):
                kwargs["mesh_path"] = local
        spec = cls(**kwargs)
        _check_document(spec)
        return spec

    def digest(self) -> str:
        """sha256 of the spec without machine-specific paths: two specs with the same
        id and digest denote the same object (lets a resumed dataset check its ids)."""
        d = self.to_dict()
        d.pop("mesh_path")
        text = repr(sorted(d.items()))
        return hashlib.sha256(text.encode()).hexdigest()


_SPEC_HINT = "fix the object specification (ObjectSpec.to_dict() writes a valid one)"

# The JSON type of every field of a spec document.
_STRING_FIELDS = ("object_id", "set_name", "kind", "volume_method", "source")
_OPTIONAL_STRING_FIELDS = ("mesh_path", "mesh_sha256")
_NUMBER_FIELDS = ("volume_m3", "mass_kg", "hull_volume_m3", "density_kg_m3", "lateral_friction")
_OPTIONAL_NUMBER_FIELDS = ("radius_m",)
_VEC3_FIELDS = ("bbox_half_extents_m", "bbox_center_m")
_OPTIONAL_VEC3_FIELDS = ("half_extents_m", "mesh_scale", "mesh_offset_m")
_FIELDS_OF_KIND = {
    "box": {"half_extents_m"},
    "sphere": {"radius_m"},
    "mesh": {"mesh_path", "mesh_scale", "mesh_offset_m", "mesh_sha256"},
}
# Geometry read back from a document is compared with what it must equal at this
# tolerance: JSON keeps floats exactly, so only another machine's rounding is allowed.
_REL_TOL = 1e-6
_ABS_TOL_M = 1e-9


def _as_float(value: object) -> float | None:
    """``value`` as a finite float, or None (booleans, strings, overflowing integers,
    NaN and infinities are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def _field_value(name: str, value: object, subject: str) -> Any:
    """The value of field ``name`` converted from JSON; ObjectLoadError naming the field
    unless it has the field's JSON type."""

    def bad(expected: str) -> ObjectLoadError:
        shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
        return ObjectLoadError(
            f"{name} must be {expected}, not {shown}", subject=subject, hint=_SPEC_HINT
        )

    optional = name in _OPTIONAL_STRING_FIELDS + _OPTIONAL_NUMBER_FIELDS + _OPTIONAL_VEC3_FIELDS
    if value is None and optional:
        return None
    if name in _STRING_FIELDS + _OPTIONAL_STRING_FIELDS:
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if name in _NUMBER_FIELDS + _OPTIONAL_NUMBER_FIELDS:
        x = _as_float(value)
        if x is None:
            raise bad("a finite number")
        return x
    xs = [_as_float(v) for v in value] if isinstance(value, list | tuple) else []
    if len(xs) != 3 or any(x is None for x in xs):
        raise bad("three finite numbers")
    return (xs[0], xs[1], xs[2])


def _close(a: Sequence[float], b: Sequence[float]) -> bool:
    return all(
        abs(x - y) <= _ABS_TOL_M + _REL_TOL * max(abs(x), abs(y)) for x, y in zip(a, b, strict=True)
    )


def _check_document(spec: ObjectSpec) -> None:
    """ObjectLoadError unless a spec read from a document describes one object that can
    be built and simulated as written: mass = volume × density, mass, friction and size
    within the limits of this module, volumes that fit the bounding box, the centre of
    mass inside it, only the fields of its kind; for a primitive the bounding box and
    volumes of its shape; for a mesh, the file it names is the one it was made from, at
    its scale (:func:`_check_mesh`)."""

    def bad(what: str, hint: str = _SPEC_HINT) -> ObjectLoadError:
        return ObjectLoadError(what, subject=spec.object_id, hint=hint)

    if not _close((spec.mass_kg,), (spec.volume_m3 * spec.density_kg_m3,)):
        raise bad(
            f"mass_kg {spec.mass_kg:g} is not volume_m3 × density_kg_m3 "
            f"({spec.volume_m3 * spec.density_kg_m3:g})",
            "change the mass through density_kg_m3 (= mass_kg / volume_m3) and give both",
        )
    if not MIN_MASS_KG <= spec.mass_kg <= MAX_MASS_KG:
        raise bad(
            f"mass_kg {spec.mass_kg:g} is outside [{MIN_MASS_KG:g}, {MAX_MASS_KG:g}] kg",
            "give the mass of an object an e-puck could meet",
        )
    if spec.lateral_friction > MAX_LATERAL_FRICTION:
        raise bad(f"lateral_friction {spec.lateral_friction:g} exceeds {MAX_LATERAL_FRICTION:g}")
    half = spec.bbox_half_extents_m
    if min(half) < MIN_HALF_EXTENT_M:
        raise bad(f"bbox_half_extents_m {list(half)} has one below {MIN_HALF_EXTENT_M:g} m")
    box_volume = 8.0 * half[0] * half[1] * half[2]
    for name in ("volume_m3", "hull_volume_m3"):
        if getattr(spec, name) > box_volume * (1.0 + _REL_TOL):
            raise bad(f"{name} {getattr(spec, name):g} exceeds its bounding box ({box_volume:g})")
    if any(abs(c) > h + _ABS_TOL_M for c, h in zip(spec.bbox_center_m, half, strict=True)):
        raise bad("bbox_center_m puts the centre of mass outside the bounding box")
    foreign = [
        name
        for kind, names in _FIELDS_OF_KIND.items()
        if kind != spec.kind
        for name in sorted(names)
        if getattr(spec, name) is not None
    ]
    if foreign:
        raise bad(f"a {spec.kind} has no {', '.join(foreign)} (give null or leave it out)")
    if spec.kind in ("box", "sphere"):
        shape = spec.half_extents_m if spec.kind == "box" else (spec.radius_m,) * 3
        if not _close(half, shape):  # type: ignore[arg-type]
            raise bad(f"a {spec.kind}'s bbox_half_extents_m must be its own half extents")
        r = spec.radius_m or 0.0
        analytic = box_volume if spec.kind == "box" else 4.0 / 3.0 * math.pi * r**3
        for name in ("volume_m3", "hull_volume_m3"):
            if not _close((getattr(spec, name),), (analytic,)):
                raise bad(f"{name} {getattr(spec, name):g} is not the {spec.kind}'s ({analytic:g})")
        if not _close(spec.bbox_center_m, (0.0, 0.0, 0.0)):
            raise bad(f"a {spec.kind}'s centre of mass is its centre: bbox_center_m must be 0")
    else:
        _check_mesh(spec)


def _check_mesh(spec: ObjectSpec) -> None:
    """ObjectLoadError unless ``mesh_path`` is a readable OBJ with faces and volume, is
    the file of ``mesh_sha256`` (when given), and gives, scaled, the spec's bounding
    box and centre of mass: the spec then describes the body PyBullet builds from it."""
    from onboard.objects.mesh import parse_obj

    path = str(spec.mesh_path)
    hint = "re-import the mesh (import_obj) or restore the file it was made from"
    try:
        mesh = parse_obj(path)
        geometry = _mesh_geometry(path, spec.mesh_scale, mesh.sha256)  # type: ignore[arg-type]
    except ObjectLoadError as exc:
        raise ObjectLoadError(
            f"mesh file {path}: {exc.what}", subject=spec.object_id, hint=exc.hint
        ) from None
    sha = spec.mesh_sha256
    if sha is not None and sha != mesh.sha256:
        raise ObjectLoadError(
            f"mesh file {path} is not the file this spec was made from (mesh_sha256 "
            f"{sha[:12]}…, the file's {mesh.sha256[:12]}…)",
            subject=spec.object_id,
            hint=hint,
        )
    half, centre, offset, volume, hull = geometry
    for name, want in (
        ("bbox_half_extents_m", half),
        ("bbox_center_m", centre),
        ("mesh_offset_m", offset),
    ):
        if not _close(getattr(spec, name), want):
            raise ObjectLoadError(
                f"{name} {list(getattr(spec, name))} is not the mesh's "
                f"({[round(x, 6) for x in want]}) at mesh_scale {list(spec.mesh_scale or ())}",
                subject=spec.object_id,
                hint=hint,
            )
    for name, want_m3 in (("volume_m3", volume), ("hull_volume_m3", hull)):
        if not _close((getattr(spec, name),), (want_m3,)):
            raise ObjectLoadError(
                f"{name} {getattr(spec, name):g} is not the mesh's ({want_m3:g})",
                subject=spec.object_id,
                hint=hint,
            )


@lru_cache(maxsize=256)
def _mesh_geometry(path: str, scale: Vec3, sha256: str) -> tuple[Vec3, Vec3, Vec3, float, float]:
    """What importing the OBJ at ``scale`` gives (onboard.objects.catalogue): bbox half
    extents, bbox centre and file origin in the body frame, volume and hull volume.
    Cached per file content (``sha256``) and scale."""
    from onboard.objects.mesh import mesh_volume, parse_obj

    mv = mesh_volume(path, scale)
    mesh = parse_obj(path)
    used = mesh.vertices[np.unique(mesh.triangles)] * np.asarray(scale)
    lo, hi = used.min(axis=0), used.max(axis=0)
    centroid = np.asarray(mv.centroid_m)
    return (
        vec3((hi - lo) / 2.0),
        vec3((hi + lo) / 2.0 - centroid),
        vec3(-centroid),
        mv.volume_m3,
        mv.hull_volume_m3,
    )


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
