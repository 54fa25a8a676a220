"""The object catalogue: what an object is, how heavy it is, and how it becomes a body.

This package owns the concept *object* for both packages: the dataset generator
(sim_hw) and the onboard physics imagination build every pushed object from an
:class:`ObjectSpec` made here, with :func:`build_body`. It implements the object sets
of thesis §4.3 ("Description of Dataset Generation and Format"). One module per concept:

- :mod:`~onboard.objects.spec` — :class:`ObjectSpec`, its validation and JSON form, the
  density (mass is volume × 200 kg/m³) and friction every object gets;
- :mod:`~onboard.objects.bbox` — the bounding box in an orientation, arena fit;
- :mod:`~onboard.objects.mesh` — OBJ parsing, mesh volume and centre of mass;
- :mod:`~onboard.objects.catalogue` — the primitive, complex, combined and user sets;
- :mod:`~onboard.objects.bodies` — PyBullet bodies and the collision-shape cache.

Frames. The body frame of every object has its origin at the centre of mass and its
axes on the axes of the object's bounding box (the mesh file's axes, scaled). The
bounding box is axis-aligned in that frame and may be offset from the centre of mass
by ``bbox_center_m``; :func:`build_body` places the *bounding-box centre* where asked.
"""

from __future__ import annotations

from onboard.objects.bbox import bbox_for_orientation, check_fits_arena, rotated_half_extents
from onboard.objects.bodies import ShapeCache, build_body
from onboard.objects.catalogue import (
    DEFAULT_PRIMITIVE_COUNT,
    NAMED_MESHES,
    SET_NAMES,
    NamedMesh,
    box_spec,
    catalogue,
    complex_catalogue,
    import_obj,
    primitive_catalogue,
    sphere_spec,
)
from onboard.objects.mesh import MeshVolume, ObjMesh, mesh_volume, parse_obj
from onboard.objects.spec import (
    DEFAULT_LATERAL_FRICTION,
    DENSITY_KG_M3,
    ObjectSpec,
    pybullet_data_path,
)

__all__ = [
    "DEFAULT_LATERAL_FRICTION",
    "DEFAULT_PRIMITIVE_COUNT",
    "DENSITY_KG_M3",
    "NAMED_MESHES",
    "SET_NAMES",
    "MeshVolume",
    "NamedMesh",
    "ObjMesh",
    "ObjectSpec",
    "ShapeCache",
    "bbox_for_orientation",
    "box_spec",
    "build_body",
    "catalogue",
    "check_fits_arena",
    "complex_catalogue",
    "import_obj",
    "mesh_volume",
    "parse_obj",
    "primitive_catalogue",
    "pybullet_data_path",
    "rotated_half_extents",
    "sphere_spec",
]
