"""Synthetic data: reference head, identity/expression model, virtual scanner."""

import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

from facemorph_addon.models.ict import FACE_VERTEX_COUNT
from facemorph_addon.geometry.mesh import (boundary_edges, edge_face_counts, face_normals, polygon_edges,
                                  triangle_areas, triangulate)
from facemorph_addon.geometry.closest_points import point_surface_distance
from facemorph_addon.synthetic.face_variation import (ACTION_UNITS, EXPRESSIONS, IDENTITY_MODES,
                                                      identity_vertices, random_identity,
                                                      synthetic_head)
from facemorph_addon.synthetic.reference_head import reference_head, reference_jaw_weights
from facemorph_addon.synthetic.scanner import MILLIMETRES_PER_UNIT, ScannerOptions, virtual_scan

PARTITION = ("face", "eyes", "mouth_interior", "scalp", "neck")
THESIS_LANDMARKS = ("eye_outer_right", "eye_outer_left", "nose_tip", "mouth_corner_right",
                    "mouth_corner_left")


@pytest.fixture(scope="module")
def closed():
    return reference_head("closed")


@pytest.fixture(scope="module")
def opened():
    return reference_head("open")


@pytest.fixture(scope="module")
def scan(closed):
    return virtual_scan(closed.vertices, closed.faces, closed.landmarks, seed=7)


def edge_triangle_crossings(vertices, faces, buckets=4):
    """Number of mesh edges piercing a triangle they do not belong to (self-intersections).

    Candidate pairs have bounding spheres that touch; edges are bucketed by
    length so short edges are searched with a small radius.
    """
    triangles = triangulate(faces)
    edges = np.unique(np.sort(polygon_edges(triangles), axis=1), axis=0)
    centre = vertices[triangles].mean(axis=1)
    radius = np.linalg.norm(vertices[triangles] - centre[:, None], axis=2).max(axis=1)
    middle = vertices[edges].mean(axis=1)
    half = 0.5 * np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    crossings = 0
    for edge_group in np.array_split(np.argsort(half), buckets):
        tree = cKDTree(middle[edge_group])
        near = tree.query_ball_point(centre, radius + half[edge_group].max())
        t = np.repeat(np.arange(len(triangles)), [len(n) for n in near])
        e = edge_group[np.concatenate([np.asarray(n, dtype=np.int64) for n in near])]
        own = ((triangles[t] == edges[e, :1]) | (triangles[t] == edges[e, 1:])).any(axis=1)
        crossings += _segment_hits(vertices, edges[e[~own]], triangles[t[~own]])
    return crossings


def _segment_hits(vertices, edges, triangles, eps=1e-9):
    """Count segments crossing the interior of their paired triangle (Moller-Trumbore)."""
    p0, p1 = vertices[edges[:, 0]], vertices[edges[:, 1]]
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    direction, e1, e2 = p1 - p0, b - a, c - a
    h = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, h)
    usable = np.abs(det) > 1e-12
    inverse = 1.0 / np.where(usable, det, 1.0)
    s = p0 - a
    u = inverse * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    v = inverse * np.einsum("ij,ij->i", direction, q)
    t = inverse * np.einsum("ij,ij->i", e2, q)
    hit = usable & (u > eps) & (v > eps) & (u + v < 1 - eps) & (t > eps) & (t < 1 - eps)
    return int(hit.sum())


# --- reference head -------------------------------------------------------------------------


def test_size_topology_and_variants(closed, opened):
    n = len(closed.vertices)
    assert 5000 <= n <= 15000
    assert closed.units == "mm"
    assert np.array_equal(closed.faces, opened.faces)
    assert np.array_equal(closed.uv_faces, opened.uv_faces)
    assert closed.landmarks == opened.landmarks
    assert all(np.array_equal(closed.regions[k], opened.regions[k]) for k in closed.regions)
    assert closed.faces.max() == n - 1 and len(np.unique(closed.faces[closed.faces >= 0])) == n


def test_realistic_dimensions(closed):
    v = closed.vertices
    skull = closed.regions["scalp"] | closed.regions["face"]
    above_ears = skull & (np.abs(v[:, 1] - 40.0) < 5.0)
    width = np.ptp(v[above_ears, 0])
    chin_to_crown = v[:, 1].max() - v[closed.regions["face"], 1].min()
    assert 140.0 < width < 160.0
    assert 215.0 < chin_to_crown < 245.0


