"""Tests of gqjax.geometry.surface: mesh preparation, projection, normals, inside test, SDF."""

import numpy as np
import pytest
import trimesh

import jax
import jax.numpy as jnp

from gqjax.geometry import surface as S


def _open_cylinder():
    """A cylinder with its top cap removed: not watertight."""
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.08, sections=24)
    top = cyl.face_normals[:, 2] > 0.99
    open_mesh = trimesh.Trimesh(cyl.vertices, cyl.faces[~top], process=True)
    assert not open_mesh.is_watertight
    return open_mesh


def _brute_distance(mesh, points):
    """Exact distance to a mesh by trimesh's per-triangle closest point over all faces."""
    tri = np.asarray(mesh.triangles)
    out = []
    for p in np.asarray(points):
        cp = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), 0))
        out.append(np.min(np.linalg.norm(cp - p, axis=1)))
    return np.asarray(out)


@pytest.fixture(scope="module")
def box():
    return S.prepare_surface(trimesh.creation.box(extents=(0.06, 0.04, 0.08)))


@pytest.fixture(scope="module")
def sphere():
    return S.prepare_surface(trimesh.creation.icosphere(subdivisions=2, radius=0.03))


def test_prepare_box_normals_point_inward_and_flat_faces_keep_face_normals(box):
    surf = box.surface
    cen = (surf.a + surf.b + surf.c) / 3.0
    inward = jnp.sum(surf.face_normals * (surf.center - cen), axis=-1)
    assert bool(jnp.all(inward > 0))
    # 90-degree creases are not smoothed: every corner normal is its face normal.
    np.testing.assert_allclose(np.asarray(surf.corner_normals),
                               np.repeat(np.asarray(surf.face_normals)[:, None], 3, 1), atol=1e-12)
    assert float(surf.size) == pytest.approx(np.linalg.norm([0.03, 0.02, 0.04]), rel=1e-12)
    assert box.watertight


def test_sphere_normals_are_smooth_and_nearly_radial(sphere):
    pts, faces = sphere.sample(200, seed=3)
    pr = S.project_points(sphere.surface, jnp.asarray(pts))
    radial = -pts / np.linalg.norm(pts, axis=1, keepdims=True)
    cos = np.sum(np.asarray(pr.normal) * radial, axis=1)
    # Interpolated normals track the true sphere normal much better than the
    # faceted ones do.
    fcos = np.sum(np.asarray(sphere.surface.face_normals)[faces] * radial, axis=1)
    assert cos.min() > 0.999
    assert np.mean(1 - cos) < 0.5 * np.mean(1 - fcos)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(pr.normal), axis=1), 1.0, atol=1e-12)


def test_projection_matches_brute_force_distance(sphere, box):
    rng = np.random.default_rng(0)
    for pm in (sphere, box, S.prepare_surface(_open_cylinder())):
        pts, _ = pm.sample(40, seed=1)
        q = pts + rng.normal(scale=0.2 * pm.size, size=pts.shape)
        pr = S.project_points(pm.surface, jnp.asarray(q))
        ref = _brute_distance(pm.mesh, q)
        np.testing.assert_allclose(np.asarray(pr.distance), ref, rtol=0, atol=1e-12)
        # The projected point is on the surface and at the reported distance.
        on = _brute_distance(pm.mesh, np.asarray(pr.point))
        assert on.max() < 1e-9 * pm.size
        np.testing.assert_allclose(np.linalg.norm(np.asarray(pr.point) - q, axis=1), ref,
                                   atol=1e-12)


