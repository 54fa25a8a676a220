"""Tests of the object catalogue (onboard/objects/): ids, determinism, volumes and
masses, bad input, and body placement in PyBullet."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from onboard.errors import ConfigError, ObjectLoadError
from onboard.objects import (
    DENSITY_KG_M3,
    NAMED_MESHES,
    ObjectSpec,
    ShapeCache,
    bbox_for_orientation,
    build_body,
    catalogue,
    check_fits_arena,
    complex_catalogue,
    import_obj,
    mesh_volume,
    primitive_catalogue,
)

UNIT_CUBE_OBJ = """\
# unit cube, quads, outward normals, texture/normal index forms mixed
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
vt 0 0
vn 0 0 1
f 1/1 4/1 3/1 2/1
f 5//1 6//1 7//1 8//1
f 1/1/1 2/1/1 6/1/1 5/1/1
f 2 3 7 6
f -5 -1 -2 -6
f 4 1 5 8
"""

# Tetrahedron with vertices 0, e_x, e_y, e_z scaled by 2 and 3: volume 2*3*4/6.
TETRAHEDRON_OBJ = """\
v 0 0 0
v 2 0 0
v 0 3 0
v 0 0 4
f 1 3 2
f 1 2 4
f 1 4 3
f 2 3 4
"""

# The unit cube without its top face: open, so the volume comes from the hull.
OPEN_BOX_OBJ = "\n".join(UNIT_CUBE_OBJ.splitlines()[:-5] + UNIT_CUBE_OBJ.splitlines()[-4:])

FLAT_OBJ = """\
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
f 1 2 3 4
f 4 3 2 1
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


# ---------------------------------------------------------------- ids and determinism


def test_primitive_ids_are_unique_and_the_same_for_the_same_seed():
    first = primitive_catalogue(40, seed=3)
    again = primitive_catalogue(40, seed=3)
    ids = [s.object_id for s in first]
    assert len(set(ids)) == len(ids)
    assert first == again
    assert ids[:4] == ["prim-box-0000", "prim-sphere-0000", "prim-box-0001", "prim-sphere-0001"]


def test_primitive_catalogue_is_a_prefix_of_any_larger_one():
    assert primitive_catalogue(7, seed=11) == primitive_catalogue(30, seed=11)[:7]


def test_another_seed_gives_other_primitives_under_the_same_ids_and_other_digests():
    a, b = primitive_catalogue(6, seed=0), primitive_catalogue(6, seed=1)
    assert [s.object_id for s in a] == [s.object_id for s in b]
    assert all(x.half_extents_m != y.half_extents_m for x, y in zip(a[::2], b[::2], strict=True))
    assert all(x.digest() != y.digest() for x, y in zip(a, b, strict=True))


def test_primitive_set_is_half_boxes_half_spheres():
    kinds = [s.kind for s in primitive_catalogue(50, seed=0)]
    assert kinds.count("box") == 25 and kinds.count("sphere") == 25


def test_primitive_sizes_span_a_light_and_a_heavy_object_within_the_documented_ranges():
    specs = primitive_catalogue(100, seed=0)
    masses = [s.mass_kg for s in specs]
    assert min(masses) < 0.1 and max(masses) > 1.0
    for s in specs:
        if s.kind == "box":
            assert all(0.01 <= h <= 0.125 for h in s.half_extents_m)
        else:
            assert 0.015 <= s.radius_m <= 0.12


def test_complex_catalogue_lists_named_meshes_first_then_seeded_random_urdfs():
    specs = complex_catalogue(len(NAMED_MESHES) + 5, seed=0)
    ids = [s.object_id for s in specs]
    assert ids[: len(NAMED_MESHES)] == [m.object_id for m in NAMED_MESHES]
    assert all(i.startswith("rand-") for i in ids[len(NAMED_MESHES) :])
    assert ids == [s.object_id for s in complex_catalogue(len(NAMED_MESHES) + 5, seed=0)]
    other = [s.object_id for s in complex_catalogue(len(NAMED_MESHES) + 5, seed=1)]
    assert other[len(NAMED_MESHES) :] != ids[len(NAMED_MESHES) :]


