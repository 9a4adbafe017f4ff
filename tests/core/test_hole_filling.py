"""Tests of statistical, Laplace and Poisson hole filling (thesis 3.2 - 3.4)."""

import numpy as np
import pytest

from facemorph_addon.holes.reconstruction import (HoleFiller, HoleFillingError, hole_border_edges,
                                          laplace_reconstruction, poisson_reconstruction,
                                          statistical_guide, statistical_poisson_reconstruction,
                                          statistical_reconstruction, unreachable_vertices)
from facemorph_addon.geometry.laplacian import mesh_laplacian
from facemorph_addon.geometry.mesh import unique_edges
from facemorph_addon.models.ppca import fit_ppca


def grid_mesh(size, kind="quad"):
    """Regular ``size`` x ``size`` grid of unit spacing in the xy plane: (vertices, faces).

    ``kind`` is "quad", "triangle" (each quad split along the same diagonal) or
    "mixed" (quads on the left half, triangles on the right, in one (f, 4) array).
    """
    i, j = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    vertices = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=1).astype(float)
    index = i * size + j
    quads = np.stack([index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]], axis=-1)
    quads = quads.reshape(-1, 4)
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    if kind == "quad":
        return vertices, quads
    if kind == "triangle":
        return vertices, triangles
    left = vertices[quads[:, 0], 1] < size // 2
    split = quads[~left]
    padded = np.full((2 * len(split), 4), -1)
    padded[:, :3] = np.concatenate([split[:, [0, 1, 2]], split[:, [0, 2, 3]]])
    return vertices, np.concatenate([quads[left], padded])


def disc(vertices, centre, radius):
    """Vertices within ``radius`` of ``centre`` in the xy plane."""
    return np.linalg.norm(vertices[:, :2] - np.asarray(centre, dtype=float), axis=1) < radius


def tilt(vertices):
    """Map the xy plane onto a tilted plane in 3D (an affine map keeps harmonic functions)."""
    matrix = np.array([[1.0, 0.2, 0.3], [-0.1, 0.9, -0.4], [0.0, 0.0, 1.0]])
    return vertices @ matrix.T + np.array([5.0, -2.0, 1.0])


def bumps(vertices, rng, count):
    """``count`` smooth random fields on a grid, shape (count, n, 3): Gaussian bumps in 3D."""
    size = vertices[:, :2].max()
    fields = []
    for _ in range(count):
        centre = rng.uniform(0, size, 2)
        width = rng.uniform(0.15, 0.4) * size
        profile = np.exp(-np.sum((vertices[:, :2] - centre) ** 2, axis=1) / (2 * width ** 2))
        fields.append(profile[:, None] * rng.standard_normal(3))
    return np.stack(fields)


@pytest.fixture(scope="module")
def span():
    """A 20x20 quad grid, 4 smooth deformation modes, 40 training faces and a model."""
    rng = np.random.default_rng(7)
    vertices, faces = grid_mesh(20)
    modes = 3.0 * bumps(vertices, rng, 4)
    training = vertices + np.tensordot(rng.standard_normal((40, 4)), modes, axes=1)
    model = fit_ppca(training.reshape(40, -1), n_components=4)
    test_face = vertices + np.tensordot(rng.standard_normal(4), modes, axes=1)
    return dict(vertices=vertices, faces=faces, model=model, test_face=test_face,
                missing=disc(vertices, (9.5, 9.5), 5.0))


def longest_edges(faces, result, missing):
    """Longest edge of ``result`` across the hole border and among the known vertices."""
    edges = unique_edges(faces)
    lengths = np.linalg.norm(result[edges[:, 0]] - result[edges[:, 1]], axis=1)
    border = missing[edges[:, 0]] != missing[edges[:, 1]]
    known = ~missing[edges[:, 0]] & ~missing[edges[:, 1]]
    return lengths[border].max(), lengths[known].max()


@pytest.mark.parametrize("kind", ["quad", "triangle"])
def test_laplace_fills_a_planar_hole_exactly(kind):
    flat, faces = grid_mesh(15, kind)
    vertices = tilt(flat)
    missing = disc(flat, (7, 6), 4.5)
    holed = vertices.copy()
    holed[missing] = np.nan
    result = laplace_reconstruction(mesh_laplacian(faces, len(vertices)), holed, missing)
    assert missing.sum() > 50
    np.testing.assert_allclose(result, vertices, atol=1e-10)