def test_projection_gradients_match_finite_differences(sphere):
    pts, faces = sphere.sample(6, seed=5)
    # Slightly off the surface, along the face normal: inside the face's region.
    x = pts - 0.05 * sphere.size * np.asarray(sphere.surface.face_normals)[faces]
    r = jnp.asarray(np.random.default_rng(1).normal(size=3))

    def f(y):
        p = S.project(sphere.surface, y)
        return p.normal @ r + 5.0 * (p.point @ r) / sphere.size + p.distance / sphere.size

    h = 1e-6 * sphere.size
    for xi in jnp.asarray(x):
        g = np.asarray(jax.grad(f)(xi))
        fd = np.array([(f(xi + h * e) - f(xi - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


def test_normal_turns_around_a_crease_edge(box):
    # A point beyond a convex 90-degree edge projects onto the edge; the
    # normal there is the offset direction, turning continuously from one
    # face's normal to the other's as the point travels around the edge.
    p_edge = np.array([0.03, 0.0, 0.04])
    normals = []
    for ang in np.linspace(0.0, np.pi / 2, 7)[1:-1]:
        x = p_edge + 0.004 * np.array([np.cos(ang), 0.0, np.sin(ang)])
        pr = S.project(box.surface, jnp.asarray(x))
        np.testing.assert_allclose(np.asarray(pr.point), p_edge, atol=1e-12)
        np.testing.assert_allclose(np.asarray(pr.normal), -(x - p_edge) / 0.004, atol=1e-12)
        normals.append(np.asarray(pr.normal))
        # Exact derivative: the point slides along the edge only.
        Jm = np.asarray(jax.jacobian(lambda y: S.project(box.surface, y).point)(jnp.asarray(x)))
        np.testing.assert_allclose(Jm, np.diag([0.0, 1.0, 0.0]), atol=1e-12)
    # Inside a face the normal is the face's.
    pr = S.project(box.surface, jnp.asarray([0.035, 0.0, 0.0]))
    np.testing.assert_allclose(np.asarray(pr.normal), [-1.0, 0.0, 0.0], atol=1e-12)
    # Offset points sit at the requested distance, outside.
    xo = S.offset_point(box.surface, jnp.asarray([0.0, 0.0, 0.0395]), 0.002)
    np.testing.assert_allclose(np.asarray(xo), [0.0, 0.0, 0.042], atol=1e-12)


def test_forbidden_faces_are_never_projected_onto(box):
    mesh = trimesh.creation.box(extents=(0.06, 0.04, 0.08))
    top = np.nonzero(mesh.face_normals[:, 2] > 0.99)[0]
    pm = S.prepare_surface(mesh, forbidden_faces=top)
    x = jnp.asarray([[0.0, 0.0, 0.06], [0.01, 0.005, 0.045]])
    pr = S.project_points(pm.surface, x)
    assert not np.isin(pm.face_index[np.asarray(pr.face)], top).any()
    # Without the restriction both points land on the top face.
    pr0 = S.project_points(box.surface, x)
    assert np.isin(box.face_index[np.asarray(pr0.face)], top).all()
    with pytest.raises(ValueError, match="every face is forbidden"):
        S.prepare_surface(mesh, forbidden_faces=np.ones(len(mesh.faces), bool))
    with pytest.raises(ValueError, match="shape"):
        S.prepare_surface(mesh, forbidden_faces=np.ones(3, bool))


def test_winding_number_inside_test_closed_and_open(sphere):
    inside = jnp.asarray([[0.0, 0.0, 0.0], [0.01, -0.01, 0.005]])
    outside = jnp.asarray([[0.05, 0.0, 0.0], [0.0, 0.04, 0.03]])
    w = jax.vmap(lambda x: S.winding_number(sphere.surface, x))
    np.testing.assert_allclose(np.asarray(w(inside)), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(w(outside)), 0.0, atol=1e-9)
    op = S.prepare_surface(_open_cylinder())
    wo = jax.vmap(lambda x: S.winding_number(op.surface, x))
    # Deep inside an open container the winding number stays above 1/2;
    # above the missing cap it is between 0 and 1/2.
    vin = np.asarray(wo(jnp.asarray([[0.0, 0.0, -0.02], [0.015, 0.0, 0.0]])))
    vout = np.asarray(wo(jnp.asarray([[0.0, 0.0, 0.06], [0.06, 0.0, 0.0]])))
    assert (vin > S.INSIDE_WINDING).all() and (vout < S.INSIDE_WINDING).all()


def test_open_mesh_is_oriented_outward_and_prepared():
    pm = S.prepare_surface(_open_cylinder())
    assert not pm.watertight
    cen = np.asarray((pm.surface.a + pm.surface.b + pm.surface.c) / 3.0)
    side = np.abs(cen[:, 2]) < 0.039
    radial = -cen[side] * np.array([1.0, 1.0, 0.0])
    assert (np.sum(np.asarray(pm.surface.face_normals)[side] * radial, axis=1) > 0).all()


def test_real_open_meshes_prepare(object_meshes, tmp_path):
    for name in ("bottle", "can"):
        path = tmp_path / f"{name}.stl"            # through the file loader, as users do
        object_meshes[name].export(path)
        pm = S.prepare_surface(path)
        assert not pm.watertight
        pts, _ = pm.sample(30, seed=0)
        pr = S.project_points(pm.surface, jnp.asarray(pts))
        assert float(jnp.max(pr.distance)) < 1e-9 * pm.size


def test_degenerate_faces_are_dropped(object_meshes):
    mesh = object_meshes["cereal"]
    pm = S.prepare_surface(mesh)
    assert len(pm.face_index) < len(mesh.faces)
    assert (mesh.area_faces[pm.face_index] > 0).all()


def test_sdf_grid_sign_and_magnitude(sphere):
    grid = S.build_sdf_grid(sphere, resolution=24)
    assert grid.values.shape == (24, 24, 24)
    rng = np.random.default_rng(4)
    # Near the surface (where the penetration penalty acts) the grid is
    # accurate to a fraction of a cell; deep inside, the distance's kink at
    # the medial axis is smoothed over one cell.
    pts, _ = sphere.sample(100, seed=2)
    x = pts * rng.uniform(0.7, 1.3, size=(100, 1))
    phi = np.asarray(jax.vmap(lambda y: S.sdf(grid, y))(jnp.asarray(x)))
    inside = np.asarray(jax.vmap(lambda y: S.winding_number(sphere.surface, y))(jnp.asarray(x))) > 0.5
    exact = np.where(inside, -1.0, 1.0) * _brute_distance(sphere.mesh, x)
    cell = float(np.max(np.asarray(grid.spacing)))
    assert np.abs(phi - exact).max() < 0.25 * cell
    assert (np.sign(phi) == np.sign(exact))[np.abs(exact) > 0.25 * cell].all()
    deep = np.asarray(S.sdf(grid, jnp.zeros(3)))
    assert deep == pytest.approx(-0.0295, abs=cell)
    far = jnp.asarray([0.5, 0.0, 0.0])                  # outside the grid box
    assert float(S.sdf(grid, far)) == pytest.approx(0.47, abs=0.5 * cell)
    g = np.asarray(jax.grad(lambda y: S.sdf(grid, y))(jnp.asarray([0.02, 0.0, 0.0])))
    assert g[0] > 0.9 and np.linalg.norm(g) < 1.1


def test_signed_distance_is_exact_where_the_grid_is_not(box):
    # The box's SDF has a ridge inside along every edge; the grid's trilinear
    # interpolation misses depth there, the exact distance does not.
    rng = np.random.default_rng(5)
    x = rng.uniform(-1.2, 1.2, size=(200, 3)) * np.array([0.03, 0.02, 0.04])
    sd = np.asarray(jax.vmap(lambda y: S.signed_distance(box.surface, y))(jnp.asarray(x)))
    # The box's signed distance in closed form (trimesh's own is off by up
    # to 2e-7 m here).
    q = np.abs(x) - np.array([0.03, 0.02, 0.04])
    exact = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    np.testing.assert_allclose(sd, exact, atol=1e-12)
    grid = S.build_sdf_grid(box, resolution=12)
    edge = jnp.asarray([0.027, 0.017, 0.0])              # 3 mm inside two faces
    assert float(S.signed_distance(box.surface, edge)) == pytest.approx(-0.003, abs=1e-12)
    assert float(S.sdf(grid, edge)) > -0.003 + 1e-4


def test_device_sampling_is_on_allowed_faces(box):
    mesh = trimesh.creation.box(extents=(0.06, 0.04, 0.08))
    top = mesh.face_normals[:, 2] > 0.99
    pm = S.prepare_surface(mesh, forbidden_faces=top, pad_faces_to=32)
    pts, nrm, faces = S.sample_surface(pm.surface, jax.random.PRNGKey(0), 300)
    assert pts.shape == (300, 3) and int(jnp.max(faces)) < len(pm.face_index)
    assert not top[pm.face_index[np.asarray(faces)]].any()
    assert _brute_distance(pm.mesh, np.asarray(pts)).max() < 1e-9 * pm.size
    # Padding faces never attract a projection.
    pr = S.project_points(pm.surface, pts)
    assert int(jnp.max(pr.face)) < len(pm.face_index)


def test_float32_follows_dtype():
    pm = S.prepare_surface(trimesh.creation.icosphere(subdivisions=1, radius=0.03),
                           dtype=np.float32)
    pr = S.project(pm.surface, jnp.asarray([0.04, 0.0, 0.0], jnp.float32))
    assert pr.point.dtype == jnp.float32 and pr.normal.dtype == jnp.float32
    assert float(pr.distance) == pytest.approx(0.01, abs=2e-3)


def test_bad_meshes_raise():
    with pytest.raises(ValueError):
        S.as_prepared(42)
    with pytest.raises(FileNotFoundError):
        S.prepare_surface("/nonexistent/mesh.stl")
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], faces=[[0, 1, 2]],
                           process=False)
    with pytest.raises(ValueError, match="degenerate"):
        S.prepare_surface(flat)


def test_builtin_objects():
    for name in S.BUILTIN_OBJECTS:
        mesh = S.builtin_object(name)
        assert mesh.is_watertight == (name != "open_cylinder")
        # Sized for the built-in hands: a few centimetres, centred at the origin.
        ext = np.ptp(np.asarray(mesh.vertices), axis=0)
        assert (ext > 0.02).all() and (ext < 0.12).all()
        np.testing.assert_allclose(np.asarray(mesh.vertices).mean(axis=0), 0.0, atol=0.02)
    with pytest.raises(ValueError, match="unknown built-in object"):
        S.builtin_object("teapot")