def test_manifold_with_one_boundary_loop_at_the_neck(closed, opened):
    for head in (closed, opened):
        _, counts = edge_face_counts(head.faces)
        assert counts.max() == 2
        boundary = boundary_edges(head.faces)
        vertices = np.unique(boundary)
        assert len(vertices) == len(boundary)  # a single loop: every vertex has two edges
        assert head.regions["neck"][vertices].all()
        assert np.all(head.vertices[vertices, 1] < -150.0)


def test_consistent_outward_orientation(closed):
    edges = polygon_edges(closed.faces)
    key = edges[:, 0] * len(closed.vertices) + edges[:, 1]
    assert len(np.unique(key)) == len(key)  # no directed edge twice: orientations agree
    triangles = triangulate(closed.faces)
    normals = face_normals(closed.vertices, triangles)
    volume = np.einsum("ij,ij->i", closed.vertices[triangles[:, 0]], normals).sum() / 6.0
    assert volume > 2.5e6  # mm^3, positive: normals point outwards
    tip = closed.landmarks["nose_tip"]
    around_tip = (triangles == tip).any(axis=1)
    assert np.all(normals[around_tip, 2] > 0)


def test_no_self_intersections_or_degenerate_faces(closed, opened):
    for head in (closed, opened):
        assert triangle_areas(head.vertices, triangulate(head.faces)).min() > 0.1
        assert edge_triangle_crossings(head.vertices, head.faces) == 0


def test_landmarks_on_their_features(closed):
    v, lm = closed.vertices, closed.landmarks
    assert set(THESIS_LANDMARKS) <= set(lm)
    face = closed.regions["face"]
    assert lm["nose_tip"] == np.flatnonzero(face)[np.argmax(v[face, 2])]
    for name in ("eye_outer", "eye_inner", "mouth_corner", "nose_ala"):
        right, left = v[lm[f"{name}_right"]], v[lm[f"{name}_left"]]
        assert right[0] < -5.0
        assert np.allclose(right, left * [-1, 1, 1], atol=1e-9)
    for name in ("nose_tip", "nasion", "subnasale", "upper_lip_centre", "lower_lip_centre", "chin"):
        assert abs(v[lm[name], 0]) < 1e-9
    heights = [v[lm[name], 1] for name in ("nasion", "nose_tip", "subnasale", "upper_lip_centre",
                                            "mouth_corner_left", "lower_lip_centre", "chin")]
    assert np.all(np.diff(heights) < 0)
    assert v[lm["eye_outer_left"], 0] > v[lm["eye_inner_left"], 0] + 20.0
    assert v[lm["nose_tip"], 2] > v[lm["subnasale"], 2] + 15.0
    assert v[lm["nasion"], 2] < v[lm["nose_tip"], 2] - 20.0


def test_regions(closed):
    regions = closed.regions
    stack = np.stack([regions[name] for name in PARTITION])
    assert np.all(stack.sum(axis=0) == 1)  # a partition of the vertices
    assert all(regions[name].any() for name in regions)
    assert not (regions["nose"] & ~regions["face"]).any()
    assert not (regions["lips"] & ~regions["face"]).any()
    v = closed.vertices
    assert np.all(v[regions["eyes"], 2] > 50.0)
    neck = regions["neck"]
    assert np.all(v[neck, 1] < -50.0)
    assert np.all(v[neck & (v[:, 2] > 30.0), 1] < v[closed.landmarks["chin"], 1])
    lm = closed.landmarks
    assert regions["nose"][lm["nose_tip"]] and regions["lips"][lm["upper_lip_centre"]]


def test_mouth_interior_is_inside_the_head(closed):
    v = closed.vertices
    pocket = closed.regions["mouth_interior"]
    lips_z = v[closed.landmarks["upper_lip_centre"], 2]
    assert np.all(v[pocket, 2] < lips_z)
    assert np.all(np.abs(v[pocket, 0]) < np.abs(v[closed.landmarks["mouth_corner_left"], 0]) + 1)


