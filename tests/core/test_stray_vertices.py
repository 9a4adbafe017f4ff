"""NaN / infinite scan vertices and importer-made origin points are dropped with a
warning, or the scan refused above a threshold; the registration is as good as without them."""

import numpy as np
import pytest

from facemorph_addon.geometry.stray_vertices import stray_vertex_mask, without_vertices
from facemorph_addon.registration.pipeline import (Reference, RegistrationError, check_scan, prepare,
                                                   register)
from facemorph_addon.synthetic.reference_head import reference_head


@pytest.fixture(scope="module")
def reference():
    """The procedural reference head, registered onto itself below."""
    head = reference_head()
    return Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"])


def grid(size=10):
    """A flat (size x size) grid of unit squares, centred on the origin, as triangles."""
    xs, ys = np.meshgrid(np.arange(size) - size // 2, np.arange(size) - size // 2)
    vertices = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(size * size)]).astype(float)
    corner = (np.arange(size - 1)[:, None] * size + np.arange(size - 1)).ravel()
    faces = np.concatenate([np.column_stack([corner, corner + 1, corner + size]),
                            np.column_stack([corner + 1, corner + size + 1, corner + size])])
    return vertices + [0.0, 0.0, 100.0], faces


def test_origin_points_far_from_their_neighbours_are_stray_a_true_origin_vertex_is_not():
    vertices, faces = grid()
    vertices[[7, 33, 34]] = 0.0
    vertices[50] = [np.nan, 1.0, 2.0]
    vertices[61, 2] = np.inf
    assert np.flatnonzero(stray_vertex_mask(vertices, faces)).tolist() == [7, 33, 34, 50, 61]
    centred = vertices - [0.0, 0.0, 100.0]
    centred[[7, 33, 34, 50, 61]] = grid()[0][[7, 33, 34, 50, 61]] - [0.0, 0.0, 100.0]
    assert (centred == 0.0).all(axis=1).sum() == 1
    assert not stray_vertex_mask(centred, faces).any()


def test_without_vertices_renumbers_the_kept_triangles():
    vertices, faces = grid(4)
    drop = np.zeros(len(vertices), dtype=bool)
    drop[0] = True
    kept, triangles, colors = without_vertices(vertices, faces, drop, np.arange(16.0)[:, None])
    assert len(kept) == 15 and len(triangles) == len(faces) - 1
    np.testing.assert_allclose(kept[triangles], vertices[faces[~(faces == 0).any(axis=1)]])
    assert colors[0, 0] == 1.0


def test_check_scan_drops_a_few_and_refuses_many():
    vertices, faces = grid(40)
    vertices[[100, 700]] = 0.0
    vertices[900] = np.nan
    scan = check_scan(vertices, faces, name="scan 'x.ply'")
    assert len(scan.vertices) == 1600 - 3 and np.isfinite(scan.vertices).all()
    assert any("dropped 3 vertices with NaN" in warning for warning in scan.warnings)
    vertices[::50] = np.nan
    with pytest.raises(RegistrationError, match="scan 'x.ply': 32 of 1600 .* damaged"):
        check_scan(vertices, faces, name="scan 'x.ply'")


def test_registration_with_origin_vertices_matches_the_clean_one(reference):
    setup = prepare(reference)
    landmarks = {name: reference.vertices[index] for name, index in reference.landmarks.items()}
    clean = register(reference.vertices, reference.faces, landmarks, reference, setup=setup)
    spoiled = reference.vertices.copy()
    rows = np.random.default_rng(0).choice(len(spoiled), len(spoiled) // 500, replace=False)
    spoiled[rows] = 0.0
    result = register(spoiled, reference.faces, landmarks, reference, setup=setup)
    face = reference.face_mask
    clean_error = np.linalg.norm(clean.vertices - reference.vertices, axis=1)[face]
    error = np.linalg.norm(result.vertices - reference.vertices, axis=1)[face]
    assert any(f"dropped {len(rows)} vertices" in warning for warning in result.warnings)
    assert error.mean() < 1.2 * clean_error.mean() + 0.01