def test_random_urdf_scale_is_parsed_from_its_urdf():
    spec = next(s for s in complex_catalogue(len(NAMED_MESHES) + 1, seed=0) if s.kind == "mesh"
                and s.object_id.startswith("rand-"))  # fmt: skip
    assert spec.mesh_scale == (0.015, 0.015, 0.015)
    assert Path(spec.mesh_path).is_absolute() and Path(spec.mesh_path).exists()


def test_combined_set_is_primitives_then_complex_with_unique_ids():
    specs = catalogue("combined", 20, seed=0)
    ids = [s.object_id for s in specs]
    assert len(set(ids)) == 20
    assert specs[:10] == primitive_catalogue(10, seed=0)
    assert specs[10:] == complex_catalogue(10, seed=0)


def test_unknown_set_name_raises_config_error_naming_the_valid_sets():
    with pytest.raises(ConfigError) as err:
        catalogue("kit", 5, seed=0)
    assert err.value.subject == "kit"
    assert "primitive" in err.value.hint and "combined" in err.value.hint


def test_asking_for_more_complex_objects_than_exist_raises_config_error():
    with pytest.raises(ConfigError):
        complex_catalogue(5000, seed=0)


# ---------------------------------------------------------------- volumes and masses


def test_unit_cube_obj_volume_is_exactly_one_by_signed_tetrahedra(tmp_path):
    mv = mesh_volume(write(tmp_path, "cube.obj", UNIT_CUBE_OBJ))
    assert mv.method == "mesh" and mv.closed
    assert mv.volume_m3 == pytest.approx(1.0, abs=1e-12)
    assert mv.centroid_m == pytest.approx((0.5, 0.5, 0.5))


def test_tetrahedron_volume_is_exact_and_scales_with_the_product_of_scales(tmp_path):
    path = write(tmp_path, "tet.obj", TETRAHEDRON_OBJ)
    assert mesh_volume(path).volume_m3 == pytest.approx(4.0, abs=1e-12)
    assert mesh_volume(path, (0.1, 0.2, 0.5)).volume_m3 == pytest.approx(0.04, abs=1e-12)


def test_inside_out_closed_mesh_has_the_same_volume(tmp_path):
    flipped = "\n".join(
        " ".join([line.split()[0], *reversed(line.split()[1:])]) if line.startswith("f") else line
        for line in TETRAHEDRON_OBJ.splitlines()
    )
    mv = mesh_volume(write(tmp_path, "inside_out.obj", flipped))
    assert mv.method == "mesh" and mv.volume_m3 == pytest.approx(4.0)


def test_open_mesh_falls_back_to_the_convex_hull_volume(tmp_path):
    mv = mesh_volume(write(tmp_path, "open.obj", OPEN_BOX_OBJ))
    assert not mv.closed
    assert mv.method == "convex_hull"
    assert mv.volume_m3 == pytest.approx(1.0)


def test_duplicated_shell_cannot_exceed_its_hull_and_falls_back(tmp_path):
    lines = UNIT_CUBE_OBJ.splitlines()
    faces = [line for line in lines if line.startswith("f ")]
    mv = mesh_volume(write(tmp_path, "double.obj", "\n".join(lines + faces)))
    assert mv.method == "convex_hull" and mv.volume_m3 == pytest.approx(1.0)


def test_mass_is_volume_times_200_kg_per_m3_for_every_kind(tmp_path):
    specs = primitive_catalogue(10, seed=0) + complex_catalogue(len(NAMED_MESHES), seed=0)
    specs.append(import_obj(write(tmp_path, "cube.obj", UNIT_CUBE_OBJ), scale=0.1))
    assert DENSITY_KG_M3 == 200.0
    for s in specs:
        assert s.mass_kg == pytest.approx(200.0 * s.volume_m3, rel=1e-12)
    box = next(s for s in specs if s.kind == "box")
    assert box.volume_m3 == pytest.approx(8 * math.prod(box.half_extents_m))
    assert specs[-1].mass_kg == pytest.approx(0.2)


