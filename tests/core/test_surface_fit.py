"""Tests of the final pull onto the scan surface (thesis outlook 4.7.1)."""

import numpy as np
import pytest

from facemorph_addon.geometry.cylindrical import project
from facemorph_addon.geometry.mesh import triangulate, vertex_normals
from facemorph_addon.registration.pipeline import Reference, prepare
from facemorph_addon.registration.surface_fit import (SurfaceFitOptions, closest_targets, fit_to_surface,
                                                      outward_scan_points)
from facemorph_addon.synthetic.reference_head import reference_head


@pytest.fixture(scope="module")
def head():
    return reference_head()


@pytest.fixture(scope="module")
def setup(head):
    return prepare(Reference.from_mesh(head.vertices, head.faces, head.landmarks,
                                       head.regions["face"]))


def pulled(setup, vertices, scan_vertices, scan_faces, options=SurfaceFitOptions()):
    scan = project(setup.frame, scan_vertices, scan_faces)
    points = outward_scan_points(setup.frame, scan_vertices, triangulate(scan_faces))
    return fit_to_surface(vertices, setup.reference.faces, setup.energy, scan, setup.spacing,
                          allowed=setup.reference.face_mask, scan_points=points, options=options)


def test_vertices_off_the_surface_are_pulled_onto_it(head, setup):
    face = setup.reference.face_mask
    normals = vertex_normals(head.vertices, head.faces)
    fit = pulled(setup, head.vertices + 0.3 * normals, head.vertices, head.faces)
    moved_back = np.linalg.norm(fit.vertices - head.vertices, axis=1)[face & fit.on_surface]
    assert fit.on_surface[face].mean() > 0.95
    assert np.median(moved_back) < 0.12 and np.percentile(moved_back, 90) < 0.25


def test_reach_is_longer_behind_the_vertex_than_in_front(head, setup):
    """4 mm (1.3 edge lengths) off: a template outside the scan is pulled in, one inside is not."""
    face = setup.reference.face_mask
    normals = vertex_normals(head.vertices, head.faces)
    outside = pulled(setup, head.vertices + 4.0 * normals, head.vertices, head.faces)
    inside = pulled(setup, head.vertices - 4.0 * normals, head.vertices, head.faces)
    assert outside.on_surface[face].mean() > 0.9
    assert inside.on_surface[face].mean() < 0.1


def disk(centre, normal, radius, rings=6, sectors=24):
    """A flat triangulated disk (vertices, triangles) facing ``normal``."""
    normal = normal / np.linalg.norm(normal)
    side = np.cross(normal, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, normal)
    angle = np.linspace(0, 2 * np.pi, sectors, endpoint=False)
    radii = np.linspace(radius / rings, radius, rings)
    ring = [centre + r * (np.cos(angle)[:, None] * side + np.sin(angle)[:, None] * up)
            for r in radii]
    vertices = np.vstack([centre[None]] + ring)
    triangles = [(0, 1 + k, 1 + (k + 1) % sectors) for k in range(sectors)]
    for i in range(rings - 1):
        inner, outer = 1 + i * sectors, 1 + (i + 1) * sectors
        for k in range(sectors):
            a, b = inner + k, inner + (k + 1) % sectors
            c, d = outer + k, outer + (k + 1) % sectors
            triangles += [(a, c, d), (a, d, b)]
    return vertices, np.array(triangles)[:, ::-1]


def test_another_surface_in_front_is_not_taken(head, setup):
    """A surface 5 mm over the skin (an eyeball, the other lip) is not the skin's target.

    The shell is 1.6 reference edge lengths in front: within reach of the
    pull's former limit (2 in front too), which moved the skin up to 3 mm towards it.
    """
    corners = head.vertices[[head.landmarks["eye_inner_left"], head.landmarks["eye_outer_left"]]]
    centre = np.argmin(np.linalg.norm(head.vertices - corners.mean(axis=0), axis=1))
    eye, normal = head.vertices[centre], vertex_normals(head.vertices, head.faces)[centre]
    shell, shell_faces = disk(eye + 5.0 * normal, normal, 8.0)
    scan_vertices = np.vstack([head.vertices, shell])
    scan_faces = np.vstack([triangulate(head.faces), shell_faces + len(head.vertices)])
    fit = pulled(setup, head.vertices, scan_vertices, scan_faces)
    under = np.linalg.norm(head.vertices - eye, axis=1) < 5.0
    assert np.linalg.norm(fit.vertices - head.vertices, axis=1)[under].max() < 1.0
    assert not fit.on_surface[under].any()


def test_skin_the_cylinder_cannot_see_takes_its_nearest_scan_vertex(head, setup):
    """Under a shell 5 mm over the cheek the rays see only the shell; the skin is in the scan.

    Vertices 0.5 mm off the skin there get no ray target (the shell is out of
    reach in front): with nearest-vertex targets they go onto the skin (their
    height over it, along its normal, is measured: they may slide along it),
    never towards the shell; without them they stay off it.
    """
    face = setup.reference.face_mask
    normals = vertex_normals(head.vertices, head.faces)
    below_eye = head.vertices[[head.landmarks["eye_outer_left"],
                               head.landmarks["mouth_corner_left"]]].mean(axis=0)
    cheek = np.argmin(np.linalg.norm(head.vertices - below_eye, axis=1))
    shell, shell_faces = disk(head.vertices[cheek] + 5.0 * normals[cheek], normals[cheek], 16.0)
    scan_vertices = np.vstack([head.vertices, shell])
    scan_faces = np.vstack([triangulate(head.faces), shell_faces + len(head.vertices)])
    start = head.vertices + 0.5 * normals
    under = face & (np.linalg.norm(head.vertices - head.vertices[cheek], axis=1) < 5.0)
    nearest = pulled(setup, start, scan_vertices, scan_faces)
    rays_only = pulled(setup, start, scan_vertices, scan_faces,
                       SurfaceFitOptions(closest_distance=0.0))

    def height(fit):
        return np.einsum("ij,ij->i", fit.vertices - head.vertices, normals)[under]

    assert under.sum() >= 3
    assert nearest.on_surface[under].all() and np.abs(height(nearest)).max() < 0.05
    assert not rays_only.on_surface[under].any() and height(rays_only).min() > 0.3


def test_nearest_scan_vertex_targets_need_reach_and_agreeing_normals(head, setup):
    """2 mm off (0.6 spacings) found, 4 mm off not; flipped faces disagree; scan winding is moot."""
    normals = vertex_normals(head.vertices, head.faces)
    triangles = triangulate(head.faces)
    points = outward_scan_points(setup.frame, head.vertices, triangles)
    inward = outward_scan_points(setup.frame, head.vertices, triangles[:, ::-1])
    every = np.ones(len(head.vertices), dtype=bool)

    def found(vertices, faces=head.faces, scan_points=points):
        return closest_targets(vertices, faces, scan_points, every, setup.spacing, 0.7)

    targets, target_normals, near = found(head.vertices + 2.0 * normals)
    assert near.mean() > 0.95
    assert np.abs(np.einsum("ij,ij->i", targets[near] - head.vertices[near],
                            target_normals[near])).max() < 1e-9
    assert not found(head.vertices + 4.0 * normals)[2].any()
    assert found(head.vertices, head.faces[:, ::-1])[2].mean() < 0.01
    assert np.array_equal(found(head.vertices + 2.0 * normals, scan_points=inward)[2], near)