@pytest.mark.parametrize("weights", ["inverse_length", "inverse_variance"])
def test_laplace_stays_planar_on_an_irregular_mesh(weights):
    rng = np.random.default_rng(3)
    flat, faces = grid_mesh(12, "mixed")
    flat[:, :2] += rng.uniform(-0.3, 0.3, (len(flat), 2))
    examples = tilt(flat) + np.tensordot(rng.standard_normal(5), bumps(flat, rng, 5), axes=1)[None]
    examples = np.concatenate([examples, tilt(flat)[None]])
    K = mesh_laplacian(faces, len(flat), weights, vertices=tilt(flat), examples=examples)
    missing = disc(flat, (5.5, 5.5), 3.5)
    result = laplace_reconstruction(K, tilt(flat), missing)
    normal = np.cross(*(tilt(np.eye(3)[:2]) - tilt(np.zeros((1, 3)))))
    heights = (result - tilt(np.zeros((1, 3)))) @ normal
    np.testing.assert_allclose(heights, 0.0, atol=1e-9)
    # and it is not the trivial answer: the fill differs from the original irregular layout
    assert np.abs(result[missing] - tilt(flat)[missing]).max() > 1e-3


@pytest.mark.parametrize("kind", ["quad", "triangle", "mixed"])
def test_known_vertices_are_exactly_unchanged(kind):
    rng = np.random.default_rng(0)
    flat, faces = grid_mesh(10, kind)
    vertices = flat + rng.standard_normal(flat.shape)
    missing = disc(flat, (4, 5), 3)
    filler = HoleFiller(mesh_laplacian(faces, len(vertices)), missing)
    guide = vertices + 0.5 * rng.standard_normal(vertices.shape)
    for result in (filler.laplace(vertices), filler.poisson(vertices, guide)):
        assert np.array_equal(result[~missing], vertices[~missing])
        assert np.isfinite(result).all()


@pytest.mark.parametrize("kind", ["quad", "triangle", "mixed"])
def test_fill_solves_the_membrane_equation_in_the_hole(kind):
    rng = np.random.default_rng(1)
    flat, faces = grid_mesh(10, kind)
    vertices = flat + rng.standard_normal(flat.shape)
    missing = disc(flat, (0, 4), 4)          # the hole touches the mesh boundary
    K = mesh_laplacian(faces, len(vertices))
    guide = vertices + rng.standard_normal(vertices.shape)
    laplace = laplace_reconstruction(K, vertices, missing)
    np.testing.assert_allclose((K @ laplace - laplace)[missing], 0.0, atol=1e-10)
    poisson = poisson_reconstruction(K, vertices, missing, guide)
    residual = poisson - guide
    np.testing.assert_allclose((K @ residual - residual)[missing], 0.0, atol=1e-10)


def test_poisson_with_the_true_shape_as_guide_up_to_an_offset_is_exact():
    flat, faces = grid_mesh(12, "mixed")
    vertices = tilt(flat) + bumps(flat, np.random.default_rng(2), 3).sum(axis=0)
    missing = disc(flat, (6, 6), 4)
    holed = vertices.copy()
    holed[missing] = np.nan
    result = poisson_reconstruction(mesh_laplacian(faces, len(vertices)), holed, missing,
                                    vertices + np.array([3.0, -1.0, 2.0]))
    np.testing.assert_allclose(result, vertices, atol=1e-10)


def test_filler_is_reused_across_shapes():
    rng = np.random.default_rng(4)
    vertices, faces = grid_mesh(10, "mixed")
    K = mesh_laplacian(faces, len(vertices))
    missing = disc(vertices, (5, 5), 3)
    filler = HoleFiller(K, missing)
    for _ in range(3):
        shape = vertices + rng.standard_normal(vertices.shape)
        guide = shape + rng.standard_normal(vertices.shape)
        np.testing.assert_allclose(filler.laplace(shape), laplace_reconstruction(K, shape, missing))
        np.testing.assert_allclose(filler.poisson(shape, guide),
                                   poisson_reconstruction(K, shape, missing, guide))