def test_imported_obj_gets_a_stable_content_based_id_and_its_bbox(tmp_path):
    path = write(tmp_path, "My Cube.obj", UNIT_CUBE_OBJ)
    a, b = import_obj(path, scale=0.1), import_obj(path, scale=0.1)
    assert a == b
    assert a.object_id.startswith("user-my_cube-") and a.object_id.endswith("-s0.1")
    assert import_obj(path).object_id == a.object_id.removesuffix("-s0.1")
    assert a.set_name == "user" and a.kind == "mesh"
    assert a.bbox_half_extents_m == pytest.approx((0.05, 0.05, 0.05))
    assert a.bbox_center_m == pytest.approx((0, 0, 0), abs=1e-12)
    assert import_obj(path, object_id="crate").object_id == "crate"


def test_spec_round_trips_through_json():
    for spec in primitive_catalogue(2, seed=0) + complex_catalogue(2, seed=0):
        again = ObjectSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
        assert again == spec and again.digest() == spec.digest()


def test_from_dict_rejects_unknown_and_missing_fields():
    d = primitive_catalogue(1, seed=0)[0].to_dict()
    with pytest.raises(ObjectLoadError):
        ObjectSpec.from_dict({**d, "colour": "red"})
    del d["mass_kg"]
    with pytest.raises(ObjectLoadError):
        ObjectSpec.from_dict(d)


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("no_faces.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
        ("bad_vertex.obj", "v 0 zero 0\nf 1 1 1\n"),
        ("bad_index.obj", TETRAHEDRON_OBJ + "f 1 2 9\n"),
        ("two_vertex_face.obj", TETRAHEDRON_OBJ + "f 1 2\n"),
        ("nan.obj", "v nan 0 0\n" + TETRAHEDRON_OBJ),
        ("flat.obj", FLAT_OBJ),
        ("binary.obj", "\x00\x01\x02garbage"),
    ],
)
def test_bad_obj_raises_object_load_error_naming_the_path(tmp_path, name, text):
    path = write(tmp_path, name, text)
    with pytest.raises(ObjectLoadError) as err:
        import_obj(path)
    assert err.value.subject == str(path)
    assert err.value.hint


def test_missing_and_directory_paths_raise_object_load_error(tmp_path):
    for path in (tmp_path / "absent.obj", tmp_path):
        with pytest.raises(ObjectLoadError) as err:
            import_obj(path)
        assert err.value.subject == str(path)


@pytest.mark.parametrize("scale", [0.0, -1.0, (1.0, 0.0, 1.0), float("nan")])
def test_non_positive_scale_raises_object_load_error(tmp_path, scale):
    path = write(tmp_path, "cube.obj", UNIT_CUBE_OBJ)
    with pytest.raises(ObjectLoadError) as err:
        import_obj(path, scale=scale)
    assert err.value.subject == str(path)


def test_object_larger_than_the_arena_raises_with_its_id(tmp_path):
    big = import_obj(write(tmp_path, "cube.obj", UNIT_CUBE_OBJ), scale=2.0)  # 2 m cube
    check_fits_arena(big, arena_half_size_m=2.0, margin_m=0.03)
    with pytest.raises(ObjectLoadError) as err:
        check_fits_arena(big, arena_half_size_m=1.5, margin_m=0.03)
    assert err.value.subject == big.object_id


# ---------------------------------------------------------------- PyBullet bodies


def aabb_center_and_half(client: int, body: int) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = (np.asarray(v) for v in p.getAABB(body, physicsClientId=client))
    return (lo + hi) / 2, (hi - lo) / 2


ROTATED = p.getQuaternionFromEuler([0.3, 1.1, -0.7])
FACE_DOWN = p.getQuaternionFromEuler([math.pi / 2, 0.0, 0.0])


