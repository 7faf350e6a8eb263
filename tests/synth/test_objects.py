"""Demo objects: mesh building, models_info (diameter, box, symmetries), PLY round trip, stable poses."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from hipose_bop.data.bop import load_mesh
from hipose_bop.synth.objects import (
    DEMO_OBJECTS,
    DemoObjectSpec,
    asset_path,
    model_to_info,
    model_to_ply,
    model_to_procedural_texture,
    model_to_stable_poses,
    procedural_colors,
    spec_to_model,
    symmetry_residual_mm,
    vertices_to_diameter_mm,
)


def _spec(name: str) -> tuple[int, DemoObjectSpec]:
    for i, spec in enumerate(DEMO_OBJECTS):
        if spec.name == name:
            return i + 1, spec
    raise KeyError(name)


@pytest.fixture(scope="module")
def models():
    return {name: spec_to_model(*_spec(name)) for name in ("jenga_block", "cylinder", "duck", "mug")}


def test_asset_is_the_real_lmo_can(test_data_dir):
    asset = asset_path("lmo_obj_000005_can.ply").read_bytes()
    real = (test_data_dir / "lmo_real_frame/lmo/models_eval/obj_000005.ply").read_bytes()
    assert hashlib.sha256(asset).hexdigest() == "99ef7a9ce073150700c8162ace799782c0a25e62af9c0be30d62e3c2ff1a077c"
    assert asset == real


def test_at_least_four_objects_one_symmetric():
    assert len(DEMO_OBJECTS) >= 4
    assert {s.symmetry for s in DEMO_OBJECTS} >= {"none", "box", "revolution_z"}
    assert DEMO_OBJECTS[0].source.startswith("asset:") and "CC BY-SA 4.0" in DEMO_OBJECTS[0].licence


def test_diameter_known_answer_and_brute_force():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float64)
    assert vertices_to_diameter_mm(cube) == pytest.approx(np.sqrt(3.0), abs=1e-12)
    pts = np.random.default_rng(0).normal(size=(300, 3)) * [30.0, 10.0, 5.0]
    assert vertices_to_diameter_mm(pts) == pytest.approx(pdist(pts).max(), abs=1e-9)


def test_diameter_bad_input():
    with pytest.raises(ValueError, match=r"\(V>=2, 3\)"):
        vertices_to_diameter_mm(np.zeros((5, 2)))


def test_models_info_of_built_meshes_matches_brute_force(models):
    for model in models.values():
        v = model.vertices_mm
        assert model.info.diameter_mm == pytest.approx(pdist(v).max(), abs=1e-6)
        np.testing.assert_allclose(model.info.min_xyz_mm, v.min(0), atol=1e-6)
        np.testing.assert_allclose(model.info.size_xyz_mm, v.max(0) - v.min(0), atol=1e-6)
        np.testing.assert_allclose(0.5 * (v.min(0) + v.max(0)), 0.0, atol=1e-4)  # BOP: bbox-centred
        assert 60.0 <= model.info.size_xyz_mm.max() <= 200.0  # realistic object sizes


def test_jenga_box_symmetries_map_vertices_onto_themselves(models):
    model = models["jenga_block"]
    np.testing.assert_allclose(model.info.size_xyz_mm, [150.0, 50.0, 30.0], atol=1e-4)
    assert model.info.symmetries_discrete.shape == (3, 4, 4)
    for S in model.info.symmetries_discrete:
        assert symmetry_residual_mm(model.vertices_mm, S) < 1e-3
    # A 90-degree turn about z is not a symmetry of a 150 x 50 block: the check must fail it.
    quarter = np.eye(4)
    quarter[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    assert symmetry_residual_mm(model.vertices_mm, quarter) > 10.0


def test_cylinder_continuous_symmetry(models):
    model = models["cylinder"]
    (sym,) = model.info.symmetries_continuous
    np.testing.assert_allclose(sym.axis, [0, 0, 1])
    np.testing.assert_allclose(sym.offset_mm, 0.0)
    r = np.linalg.norm(model.vertices_mm[:, :2], axis=1)
    np.testing.assert_allclose(r, 32.0, atol=1e-3)  # every vertex on the same circle: a solid of revolution
    for S in model.info.symmetries_discrete:  # the 180-degree flip about x
        assert symmetry_residual_mm(model.vertices_mm, S) < 1e-2
    # The exported JSON record keeps BOP's field names.
    record = model.info.to_json()
    assert record["symmetries_continuous"] == [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]
    assert len(record["symmetries_discrete"]) == 1 and len(record["symmetries_discrete"][0]) == 16


def test_non_symmetric_objects_have_no_symmetry(models):
    for name in ("duck", "mug"):
        assert not models[name].info.is_symmetric
        assert "symmetries_discrete" not in models[name].info.to_json()


def test_model_dtypes_and_texture_bake(models):
    duck = models["duck"]
    assert duck.vertices_mm.dtype == np.float64 and duck.faces.dtype == np.int64
    assert duck.colors.dtype == np.uint8 and duck.colors.shape == duck.vertices_mm.shape
    np.testing.assert_array_equal(duck.vertices_mm, duck.vertices_mm.astype(np.float32))  # float32-exact
    assert len(np.unique(duck.colors, axis=0)) > 5  # baked texture, not a flat colour
    np.testing.assert_allclose(np.linalg.norm(duck.normals, axis=1), 1.0, atol=1e-5)


def test_ply_round_trip(models, tmp_path):
    model = models["duck"]
    path = tmp_path / "obj_000002.ply"
    model_to_ply(model, path)
    mesh = load_mesh(path)
    np.testing.assert_array_equal(mesh.vertices_mm, model.vertices_mm)
    np.testing.assert_array_equal(mesh.faces, model.faces)
    np.testing.assert_array_equal(mesh.colors, model.colors)
    assert mesh.normals is not None
    assert path.read_bytes()[:3] == b"ply" and not list(tmp_path.glob(".*.tmp"))


def test_stable_poses_rest_on_the_table(models):
    for model in models.values():
        T, p = model_to_stable_poses(model)
        assert T.shape == (len(p), 4, 4) and p.sum() == pytest.approx(1.0)
        pts = np.einsum("pij,vj->pvi", T[:, :3, :3], model.vertices_mm) + T[:, None, :3, 3]
        np.testing.assert_allclose(pts[..., 2].min(axis=1), 0.0, atol=1e-6)  # touching z = 0
        np.testing.assert_allclose(np.linalg.det(T[:, :3, :3]), 1.0, atol=1e-9)
    # A block rests on one of its faces: the height is one of its three sizes.
    T, _ = model_to_stable_poses(models["jenga_block"])
    pts = np.einsum("pij,vj->pvi", T[:, :3, :3], models["jenga_block"].vertices_mm)
    heights = np.ptp(pts[..., 2], axis=1)
    assert all(np.min(np.abs(h - np.array([150.0, 50.0, 30.0]))) < 1e-3 for h in heights)


def test_bad_specs():
    with pytest.raises(ValueError, match="expected 'asset:<file>' or 'pybullet:<path>'"):
        spec_to_model(1, DemoObjectSpec(name="x", source="http://x", origin="", licence=""))
    with pytest.raises(ValueError, match="not found in pybullet_data"):
        spec_to_model(1, DemoObjectSpec(name="x", source="pybullet:nope.obj", origin="", licence=""))
    with pytest.raises(ValueError, match="cyclic permutation"):
        spec_to_model(1, DemoObjectSpec(name="x", source="pybullet:jenga/jenga.obj", origin="", licence="",
                                        axes=(1, 0, 2)))
    with pytest.raises(ValueError, match="symmetry"):
        model_to_info(1, np.zeros((4, 3)) + np.arange(4)[:, None], symmetry="mirror")


@pytest.mark.parametrize("name", ["jenga_block", "cylinder", "duck"])
def test_procedural_texture(models, name):
    obj_id, spec = _spec(name)
    base = models[name]
    tex = model_to_procedural_texture(base, spec.symmetry, seed=7, max_edge_mm=5.0)
    edges = tex.vertices_mm[tex.faces[:, [0, 1, 2]]] - tex.vertices_mm[tex.faces[:, [1, 2, 0]]]
    assert np.linalg.norm(edges, axis=2).max() <= 5.0 + 1e-4  # subdivided to the requested edge length
    assert len(tex.vertices_mm) > len(base.vertices_mm) and tex.colors.shape == tex.vertices_mm.shape
    # Midpoints only: the box, the diameter and the symmetries of models_info are unchanged.
    assert tex.info.diameter_mm == pytest.approx(base.info.diameter_mm, rel=1e-9)
    np.testing.assert_allclose(tex.info.size_xyz_mm, base.info.size_xyz_mm, atol=1e-4)
    np.testing.assert_array_equal(tex.info.symmetries_discrete, base.info.symmetries_discrete)
    assert len(np.unique(tex.colors, axis=0)) > 50  # a pattern, not a flat paint
    again = model_to_procedural_texture(base, spec.symmetry, seed=7, max_edge_mm=5.0)
    np.testing.assert_array_equal(again.colors, tex.colors)  # deterministic in the seed
    other = model_to_procedural_texture(base, spec.symmetry, seed=8, max_edge_mm=5.0)
    assert not np.array_equal(other.colors, tex.colors)
    # The colour field respects the declared symmetries, so they stay visual symmetries too.
    for S in tex.info.symmetries_discrete:
        moved = tex.vertices_mm @ S[:3, :3].T + S[:3, 3]
        colors_moved = procedural_colors(moved, spec.symmetry, 7).astype(int)
        diff = colors_moved - procedural_colors(tex.vertices_mm, spec.symmetry, 7)
        assert np.abs(diff).max() <= 1
        assert symmetry_residual_mm(tex.vertices_mm, S, tex.faces) < 1e-3 * tex.info.diameter_mm  # as validated


def test_procedural_colors_bad_input():
    with pytest.raises(ValueError, match="vertices_mm"):
        procedural_colors(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="symmetry"):
        procedural_colors(np.ones((4, 3)), symmetry="cone")