def test_non_manifold_mesh_is_filled():
    # a 6x6 quad grid plus a fin of two triangles standing on an interior edge
    vertices, faces = grid_mesh(6)
    vertices = np.concatenate([vertices, [[2.5, 2.5, 1.0], [2.5, 2.5, -1.0]]])
    fin = np.array([[14, 15, 36, -1], [15, 14, 37, -1]])
    faces = np.concatenate([faces, fin])
    missing = np.zeros(len(vertices), dtype=bool)
    missing[[14, 15, 36]] = True
    K = mesh_laplacian(faces, len(vertices))
    result = laplace_reconstruction(K, vertices, missing)
    np.testing.assert_allclose((K @ result - result)[missing], 0.0, atol=1e-12)
    assert np.array_equal(result[~missing], vertices[~missing])


def test_statistical_reconstruction_recovers_a_face_in_the_span(span):
    holed = span["test_face"].copy()
    holed[span["missing"]] = np.nan
    result = statistical_reconstruction(span["model"], holed, span["missing"])
    np.testing.assert_allclose(result, span["test_face"], atol=1e-6)
    guide = statistical_guide(span["model"], holed, span["missing"])
    np.testing.assert_allclose(guide, span["test_face"], atol=1e-6)


def test_poisson_with_statistical_guide_recovers_a_face_in_the_span(span):
    K = mesh_laplacian(span["faces"], len(span["vertices"]))
    holed = span["test_face"].copy()
    holed[span["missing"]] = np.nan
    result = statistical_poisson_reconstruction(span["model"], K, holed, span["missing"])
    np.testing.assert_allclose(result, span["test_face"], atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_poisson_has_no_jump_at_the_border_where_statistical_does(span, seed):
    detail = 2.0 * bumps(span["vertices"], np.random.default_rng(seed), 6).sum(axis=0)
    face = span["test_face"] + detail                    # outside the model span
    missing = span["missing"]
    guide = statistical_guide(span["model"], face, missing)
    poisson = HoleFiller(mesh_laplacian(span["faces"], len(face)), missing).poisson(face, guide)
    statistical = statistical_reconstruction(span["model"], face, missing)
    border, known = longest_edges(span["faces"], poisson, missing)
    assert border <= known
    border, known = longest_edges(span["faces"], statistical, missing)
    assert border > 1.5 * known
    error = lambda result: np.linalg.norm(result - face, axis=1)[missing].mean()  # noqa: E731
    assert error(poisson) < error(statistical)


def test_hole_border_edges_point_from_known_to_missing():
    vertices, faces = grid_mesh(5)
    missing = np.zeros(25, dtype=bool)
    missing[12] = True
    edges = hole_border_edges(faces, missing)
    assert sorted(edges[:, 0].tolist()) == [7, 11, 13, 17]
    assert (edges[:, 1] == 12).all()


def two_triangles():
    """Two disjoint triangles; the Laplacian does not connect them."""
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0.0]])
    return vertices, mesh_laplacian(np.array([[0, 1, 2], [3, 4, 5]]), 6)


def test_hole_without_known_neighbour_raises_by_default():
    _, K = two_triangles()
    missing = np.array([False, True, False, True, True, True])
    np.testing.assert_array_equal(unreachable_vertices(K, missing), [0, 0, 0, 1, 1, 1])
    with pytest.raises(HoleFillingError, match="no known vertex"):
        HoleFiller(K, missing)


def test_hole_without_known_neighbour_falls_back_to_the_guide():
    vertices, K = two_triangles()
    missing = np.array([False, True, False, True, True, True])
    filler = HoleFiller(K, missing, unreachable="guide")
    guide = vertices + 10.0
    result = filler.poisson(vertices, guide)
    np.testing.assert_array_equal(result[3:], guide[3:])
    np.testing.assert_allclose(result[1], guide[1] + ((vertices - guide)[[0, 2]]).mean(axis=0))
    with pytest.raises(HoleFillingError, match="no guide"):
        filler.laplace(vertices)