@pytest.mark.parametrize("orientation", [(0, 0, 0, 1), FACE_DOWN, ROTATED])
def test_build_body_puts_the_bbox_centre_where_asked(client, tmp_path, orientation):
    # An off-centre mesh (origin at a corner) exercises the bbox-centre offset.
    corner_box = import_obj(write(tmp_path, "cube.obj", UNIT_CUBE_OBJ), scale=(0.2, 0.1, 0.05))
    assert corner_box.mesh_offset_m == pytest.approx((-0.1, -0.05, -0.025))
    duck = complex_catalogue(1, seed=0)[0]
    box = primitive_catalogue(1, seed=0)[0]
    target = np.array([0.4, -0.3, 0.2])
    for spec in (corner_box, duck, box):
        body = build_body(client, spec, target, orientation)
        centre, half = aabb_center_and_half(client, body)
        assert centre == pytest.approx(target, abs=1e-6)
        # PyBullet pads mesh AABBs by its collision margin (2 mm per local axis).
        pad = 0.0 if spec.kind == "box" else 0.0035
        assert half == pytest.approx(bbox_for_orientation(spec, orientation), abs=pad + 1e-6)
        assert p.getDynamicsInfo(body, -1, physicsClientId=client)[0] == pytest.approx(spec.mass_kg)


def test_face_down_orientation_permutes_the_bbox_half_extents():
    box = primitive_catalogue(1, seed=0)[0]
    hx, hy, hz = box.half_extents_m
    assert bbox_for_orientation(box, FACE_DOWN) == pytest.approx((hx, hz, hy))


def test_build_body_sets_friction_and_reuses_cached_shapes_until_forgotten(client):
    cache = ShapeCache()
    spec = complex_catalogue(1, seed=0)[0]
    build_body(client, spec, (0, 0, 1), shapes=cache)
    second = build_body(client, spec, (1, 0, 1), shapes=cache)
    assert len(cache) == 1
    assert p.getDynamicsInfo(second, -1, physicsClientId=client)[1] == pytest.approx(
        spec.lateral_friction
    )
    # resetSimulation destroys shapes and renumbers new ones from 0: forget, rebuild.
    p.resetSimulation(physicsClientId=client)
    cache.forget(client)
    assert len(cache) == 0
    body = build_body(client, spec, (0, 0, 1), shapes=cache)
    centre, _ = aabb_center_and_half(client, body)
    assert centre == pytest.approx((0, 0, 1), abs=1e-6)


@pytest.mark.slow
def test_every_complex_catalogue_entry_loads_in_pybullet_with_sensible_size(client):
    specs = complex_catalogue(None, seed=0)  # ~10 s: parses all 1000 random_urdfs
    assert len(specs) == len(NAMED_MESHES) + 995
    for spec in specs:
        assert spec.mass_kg > 0
        assert 0.005 <= 2 * max(spec.bbox_half_extents_m) < 0.5, spec.object_id
        body = build_body(client, spec, (0, 0, 1))
        _, half = aabb_center_and_half(client, body)
        assert 2 * half.max() < 0.5, spec.object_id


def test_a_mesh_resting_on_the_floor_settles_at_its_bbox_height(client):
    # The cube mesh (origin at its centre) must rest with its bbox on the plane.
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    p.createMultiBody(0, plane, physicsClientId=client)
    cube = next(
        s for s in complex_catalogue(len(NAMED_MESHES), seed=0) if s.object_id == "mesh-cube"
    )
    body = build_body(client, cube, (0, 0, cube.bbox_half_extents_m[2] + 0.01))
    for _ in range(240):
        p.stepSimulation(physicsClientId=client)
    centre, _ = aabb_center_and_half(client, body)
    assert centre[2] == pytest.approx(cube.bbox_half_extents_m[2], abs=0.004)


def test_from_dict_re_roots_a_pybullet_data_mesh_recorded_on_another_machine():
    spec = complex_catalogue(1, seed=0)[0]
    d = spec.to_dict()
    d["mesh_path"] = "/elsewhere/site-packages/pybullet_data/duck_vhacd.obj"
    assert ObjectSpec.from_dict(d) == spec