def test_uv_layout(closed):
    uv, uv_faces, faces = closed.uv, closed.uv_faces, closed.faces
    assert uv_faces.shape == faces.shape
    assert np.array_equal(uv_faces < 0, faces < 0)
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    uv3 = np.concatenate([uv, np.zeros((len(uv), 1))], axis=1)
    signed = face_normals(uv3, triangulate(uv_faces))[:, 2]
    assert np.all(signed > 0) or np.all(signed < 0)  # no flipped UV triangles
    area = 0.5 * np.abs(signed).sum()
    assert 0.7 < area <= 1.0


def test_open_mouth_uses_the_jaw(closed, opened):
    lm, moved = closed.landmarks, opened.vertices - closed.vertices
    assert moved[lm["lower_lip_centre"], 1] < -10.0
    assert moved[lm["chin"], 1] < -10.0
    assert np.linalg.norm(moved[lm["upper_lip_centre"]]) < 0.5
    assert np.linalg.norm(moved[lm["nose_tip"]]) < 1e-9
    assert np.allclose(moved[reference_jaw_weights() == 0], 0.0)


# --- identity and expression ------------------------------------------------------------------


def test_identity_model_is_linear_smooth_and_deterministic(closed):
    c = random_identity(np.random.default_rng(4))
    assert c.shape == (len(IDENTITY_MODES),)
    assert np.array_equal(c, random_identity(np.random.default_rng(4)))
    mean = identity_vertices()
    assert np.allclose(mean, closed.vertices)
    offset = identity_vertices(c) - mean
    assert np.allclose(identity_vertices(2 * c) - mean, 2 * offset)
    for k in range(len(IDENTITY_MODES)):
        mode = identity_vertices(np.eye(len(IDENTITY_MODES))[k]) - mean
        assert 0.5 < np.linalg.norm(mode, axis=1).max() < 12.0


def test_identity_modes_move_the_expected_features(closed):
    names = list(IDENTITY_MODES)
    lm = closed.landmarks
    unit = lambda name: np.eye(len(names))[names.index(name)]
    nose = identity_vertices(unit("nose_size")) - closed.vertices
    assert nose[lm["nose_tip"], 2] > 1.5
    wide = identity_vertices(unit("head_width"))
    assert np.ptp(wide[:, 0]) > np.ptp(closed.vertices[:, 0]) + 4.0


def test_every_expression_is_a_valid_mesh(closed):
    neutral = face_normals(closed.vertices, triangulate(closed.faces))
    for name in EXPRESSIONS:
        v = synthetic_head(random_identity(np.random.default_rng(1)), {name: 1.0})
        normals = face_normals(v, triangulate(closed.faces))
        cosine = np.einsum("ij,ij->i", normals, neutral) / (
            np.linalg.norm(normals, axis=1) * np.linalg.norm(neutral, axis=1))
        assert cosine.min() > 0.0, name  # no flipped triangles


@pytest.mark.parametrize("name", ["smile", "surprise"])
def test_expressions_do_not_self_intersect(closed, name):
    v = synthetic_head(random_identity(np.random.default_rng(2)), {name: 1.0})
    assert edge_triangle_crossings(v, closed.faces) == 0


def test_smile_moves_mouth_corners_up_and_out(closed):
    lm = closed.landmarks
    moved = synthetic_head(expression={"smile": 1.0}) - closed.vertices
    for side, sign in (("left", 1), ("right", -1)):
        corner = moved[lm[f"mouth_corner_{side}"]]
        assert corner[1] > 3.0 and sign * corner[0] > 2.0
    assert np.linalg.norm(moved[closed.regions["scalp"]], axis=1).max() < 1.0


def test_surprise_opens_the_mouth_and_raises_the_brows(closed):
    lm, v0 = closed.landmarks, closed.vertices
    v = synthetic_head(expression={"surprise": 1.0})
    gap = lambda x: x[lm["upper_lip_centre"], 1] - x[lm["lower_lip_centre"], 1]
    assert gap(v) > gap(v0) + 10.0
    brow = closed.regions["face"] & (np.abs(v0[:, 1] - 17.0) < 4.0) & (np.abs(v0[:, 0]) < 45.0)
    assert np.median(v[brow, 1] - v0[brow, 1]) > 2.0


