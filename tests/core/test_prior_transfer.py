"""Transfer of a face prior onto other topologies: known answers and bad input."""

import re
from dataclasses import replace

import numpy as np
import pytest

from facemorph_addon.geometry.mesh import (boundary_edges, bounding_box_diagonal, triangulate,
                                           unique_edges)
from facemorph_addon.models.model_file import ModelFileError, load_model, save_model
from facemorph_addon.prior import (TransferError, TransferOptions, load_prior, prior_reference,
                                   transfer_prior)
from facemorph_addon.registration import Reference, RegistrationError, register
from facemorph_addon.synthetic.remesh import sqrt3_remesh

THREE_SIGMA = 3.0


@pytest.fixture(scope="module")
def prior():
    return load_prior("ict")


@pytest.fixture(scope="module")
def size(prior):
    return bounding_box_diagonal(prior.identity.mean.reshape(-1, 3))


def all_fields(model):
    """Every displacement field (m, 3n) of a model: identity, expression, named."""
    return np.concatenate([model.identity.components.T, model.expression.components.T,
                           np.stack(list(model.named_expressions.values()))]).astype(np.float64)


@pytest.fixture(scope="module")
def remeshed(prior):
    """The prior's face remeshed (sqrt(3) split), its reference and the exactly interpolated fields."""
    vertices, faces, triangle, barycentric = sqrt3_remesh(prior.identity.mean.reshape(-1, 3),
                                                          prior.faces)
    corners = triangulate(prior.faces)[triangle]
    fields = all_fields(prior).reshape(-1, prior.n_vertices, 3)
    expected = np.einsum("vk,mvkc->mvc", barycentric, fields[:, corners])
    landmarks = dict(prior.landmarks)
    reference = Reference.from_mesh(vertices, faces, landmarks, name="remeshed ICT face")
    return reference, expected.reshape(len(fields), -1)


def test_transfer_onto_its_own_mesh_returns_the_prior(prior, size):
    transfer = transfer_prior(prior, prior_reference(prior), units="mm")
    assert transfer.matched.all() and transfer.unmatched_parts == []
    np.testing.assert_allclose(all_fields(transfer.model), all_fields(prior), atol=1e-6 * size)
    np.testing.assert_allclose(transfer.model.identity.mean, prior.identity.mean, atol=1e-6 * size)
    assert max(transfer.extrapolated_share.values()) == 0.0
    assert list(transfer.model.named_expressions) == list(prior.named_expressions)


def test_transfer_onto_a_remeshed_copy_interpolates_every_mode_exactly(prior, size, remeshed):
    reference, expected = remeshed
    transfer = transfer_prior(prior, reference, units="mm")
    assert transfer.model.n_vertices == len(reference.vertices) != prior.n_vertices
    assert transfer.matched.all()
    np.testing.assert_allclose(all_fields(transfer.model), expected, atol=1e-6 * size)


def test_registered_transfer_onto_a_remeshed_copy_is_within_a_third_of_a_millimetre(prior,
                                                                                     remeshed):
    reference, expected = remeshed
    transfer = transfer_prior(prior, reference, units="mm",
                              options=TransferOptions(detect_coincident=False))
    assert transfer.registration is not None
    error = (all_fields(transfer.model) - expected).reshape(len(expected), -1, 3) * THREE_SIGMA
    rms = np.sqrt(np.mean(np.sum(error ** 2, axis=2)))
    assert rms < 0.3


def extended_face(prior, ring_mm=40.0, ring_count=8):
    """The prior's face with a flat collar of quads around its outer boundary (a 'neck' the
    prior does not cover) and a loose cube (an 'eyeball' of another part)."""
    vertices = prior.identity.mean.reshape(-1, 3)
    faces = triangulate(prior.faces)
    edges = boundary_edges(faces)
    loop_vertices = np.unique(edges)
    centre = vertices.mean(axis=0)
    outer = loop_vertices[np.argsort(-np.linalg.norm(vertices[loop_vertices] - centre, axis=1))]
    keep = set(outer[:len(outer) // 2].tolist())
    border = np.array([edge for edge in edges if edge[0] in keep and edge[1] in keep])
    rows, new_faces, extra = [vertices], [], len(vertices)
    previous = {int(v): int(v) for v in np.unique(border)}
    for ring in range(1, ring_count + 1):
        current = {}
        for v in previous:
            direction = vertices[v] - centre
            direction[1] = 0.0
            direction /= max(np.linalg.norm(direction), 1e-9)
            current[v] = extra
            rows.append(vertices[v][None] + direction * ring_mm * ring / ring_count
                        - np.array([0.0, 0.0, 5.0 * ring]))
            extra += 1
        for a, b in border:
            new_faces += [(previous[int(b)], previous[int(a)], current[int(a)]),
                          (previous[int(b)], current[int(a)], current[int(b)])]
        previous = current
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]) * 10.0 + centre
    cube_faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                           [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]) + extra
    rows.append(cube)
    all_faces = np.concatenate([faces, np.asarray(new_faces), cube_faces])
    return np.concatenate(rows), all_faces, extra


