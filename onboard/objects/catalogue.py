"""The object sets: which objects there are, with stable ids (thesis §4.3).

- **primitive** — procedural cuboids and spheres (:func:`primitive_catalogue`);
- **complex** — real meshes. The thesis took them from the KIT object database, which
  is not reachable offline; we use the meshes that ship with ``pybullet_data``
  (duck, teddy, mug, bunny, …) followed by a seeded selection of its 1000 procedurally
  generated ``random_urdfs`` (:func:`complex_catalogue`);
- **combined** — both (:func:`catalogue`);
- **user** — any OBJ file (:func:`import_obj`).

Every set is deterministic in its seed and a prefix of itself: object k is the same for
every ``n`` ≥ k+1, so a dataset can grow without redoing objects. A mesh object's mass
comes from the *mesh* volume when it is available, not from the hull
(:func:`~onboard.objects.mesh.mesh_volume`): the mass is a property of the object (a
mug is not a solid cylinder), while the hull is only PyBullet's contact approximation
of a dynamic mesh.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from onboard.errors import ConfigError, ObjectLoadError
from onboard.objects.mesh import mesh_scale, mesh_volume, parse_obj
from onboard.objects.spec import DENSITY_KG_M3, ObjectSpec, Vec3, pybullet_data_path, vec3

__all__ = [
    "DEFAULT_PRIMITIVE_COUNT",
    "NAMED_MESHES",
    "SET_NAMES",
    "NamedMesh",
    "box_spec",
    "catalogue",
    "complex_catalogue",
    "import_obj",
    "primitive_catalogue",
    "sphere_spec",
]

DEFAULT_PRIMITIVE_COUNT = 100
"""Number of primitives :func:`catalogue` makes when asked for ``n=None``."""

SET_NAMES = ("primitive", "complex", "combined")
"""Set names :func:`catalogue` accepts."""

# Primitive size distribution (see primitive_catalogue and docs/objects.md).
_BOX_EDGE_RANGE_M = (0.02, 0.25)
_SPHERE_RADIUS_RANGE_M = (0.015, 0.12)

_RANDOM_URDF_COUNT = 1000
_MIN_RANDOM_EDGE_M = 0.005


# --------------------------------------------------------------------------- mesh objects


def _mesh_spec(
    path: str,
    scale: float | Sequence[float],
    *,
    object_id: str,
    set_name: str,
    source: str,
    density_kg_m3: float = DENSITY_KG_M3,
) -> ObjectSpec:
    s = mesh_scale(scale, path)
    mv = mesh_volume(path, s)
    mesh = parse_obj(path)
    used = mesh.vertices[np.unique(mesh.triangles)] * np.asarray(s)
    lo, hi = used.min(axis=0), used.max(axis=0)
    centroid = np.asarray(mv.centroid_m)
    half = (hi - lo) / 2.0
    if not np.all(half > 0):
        raise ObjectLoadError(
            "volume not computable: the mesh is flat (zero extent along an axis)", subject=path
        )
    return ObjectSpec(
        object_id=object_id,
        set_name=set_name,
        kind="mesh",
        volume_m3=mv.volume_m3,
        mass_kg=mv.volume_m3 * density_kg_m3,
        bbox_half_extents_m=vec3(half),
        bbox_center_m=vec3((hi + lo) / 2.0 - centroid),
        volume_method=mv.method,
        hull_volume_m3=mv.hull_volume_m3,
        density_kg_m3=density_kg_m3,
        mesh_path=path,
        mesh_scale=s,
        mesh_offset_m=vec3(-centroid),
        mesh_sha256=mesh.sha256,
        source=source,
    )


def import_obj(
    path: str | os.PathLike[str],
    *,
    scale: float | Sequence[float] = 1.0,
    object_id: str | None = None,
) -> ObjectSpec:
    """An ObjectSpec (set "user") for any OBJ file; ``scale`` converts file units to m.

    The default id is ``user-<stem>-<sha256[:8] of the file>``, with ``-s<scale>``
    appended when the scale is not 1, so that the same file at the same scale always
    gets the same id and an edited file gets a new one. Raises ObjectLoadError for a
    missing, unreadable or unparseable file, a mesh without faces or volume, or a
    non-positive scale.
    """
    p = os.path.abspath(os.fspath(path))
    s = mesh_scale(scale, p)
    mesh = parse_obj(p)
    if object_id is None:
        stem = re.sub(r"[^a-z0-9_-]+", "_", Path(p).stem.lower()).strip("_") or "mesh"
        object_id = f"user-{stem}-{mesh.sha256[:8]}"
        if s != (1.0, 1.0, 1.0):
            object_id += "-s" + "x".join(dict.fromkeys(f"{x:g}" for x in s))
    return _mesh_spec(p, s, object_id=object_id, set_name="user", source=f"user:{Path(p).name}")


# --------------------------------------------------------------------------- primitives


def box_spec(object_id: str, half: Vec3, source: str = "procedural") -> ObjectSpec:
    """A box of the primitive set (density 200 kg/m³) with half extents ``half``."""
    volume = 8.0 * half[0] * half[1] * half[2]
    return _primitive_spec(object_id, "box", volume, half, source, half_extents_m=half)


def sphere_spec(object_id: str, radius: float, source: str = "procedural") -> ObjectSpec:
    """A sphere of the primitive set (density 200 kg/m³)."""
    volume = 4.0 / 3.0 * math.pi * radius**3
    bbox = (radius, radius, radius)
    return _primitive_spec(object_id, "sphere", volume, bbox, source, radius_m=radius)


def _primitive_spec(
    object_id: str, kind: str, volume_m3: float, bbox_half_m: Vec3, source: str, **shape: Any
) -> ObjectSpec:
    # A primitive's volume is analytic and PyBullet simulates the shape itself (no hull),
    # with the centre of mass at the bbox centre.
    return ObjectSpec(
        object_id=object_id,
        set_name="primitive",
        kind=kind,
        volume_m3=volume_m3,
        mass_kg=volume_m3 * DENSITY_KG_M3,
        bbox_half_extents_m=bbox_half_m,
        bbox_center_m=(0.0, 0.0, 0.0),
        volume_method="analytic",
        hull_volume_m3=volume_m3,
        source=source,
        **shape,
    )


def _log_uniform(rng: np.random.Generator, lo: float, hi: float, size: int | None = None) -> Any:
    return np.exp(rng.uniform(math.log(lo), math.log(hi), size=size))


def primitive_catalogue(n: int, seed: int) -> list[ObjectSpec]:
    """``n`` procedural primitives: boxes and spheres alternately (box first).

    Box edge lengths are drawn independently, log-uniform on [2 cm, 25 cm]; sphere
    radii log-uniform on [1.5 cm, 12 cm]; log-uniform so that every size scale is
    equally represented, from 1.6 g (light, pushable) to 3 kg (far too heavy for one
    150 g e-puck). Ids are ``prim-box-NNNN`` / ``prim-sphere-NNNN`` (NNNN counts per
    kind). Each object draws from its own generator seeded with (seed, kind, number),
    so object k is the same for every n ≥ k+1: the list for n is a prefix of the
    list for any larger n, and a dataset can grow without redoing objects. The id does
    not contain the seed: the manifest records it and :meth:`ObjectSpec.digest`
    distinguishes the same id under another seed.
    """
    if n < 0:
        raise ConfigError(f"number of objects {n} is negative", subject="primitive")
    specs = []
    for index in range(n):
        number = index // 2
        source = f"primitive_catalogue(seed={seed})"
        if index % 2 == 0:
            rng = np.random.default_rng([seed, 0, number])
            edges = _log_uniform(rng, *_BOX_EDGE_RANGE_M, size=3)
            specs.append(box_spec(f"prim-box-{number:04d}", vec3(edges / 2.0), source))
        else:
            rng = np.random.default_rng([seed, 1, number])
            radius = float(_log_uniform(rng, *_SPHERE_RADIUS_RANGE_M))
            specs.append(sphere_spec(f"prim-sphere-{number:04d}", radius, source))
    return specs


# --------------------------------------------------------------------------- complex set


@dataclass(frozen=True)
class NamedMesh:
    """A single-object mesh of pybullet_data with a real-world scale."""

    object_id: str
    relative_path: str  # under pybullet_data
    scale: Vec3
    note: str  # where the scale comes from / what the object is


def _s(x: float) -> Vec3:
    return (x, x, x)


NAMED_MESHES: tuple[NamedMesh, ...] = (
    NamedMesh("mesh-duck", "duck_vhacd.obj", _s(0.05), "rubber duck, scale of duck_vhacd.urdf"),
    NamedMesh("mesh-teddy", "teddy2_VHACD_CHs.obj", _s(0.1), "teddy bear, teddy_vhacd.urdf"),
    NamedMesh("mesh-mug", "objects/mug_col.obj", _s(1.0), "mug, collision mesh of mug.urdf"),
    NamedMesh("mesh-soccerball", "soccerball.obj", _s(0.22), "football, size-5 diameter 22 cm"),
    NamedMesh("mesh-torus", "torus/torus_textured.obj", _s(0.1), "ring, 15 cm across"),
    NamedMesh("mesh-bunny", "bunny.obj", _s(0.1), "Stanford bunny, 20 cm tall"),
    NamedMesh("mesh-sphere-smooth", "sphere_smooth.obj", _s(0.05), "ball, 10 cm diameter"),
    NamedMesh("mesh-cube", "cube.obj", _s(0.05), "5 cm cube, scale of cube_small.urdf"),
    NamedMesh("mesh-stone", "stone.obj", _s(0.4), "stone slab (frustum), 20 cm across"),
    NamedMesh("mesh-domino", "domino/domino.obj", _s(1.0), "domino, domino.urdf"),
    NamedMesh("mesh-jenga", "jenga/jenga.obj", (0.15, 0.05, 0.03), "jenga block, jenga.urdf"),
    NamedMesh("mesh-lego", "lego/lego_vhacd.obj", _s(0.1), "lego brick, lego.urdf"),
    NamedMesh("mesh-toy-cylinder", "toys/cylinder.obj", _s(1.0), "shape-sorter cylinder"),
    NamedMesh("mesh-toy-prism", "toys/prism.obj", _s(1.0), "shape-sorter prism"),
    NamedMesh("mesh-toy-cube", "toys/cube.obj", _s(1.0), "shape-sorter cube"),
    NamedMesh("mesh-cone", "racecar/meshes/cone.obj", _s(1.0), "traffic cone, 17 cm tall"),
)
"""The named meshes of the complex set, in catalogue order. Excluded on purpose:
scenes and ground (plane*, terrain, samurai_monastry, stadium), cloth, static or
container objects (tray, table, shelf, concave_box, shape_sorter) and robot parts."""


def _urdf_mesh_scale(urdf_path: str) -> Vec3:
    """The scale of the collision mesh of a (single-link) URDF, (1, 1, 1) if absent."""
    try:
        root = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ObjectLoadError(f"cannot read URDF ({exc})", subject=urdf_path) from exc
    mesh = root.find(".//collision/geometry/mesh")
    if mesh is None:
        mesh = root.find(".//mesh")
    text = mesh.get("scale") if mesh is not None else None
    if not text:
        return (1.0, 1.0, 1.0)
    values = [float(x) for x in text.split()]
    return mesh_scale(values if len(values) == 3 else values[0], urdf_path)


@cache
def _random_urdf_spec(number: int) -> ObjectSpec:
    base = os.path.join(pybullet_data_path(), "random_urdfs", f"{number:03d}")
    scale = _urdf_mesh_scale(os.path.join(base, f"{number:03d}.urdf"))
    return _mesh_spec(
        os.path.join(base, f"{number:03d}.obj"),
        scale,
        object_id=f"rand-{number:03d}",
        set_name="complex",
        source=f"pybullet_data/random_urdfs/{number:03d}/{number:03d}.obj",
    )


@cache
def _named_spec(named: NamedMesh) -> ObjectSpec:
    return _mesh_spec(
        os.path.join(pybullet_data_path(), named.relative_path),
        named.scale,
        object_id=named.object_id,
        set_name="complex",
        source=f"pybullet_data/{named.relative_path} ({named.note})",
    )


def complex_catalogue(n: int | None, seed: int) -> list[ObjectSpec]:
    """The complex set: the named meshes of :data:`NAMED_MESHES` first, then
    ``random_urdfs`` in a seeded order (a permutation of 000–999 by
    ``default_rng(seed)``) until ``n`` objects; ``None`` means all: 16 + 995 (the
    broken random_urdfs/168 and four flakes thinner than 5 mm are skipped). Building
    the whole set parses ~1000 OBJ files (about 10 s; cached per process).

    The named part does not depend on the seed; ids ``rand-NNN`` name the URDF's
    number, so an id denotes the same mesh whatever the seed, and the list for ``n``
    is a prefix of the list for any larger ``n``.
    """
    n_asked = n
    if n is None:
        n = len(NAMED_MESHES) + _RANDOM_URDF_COUNT
    if n < 0:
        raise ConfigError(f"number of objects {n} is negative", subject="complex")
    if n > len(NAMED_MESHES) + _RANDOM_URDF_COUNT:  # fail before parsing 1000 files
        raise ConfigError(
            f"the complex set has at most {len(NAMED_MESHES) + _RANDOM_URDF_COUNT} objects, "
            f"{n} were asked for",
            subject="complex",
            hint="ask for fewer objects",
        )
    specs = [_named_spec(m) for m in NAMED_MESHES[:n]]
    for number in np.random.default_rng(seed).permutation(_RANDOM_URDF_COUNT):
        if len(specs) >= n:
            break
        spec = _random_urdf_or_none(int(number))
        if spec is not None:
            specs.append(spec)
    if n_asked is not None and len(specs) < n_asked:
        raise ConfigError(
            f"the complex set has {len(specs)} loadable objects, {n_asked} were asked for",
            subject="complex",
            hint=f"ask for at most {len(specs)}",
        )
    return specs


@cache
def _random_urdf_or_none(number: int) -> ObjectSpec | None:
    # Skipped, the same ones on every machine so that the selection stays deterministic:
    # broken files (168.obj has NaN vertices) and flakes thinner than
    # _MIN_RANDOM_EDGE_M (4 of them), which are below PyBullet's contact margins and
    # which an e-puck would drive over rather than push.
    try:
        spec = _random_urdf_spec(number)
    except ObjectLoadError:
        return None
    return spec if 2.0 * min(spec.bbox_half_extents_m) >= _MIN_RANDOM_EDGE_M else None


def catalogue(set_name: str, n: int | None, seed: int) -> list[ObjectSpec]:
    """The object set ``set_name`` ("primitive" | "complex" | "combined"), ``n`` objects.

    ``n=None``: :data:`DEFAULT_PRIMITIVE_COUNT` primitives, the whole complex set.
    "combined" is the union of the other two, as in the thesis: ``ceil(n/2)``
    primitives then ``floor(n/2)`` complex objects (``None``: both defaults), so
    combined(2k) is exactly primitive(k) + complex(k). Ids are unique across the sets.
    """
    if set_name == "primitive":
        return primitive_catalogue(DEFAULT_PRIMITIVE_COUNT if n is None else n, seed)
    if set_name == "complex":
        return complex_catalogue(n, seed)
    if set_name == "combined":
        if n is None:
            return primitive_catalogue(DEFAULT_PRIMITIVE_COUNT, seed) + complex_catalogue(
                None, seed
            )
        if n < 0:
            raise ConfigError(f"number of objects {n} is negative", subject="combined")
        return primitive_catalogue((n + 1) // 2, seed) + complex_catalogue(n // 2, seed)
    raise ConfigError(
        f"unknown object set {set_name!r}",
        subject=str(set_name),
        hint=f"valid sets: {', '.join(SET_NAMES)}",
    )
