"""Tests of the final pull onto the scan surface (thesis outlook 4.7.1)."""

import numpy as np
import pytest

from facemorph_addon.cylindrical import project
from facemorph_addon.mesh import triangulate, vertex_normals
from facemorph_addon.registration import Reference, prepare
from facemorph_addon.surface_fit import fit_to_surface
from facemorph_addon.synthetic.reference_head import reference_head


@pytest.fixture(scope="module")
def head():
    return reference_head()


@pytest.fixture(scope="module")
def setup(head):
    return prepare(Reference.from_mesh(head.vertices, head.faces, head.landmarks,
                                       head.regions["face"]))


def pulled(setup, vertices, scan_vertices, scan_faces):
    scan = project(setup.frame, scan_vertices, scan_faces)
    return fit_to_surface(vertices, setup.reference.faces, setup.energy, scan, setup.spacing,
                          allowed=setup.reference.face_mask)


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