def test_outside_the_prior_the_modes_fade_smoothly_and_loose_parts_are_reported(prior):
    vertices, faces, first_cube = extended_face(prior)
    reference = Reference.from_mesh(vertices, faces, dict(prior.landmarks), name="extended face")
    options = TransferOptions(fade_distance=0.1)
    transfer = transfer_prior(prior, reference, units="mm", options=options)
    assert transfer.unmatched_parts == [8]
    assert transfer.matched[:prior.n_vertices].mean() > 0.99
    fields = all_fields(transfer.model).reshape(-1, len(vertices), 3)
    assert np.abs(fields[:, first_cube:]).max() == 0.0
    collar = np.arange(prior.n_vertices, first_cube)
    assert (~transfer.matched[collar]).mean() > 0.8
    on_face = fields[0, :prior.n_vertices]
    edges = unique_edges(faces)
    slopes = (np.linalg.norm(fields[0][edges[:, 0]] - fields[0][edges[:, 1]], axis=1)
              / np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1))
    inside = (edges < prior.n_vertices).all(axis=1)
    assert slopes[~inside].max() <= 2.0 * slopes[inside].max()
    assert np.linalg.norm(fields[0][collar], axis=1).max() <= np.linalg.norm(on_face, axis=1).max()
    assert 0.0 < transfer.extrapolated_share["identity_00"] < 0.5


def test_landmarks_the_prior_does_not_know_are_named_and_a_mapping_fixes_them(prior):
    renamed = {f"my_{name}": index for name, index in prior.landmarks.items()}
    reference = replace(prior_reference(prior), landmarks=renamed, name="renamed face")
    with pytest.raises(TransferError, match=r"no counterpart for my_brow_left_2, .*, my_brow_right_outer and "
                                            r"58 more; the prior's landmarks are brow_left_2, "):
        transfer_prior(prior, reference, units="mm")
    mapping = {f"my_{name}": name for name in ("nose_tip", "eye_outer_left", "eye_outer_right",
                                               "mouth_corner_left", "mouth_corner_right")}
    transfer = transfer_prior(prior, reference, units="mm",
                              options=TransferOptions(landmark_map=mapping))
    assert transfer.matched.all() and "my_chin" in transfer.ignored_landmarks


def test_a_reference_the_prior_does_not_fit_is_named_in_the_prior_s_terms_not_a_scan_s(prior):
    head = prior_reference(prior)
    names = sorted(head.landmarks)
    shifted = dict(zip(names, [head.landmarks[name] for name in names[3:] + names[:3]]))
    reference = replace(head, landmarks=shifted, name="reference 'mislabelled.json'")
    with pytest.raises(TransferError) as refused:
        transfer_prior(prior, reference, units="mm")
    message = str(refused.value)
    assert message.startswith("the prior does not fit reference 'mislabelled.json': the landmarks "
                              "do not match the prior's (RMS residual ")
    assert "; the reference is not a face like the prior or the landmarks are mislabelled" in message
    assert "scan" not in message and message.count("mislabelled.json") == 1
    listed = re.search(r"residual per landmark, largest first: (.*) and (\d+) more$", message)
    assert listed is not None and "{" not in message, message
    residuals = [float(entry.rsplit(" ", 1)[1]) for entry in listed[1].split(", ")]
    assert len(residuals) == 10 and residuals == sorted(residuals, reverse=True)
    assert int(listed[2]) == len(names) - 10
    positions = {name: reference.vertices[index] for name, index in shifted.items()}
    with pytest.raises(RegistrationError, match="the scan is not a face like the reference"):
        register(reference.vertices, reference.faces, positions, prior_reference(prior), prior)


def test_a_reference_far_off_in_scale_is_refused(prior):
    head = prior_reference(prior)
    reference = replace(head, vertices=head.vertices * 100.0, name="hundredfold face")
    with pytest.raises(TransferError, match="100 times the prior's size"):
        transfer_prior(prior, reference, units="mm")


def test_a_prior_file_of_another_version_is_refused(prior, tmp_path):
    path = tmp_path / "prior.npz"
    save_model(path, prior)
    with np.load(path) as data:
        arrays = dict(data)
    arrays["format_version"] = np.array(99)
    np.savez(path, **arrays)
    with pytest.raises(ModelFileError, match="version"):
        load_model(path)