def test_anger_lowers_the_brows_and_intensity_scales(closed):
    v0 = closed.vertices
    brow = closed.regions["face"] & (np.abs(v0[:, 1] - 13.0) < 4.0) & (np.abs(v0[:, 0]) < 35.0)
    half = synthetic_head(expression={"anger": 0.5}) - v0
    full = synthetic_head(expression={"anger": 1.0}) - v0
    assert np.median(full[brow, 1]) < -1.5
    assert np.allclose(full, 2 * half)  # no jaw in anger: linear in the intensity


def test_expression_names_are_checked():
    assert set(EXPRESSIONS) >= {"smile", "surprise", "anger", "sadness", "disgust", "fear"}
    assert "jaw_open" in ACTION_UNITS
    with pytest.raises(KeyError):
        synthetic_head(expression={"grin": 1.0})


# --- scanner ----------------------------------------------------------------------------------


def _surface_distance_mm(scan):
    """Distances (mm) of the visible ground-truth points to the scan surface."""
    unit = MILLIMETRES_PER_UNIT[scan.units]
    result = point_surface_distance(scan.truth[scan.visible], scan.vertices, scan.faces,
                                    max_distance=5.0 / unit)
    return result.distance * unit


def test_ground_truth_lies_on_the_scanned_surface(scan):
    sigma = ScannerOptions().noise_sigma
    distance = _surface_distance_mm(scan)
    assert np.median(distance) < sigma
    assert np.quantile(distance, 0.99) < 3 * sigma
    assert np.all(distance < 6 * sigma)


def test_scan_size_topology_and_outliers(scan, closed):
    assert 30000 < len(scan.vertices) < 80000
    assert scan.faces.shape[1] == 3 and scan.faces.max() < len(scan.vertices)
    assert set(np.unique(scan.view)) == {0, 1, 2}
    assert scan.outlier.any() and scan.outlier.mean() < 0.05
    face_visible = scan.visible[closed.regions["face"]].mean()
    assert face_visible > 0.9
    assert not scan.visible[closed.regions["mouth_interior"]].any()
    back = (closed.vertices[:, 2] < -60.0) & (np.abs(closed.vertices[:, 0]) < 30.0)
    assert not scan.visible[back].any()


def test_outliers_float_off_the_source_surface(scan, closed):
    back = (scan.vertices - scan.translation) @ scan.rotation / scan.scale
    outliers = point_surface_distance(back[scan.outlier], closed.vertices, closed.faces)
    assert np.median(outliers.distance) > 0.5


def test_occlusion_holes_in_a_single_view(closed):
    v, regions = closed.vertices, closed.regions
    one_view = lambda view: virtual_scan(v, closed.faces, seed=1, settings=ScannerOptions(
        views=(view,), n_outliers=0)).visible
    behind_ears = regions["scalp"] & (np.abs(v[:, 0]) > 60.0) & (v[:, 2] < -20.0) \
        & (np.abs(v[:, 1] + 10.0) < 30.0)
    assert behind_ears.sum() > 100 and not one_view((0.0, 0.0))[behind_ears].any()
    from_left = one_view((70.0, 0.0))
    nose = regions["nose"]
    assert from_left[nose & (v[:, 0] > 6.0)].mean() > 0.8
    assert from_left[nose & (v[:, 0] < -6.0)].mean() < 0.05  # hidden behind the nose


def test_open_mouth_interior_is_partly_seen(opened):
    settings = ScannerOptions(views=((0.0, -10.0),))
    seen = virtual_scan(opened.vertices, opened.faces, settings=settings, seed=3).visible
    assert seen[opened.regions["mouth_interior"]].any()


def test_cropping(scan, closed):
    back = (scan.vertices - scan.translation) @ scan.rotation / scan.scale
    low, high = ScannerOptions().crop
    bottom, top = closed.vertices[:, 1].min(), closed.vertices[:, 1].max()
    margin = 1.0  # noise along oblique rays
    assert back[:, 1].min() > bottom + low * (top - bottom) - margin
    assert back[:, 1].max() < bottom + high * (top - bottom) + margin
    assert not scan.visible[closed.vertices[:, 1] < bottom + low * (top - bottom)].any()


