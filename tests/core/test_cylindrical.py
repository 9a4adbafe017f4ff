"""Tests of the cylindrical projection (thesis 4.2.1) and of flow correspondence (4.4)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from facemorph_addon.registration.correspondence import FlowOptions, estimate_correspondence
from facemorph_addon.geometry.cylindrical import ProjectionError, cylinder_frame, project
from facemorph_addon.geometry.mesh import triangulate
from facemorph_addon.synthetic.reference_head import reference_head


@pytest.fixture(scope="module")
def head():
    return reference_head()


@pytest.fixture(scope="module")
def frame(head):
    return cylinder_frame(head.vertices, head.faces, head.regions["face"])


def test_frame_points_forward_and_up(frame):
    side, up, forward = frame.rotation
    assert forward[2] > 0.9 and up[1] > 0.9
    assert np.allclose(frame.rotation @ frame.rotation.T, np.eye(3))
    assert min(frame.shape) >= 64


def test_image_mapping_round_trips_exactly(head, frame):
    xy, rho = frame.to_image(head.vertices)
    assert np.allclose(frame.from_image(xy, rho), head.vertices, atol=1e-9)


def test_projection_samples_visible_vertices_within_a_pixel(head, frame):
    image = project(frame, head.vertices, head.faces)
    face = head.regions["face"]
    xy, _ = frame.to_image(head.vertices[face])
    points, valid = image.sample(image.points, xy)
    distance = np.linalg.norm(points[valid] - head.vertices[face][valid], axis=1)
    assert valid.mean() > 0.8
    assert np.median(distance) < 0.1 * frame.pixel_size
    assert np.percentile(distance, 75) < frame.pixel_size


def test_holes_stay_void(head, frame):
    triangles = triangulate(head.faces)
    nose = head.vertices[head.landmarks["nose_tip"]]
    centre = nose + np.array([30.0, 0.0, -15.0])
    hole = np.linalg.norm(head.vertices[triangles].mean(axis=1) - centre, axis=1) < 12.0
    image = project(frame, head.vertices, triangles[~hole])
    xy, _ = frame.to_image(head.vertices[triangles[hole]].mean(axis=1))
    column, row = np.floor(xy).astype(int).T
    inside = np.linalg.norm(head.vertices[triangles[hole]].mean(axis=1) - centre, axis=1) < 6.0
    assert image.void[row[inside], column[inside]].all()
    assert not np.isnan(image.normals[~image.void]).any()


def test_normals_of_a_cylinder_are_radial():
    angle, height = np.meshgrid(np.linspace(-1.2, 1.2, 60), np.linspace(-50, 50, 40))
    vertices = np.stack([80 * np.sin(angle), height, 80 * np.cos(angle)], -1).reshape(-1, 3)
    index = np.arange(vertices.shape[0]).reshape(angle.shape)
    quads = np.stack([index[:-1, :-1], index[:-1, 1:], index[1:, 1:], index[1:, :-1]], -1)
    faces = quads.reshape(-1, 4)
    frame = cylinder_frame(vertices, faces)
    image = project(frame, vertices, faces)
    assert np.nanmin(image.facing) > 0.999


def test_frame_needs_a_region(head):
    with pytest.raises(ProjectionError, match="no triangles"):
        cylinder_frame(head.vertices, head.faces, np.zeros(len(head.vertices), dtype=bool))


def test_flow_recovers_a_shift_of_the_projection(head, frame):
    """Turning the head about the axis and lifting it along it shifts its image exactly."""
    pixel_angle = (frame.phi_range[1] - frame.phi_range[0]) / frame.shape[1]
    turn = Rotation.from_rotvec(frame.rotation[1] * 2.0 * pixel_angle).as_matrix()
    moved = (head.vertices - frame.origin) @ turn.T + frame.origin
    moved = moved + frame.rotation[1] * 1.5 * frame.pixel_size
    scan = project(frame, moved, head.faces)
    face = head.regions["face"]
    match = estimate_correspondence(head.vertices, head.faces, scan, visible=face,
                                    settings=FlowOptions(min_confidence=0.0))
    error = np.linalg.norm(match.points - moved, axis=1)[match.found]
    assert match.found.sum() > 0.5 * face.sum()
    assert np.median(error) < 0.25 * frame.pixel_size


def test_vertices_behind_the_surface_are_not_outermost(head, frame):
    image = project(frame, head.vertices, head.faces)
    face = head.regions["face"]
    xy, rho = frame.to_image(head.vertices[face])
    inner = frame.from_image(xy, rho - 3 * frame.pixel_size)
    assert image.outermost(head.vertices[face])[0].mean() > 0.9
    assert not image.outermost(inner)[0].any()