def test_isolated_missing_vertex_is_unreachable():
    K = mesh_laplacian(np.array([[0, 1, 2]]), 4)
    missing = np.array([False, False, False, True])
    with pytest.raises(HoleFillingError, match="1 missing vertices"):
        HoleFiller(K, missing)


@pytest.mark.parametrize("missing, message", [
    (np.ones(6, dtype=bool), "every vertex is missing"),
    (np.zeros(5, dtype=bool), "shape"),
    (np.array([0, 1]), "boolean"),
])
def test_bad_masks(missing, message):
    _, K = two_triangles()
    with pytest.raises(HoleFillingError, match=message):
        HoleFiller(K, missing)


def test_bad_inputs():
    vertices, K = two_triangles()
    missing = np.array([False, True, False, False, True, False])
    filler = HoleFiller(K, missing)
    with pytest.raises(HoleFillingError, match="shape"):
        filler.laplace(vertices[:5])
    broken = vertices.copy()
    broken[0] = np.nan
    with pytest.raises(HoleFillingError, match="NaN"):
        filler.laplace(broken)
    with pytest.raises(HoleFillingError, match="guide"):
        filler.poisson(vertices, np.full_like(vertices, np.nan))
    with pytest.raises(HoleFillingError, match="unreachable policy"):
        HoleFiller(K, missing, unreachable="ignore")


def test_no_missing_vertex_returns_the_input():
    vertices, K = two_triangles()
    missing = np.zeros(6, dtype=bool)
    filler = HoleFiller(K, missing)
    assert np.array_equal(filler.laplace(vertices), vertices)
    assert np.array_equal(filler.poisson(vertices, vertices + 1), vertices)


@pytest.fixture(scope="module")
def ict_nose(ict):
    """ICT face region, a model of 30 faces spanned by 10 identity modes, and a nose hole (cm)."""
    from facemorph_addon.models.ict import FACE_VERTEX_COUNT

    rng = np.random.default_rng(11)
    modes = ict.identity_deltas[:10, :FACE_VERTEX_COUNT].astype(np.float64)
    neutral = ict.neutral[:FACE_VERTEX_COUNT]
    faces = [neutral + np.tensordot(rng.standard_normal(10), modes, axes=1) for _ in range(31)]
    model = fit_ppca(np.stack(faces[:30]).reshape(30, -1), n_components=10)
    nose_tip = neutral[ict.landmarks_multipie68[30]]
    missing = np.linalg.norm(neutral - nose_tip, axis=1) < 2.5
    return dict(faces=ict.face_faces(), model=model, test_face=faces[30], missing=missing)


def test_ict_nose_in_the_span_is_recovered(ict_nose):
    face, missing = ict_nose["test_face"], ict_nose["missing"]
    holed = face.copy()
    holed[missing] = np.nan
    K = mesh_laplacian(ict_nose["faces"], len(face))
    statistical = statistical_reconstruction(ict_nose["model"], holed, missing)
    poisson = statistical_poisson_reconstruction(ict_nose["model"], K, holed, missing)
    assert missing.sum() > 300
    np.testing.assert_allclose(statistical, face, atol=1e-6)
    np.testing.assert_allclose(poisson, face, atol=1e-6)
    assert np.linalg.norm(laplace_reconstruction(K, holed, missing) - face, axis=1).max() > 0.3


def test_ict_nose_outside_the_span_has_no_border_jump(ict, ict_nose):
    face, missing = ict_nose["test_face"], ict_nose["missing"]
    face = face + 0.3 * ict.identity_deltas[40, :len(face)]      # a mode the model lacks
    guide = statistical_guide(ict_nose["model"], face, missing)
    K = mesh_laplacian(ict_nose["faces"], len(face))
    poisson = poisson_reconstruction(K, face, missing, guide)
    statistical = statistical_reconstruction(ict_nose["model"], face, missing)
    edges = hole_border_edges(ict_nose["faces"], missing)
    true_length = np.linalg.norm(face[edges[:, 0]] - face[edges[:, 1]], axis=1)
    stretch = lambda result: np.abs(np.linalg.norm(  # noqa: E731
        result[edges[:, 0]] - result[edges[:, 1]], axis=1) - true_length).max()
    assert stretch(poisson) < 0.5 * stretch(statistical)
    assert np.array_equal(poisson[~missing], face[~missing])