@pytest.mark.parametrize("units, scale", [("mm", 1.0), ("cm", 0.1), ("m", 0.001)])
def test_units_and_pose(closed, units, scale):
    settings = ScannerOptions(units=units, max_rotation=90.0)
    scan = virtual_scan(closed.vertices, closed.faces, closed.landmarks, settings=settings, seed=2)
    assert scan.units == units and np.isclose(scan.scale, scale)
    assert np.allclose(scan.rotation @ scan.rotation.T, np.eye(3))
    assert np.isclose(np.linalg.det(scan.rotation), 1.0)
    expected = scan.scale * closed.vertices @ scan.rotation.T + scan.translation
    assert np.allclose(scan.truth, expected)
    for name, position in scan.landmarks.items():
        error = np.linalg.norm(position - scan.truth[closed.landmarks[name]]) / scale
        assert error < 5.0 * settings.landmark_sigma
    extent = np.ptp(scan.vertices @ scan.rotation, axis=0) / scale
    assert 140.0 < extent[0] < 200.0


def test_source_units_are_converted(closed):
    settings = ScannerOptions(units="mm")
    in_mm = virtual_scan(closed.vertices, closed.faces, settings=settings, seed=5)
    in_cm = virtual_scan(closed.vertices / 10.0, closed.faces, settings=settings, seed=5,
                         source_units="cm")
    assert np.isclose(in_cm.scale, 10.0)
    assert np.allclose(in_mm.vertices, in_cm.vertices) and np.allclose(in_mm.truth, in_cm.truth)


def test_pinhole_projection(closed):
    settings = ScannerOptions(projection="pinhole", camera_distance=500.0)
    scan = virtual_scan(closed.vertices, closed.faces, settings=settings, seed=4)
    distance = _surface_distance_mm(scan)
    assert np.quantile(distance, 0.99) < 3 * settings.noise_sigma
    assert scan.visible[closed.regions["face"]].mean() > 0.85


def test_scans_are_deterministic(closed):
    first = virtual_scan(closed.vertices, closed.faces, closed.landmarks, seed=11)
    second = virtual_scan(closed.vertices, closed.faces, closed.landmarks, seed=11)
    other = virtual_scan(closed.vertices, closed.faces, closed.landmarks, seed=12)
    for name in ("vertices", "faces", "truth", "visible", "rotation", "translation"):
        assert np.array_equal(getattr(first, name), getattr(second, name))
    assert all(np.array_equal(first.landmarks[k], second.landmarks[k]) for k in first.landmarks)
    assert not np.array_equal(first.truth, other.truth)


def test_head_and_scan_are_fast():
    start = time.perf_counter()
    head = reference_head("open")
    virtual_scan(head.vertices, head.faces, head.landmarks, seed=0)
    assert time.perf_counter() - start < 5.0


def test_scanning_ict_facekit(ict):
    vertices = ict.head()[:FACE_VERTEX_COUNT]
    landmarks = {"nose_tip": int(ict.landmarks_multipie68[30])}
    scan = virtual_scan(vertices, ict.face_faces(), landmarks, seed=9, source_units="cm")
    assert np.isclose(scan.scale, 10.0 / MILLIMETRES_PER_UNIT[scan.units])
    assert 0.5 < scan.visible.mean() < 0.9
    distance = _surface_distance_mm(scan)
    assert np.quantile(distance, 0.99) < 3 * ScannerOptions().noise_sigma


def test_scanning_ict_facekit_sees_the_eyelids_without_render_helpers(ict):
    scanned = ict.scanned_faces()
    assert scanned[scanned >= 0].max() == 24590
    corner = ict.neutral[ict.landmarks_multipie68[[36, 39]]].mean(axis=0)
    eye = np.linalg.norm(ict.neutral[:FACE_VERTEX_COUNT] - corner, axis=1) < 2.0
    landmarks = {"nose_tip": int(ict.landmarks_multipie68[30])}
    seen = [virtual_scan(ict.head(), faces, landmarks, seed=9, source_units="cm")
            .visible[:FACE_VERTEX_COUNT] for faces in (ict.faces, scanned)]
    assert seen[1][eye].mean() > seen[0][eye].mean() + 0.15
