"""Coarse-to-fine optical flow with voids and mass-spring smoothing (thesis 4.4, A.3)."""

import numpy as np
import pytest
from scipy import ndimage

from facemorph_addon.registration.optical_flow import FlowError, _symmetric_eigen, optical_flow, smooth_flow

SIZE = 128
MARGIN = 16


def texture(channels=6, sigma=2.5, seed=0, size=SIZE):
    """Smooth random texture (size, size, channels) of unit standard deviation."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(size=(size, size, channels))
    image = ndimage.gaussian_filter(noise, (sigma, sigma, 0), mode="wrap")
    return image / image.std()


def pull(image, flow):
    """``image(p + flow(p))`` by cubic interpolation: the reference whose true flow is ``flow``."""
    coordinates = np.indices(flow.shape[:2], dtype=float) + np.moveaxis(flow, -1, 0)
    return np.stack([ndimage.map_coordinates(image[..., k], coordinates, order=3, mode="wrap")
                     for k in range(image.shape[-1])], axis=-1)


def constant(shift, size=SIZE):
    return np.broadcast_to(np.asarray(shift, dtype=float), (size, size, 2))


def interior(array):
    return array[MARGIN:-MARGIN, MARGIN:-MARGIN]


def flow_error(result, truth):
    return np.linalg.norm(result.flow - truth, axis=-1)


@pytest.mark.parametrize("shift", [(0.3, -0.45), (0.0, 0.7), (3.6, -5.2), (-6.5, 2.25)])
def test_shift_is_recovered(shift):
    moving = texture()
    truth = constant(shift)
    result = optical_flow(pull(moving, truth), moving)
    error = interior(flow_error(result, truth))
    assert error.mean() < 0.1
    assert np.percentile(error, 99) < 0.3
    assert interior(result.valid).mean() > 0.95


def test_flow_is_in_row_col_order():
    moving = texture(channels=3)
    result = optical_flow(pull(moving, constant((2.0, 0.0))), moving)
    np.testing.assert_allclose(interior(result.flow).mean(axis=(0, 1)), [2.0, 0.0], atol=0.05)


def test_smooth_nonrigid_warp_is_recovered():
    moving = texture()
    rows, cols = np.indices((SIZE, SIZE)) / SIZE
    truth = np.stack([3.0 * np.sin(2 * np.pi * cols) * np.cos(np.pi * rows),
                      2.5 * np.cos(2 * np.pi * rows + 1.0)], axis=-1)
    result = optical_flow(pull(moving, truth), moving)
    error = interior(flow_error(result, truth))
    assert error.mean() < 0.1
    assert np.percentile(error, 99) < 0.4


def test_voids_do_not_corrupt_the_flow_near_them():
    moving = texture()
    shift = np.array([2.3, -1.6])
    reference = pull(moving, constant(shift))
    rows, cols = np.indices((SIZE, SIZE))
    reference_void = (rows - 64) ** 2 + (cols - 50) ** 2 < 15 ** 2
    moving_void = (np.abs(rows - 30) < 8) & (np.abs(cols - 90) < 20)
    reference[reference_void] = np.nan
    moving = moving.copy()
    moving[moving_void] = 1e3
    result = optical_flow(reference, moving, reference_void, moving_void)

    moving_void_on_reference = pull(moving_void[..., None] * 1.0, constant(shift))[..., 0] > 0.5
    any_void = reference_void | moving_void_on_reference
    near = ~any_void & (ndimage.distance_transform_edt(~any_void) <= 6)
    near[:MARGIN] = near[-MARGIN:] = near[:, :MARGIN] = near[:, -MARGIN:] = False
    error = flow_error(result, constant(shift))
    assert error[near].mean() < 0.1
    assert np.percentile(error[near], 99) < 0.4
    assert not result.valid[reference_void].any()
    assert not result.valid[moving_void_on_reference].any()
    assert result.confidence[~result.valid].max() == 0.0


def test_flow_crosses_low_contrast_areas():
    rows, cols = np.indices((SIZE, SIZE))
    envelope = 0.5 * (1.0 + np.tanh((np.abs(cols - 64) - 28) / 3.0))
    moving = texture() * envelope[..., None]
    shift = (1.7, -2.4)
    result = optical_flow(pull(moving, constant(shift)), moving)
    flat = np.abs(cols - 64) < 16
    flat[:MARGIN] = flat[-MARGIN:] = False
    assert result.confidence[flat].max() == 0.0
    assert interior(result.confidence)[:, :8].min() == 1.0
    assert flow_error(result, constant(shift))[flat].mean() < 0.2


def test_channel_weights_silence_an_unmatched_channel():
    moving = texture(channels=3)
    shift = constant((1.5, 2.5))
    reference = pull(moving, shift)
    reference[..., 2] = texture(channels=1, seed=7)[..., 0]
    weighted = optical_flow(reference, moving, channel_weights=[1.0, 1.0, 0.0])
    plain = optical_flow(reference, moving)
    weighted_error = interior(flow_error(weighted, shift)).mean()
    assert weighted_error < 0.1
    assert interior(flow_error(plain, shift)).mean() > 2 * weighted_error


def test_identical_images_give_zero_flow_and_full_confidence():
    image = texture()
    result = optical_flow(image, image)
    assert np.abs(result.flow).max() < 1e-6
    assert interior(result.confidence).min() == 1.0


def edge_scene(size=64):
    """A flow jump at a strongly contrasted band, an edge fixing only rows, flat elsewhere."""
    rows, cols = np.indices((size, size))
    truth = np.stack([np.where(cols < size // 2, 0.0, 4.0), np.ones((size, size))], axis=-1)
    strong = np.abs(cols - (size / 2 - 0.5)) < 4
    edge = (rows > 8) & (rows < 20) & (cols > 45) & (cols < 60)
    tensor = np.zeros((size, size, 2, 2))
    tensor[strong] = 10.0 * np.eye(2)
    tensor[edge] = np.diag([10.0, 0.0])
    return truth, tensor, strong, edge


def test_smoothing_removes_noise_where_contrast_is_low():
    truth, tensor, strong, edge = edge_scene()
    rng = np.random.default_rng(0)
    flat = ~strong & ~edge
    noisy = truth + rng.normal(scale=0.5, size=truth.shape) * flat[..., None]
    smoothed = smooth_flow(noisy, tensor, threshold=1.0, stiffness=10.0)
    before = np.sqrt(np.mean((noisy - truth)[flat] ** 2))
    after = np.sqrt(np.mean((smoothed - truth)[flat] ** 2))
    assert after < before / 20


def test_smoothing_keeps_the_flow_at_strong_contrast():
    truth, tensor, strong, edge = edge_scene()
    smoothed = smooth_flow(truth, tensor, threshold=1.0, stiffness=10.0)
    assert np.abs(smoothed - truth)[strong].max() < 0.1 * 4.0
    jump = smoothed[:, 35, 0] - smoothed[:, 28, 0]
    assert jump.min() > 0.95 * 4.0


def test_smoothing_is_anisotropic_along_edges():
    truth, tensor, strong, edge = edge_scene()
    rng = np.random.default_rng(1)
    noisy = truth + rng.normal(scale=0.5, size=truth.shape) * edge[..., None]
    smoothed = smooth_flow(noisy, tensor, threshold=1.0, stiffness=10.0)
    noise = np.abs(noisy - truth)[edge].mean(axis=0)
    kept = np.abs(smoothed - noisy)[edge].mean(axis=0)
    cleaned = np.abs(smoothed - truth)[edge].mean(axis=0)
    assert kept[0] < 0.25 * noise[0]
    assert cleaned[1] < 0.1 * noise[1]


def test_smoothing_without_contrast_only_regularises():
    flow = np.random.default_rng(2).normal(size=(32, 32, 2))
    smoothed = smooth_flow(flow, np.zeros((32, 32, 2, 2)), threshold=1.0, maxiter=500)
    assert smoothed.std(axis=(0, 1)).max() < 0.1 * flow.std()


def test_input_errors_are_named():
    image = texture(channels=3, size=32)
    with pytest.raises(FlowError, match="same shape"):
        optical_flow(image, image[:16])
    broken = image.copy()
    broken[3, 4, 1] = np.nan
    with pytest.raises(FlowError, match="moving_image has 1 non-void pixels with NaN"):
        optical_flow(image, broken)
    void = np.zeros((32, 32), dtype=bool)
    void[3, 4] = True
    optical_flow(image, broken, moving_void=void)
    with pytest.raises(FlowError, match=r"reference_void must have shape \(32, 32\)"):
        optical_flow(image, image, reference_void=void[:10])
    with pytest.raises(FlowError, match="void everywhere"):
        optical_flow(image, image, reference_void=np.ones((32, 32), dtype=bool))
    with pytest.raises(FlowError, match="channel_weights must be 3"):
        optical_flow(image, image, channel_weights=[1.0, -1.0, 1.0])
    with pytest.raises(FlowError, match="levels must be a positive integer"):
        optical_flow(image, image, levels=0)
    with pytest.raises(FlowError, match="order must be 1"):
        optical_flow(image, image, order=2)


def test_flow_on_face_normals_follows_the_vertex_correspondence(ict):
    """Reference head vs another ICT identity, both projected: the flow on the normals
    moves each reference vertex most of the way to where the same vertex is projected."""
    from facemorph_addon.geometry.cylindrical import cylinder_frame, project
    from facemorph_addon.models.ict import FACE_VERTEX_COUNT

    faces = ict.face_faces()
    reference_head = ict.head()[:FACE_VERTEX_COUNT]
    moving_head = ict.head(identity=np.random.default_rng(3).normal(size=20))[:FACE_VERTEX_COUNT]
    frame = cylinder_frame(reference_head, faces, max_side=256)
    reference, moving = project(frame, reference_head, faces), project(frame, moving_head, faces)
    result = optical_flow(np.nan_to_num(reference.normals), np.nan_to_num(moving.normals),
                          reference.void, moving.void)

    start, _ = frame.to_image(reference_head)
    end, _ = frame.to_image(moving_head)
    rows_cols = (start[:, ::-1] - 0.5).T
    truth = (end - start)[:, ::-1]
    flow = np.stack([ndimage.map_coordinates(result.flow[..., k], rows_cols, order=1)
                     for k in range(2)], axis=-1)
    depth = ndimage.distance_transform_edt(~reference.void)
    inner = ndimage.map_coordinates(depth, rows_cols, order=0) > MARGIN
    error = np.linalg.norm(flow - truth, axis=1)[inner]
    displacement = np.linalg.norm(truth, axis=1)[inner]
    assert np.median(displacement) > 2.0
    assert np.median(error) < 0.3 * np.median(displacement)
    assert error.mean() < 0.35 * displacement.mean()


def test_the_closed_form_eigen_decomposition_reconstructs_symmetric_tensors():
    rng = np.random.default_rng(2)
    gradients = rng.standard_normal((40, 30, 2, 3))
    tensors = gradients @ np.swapaxes(gradients, -1, -2)
    tensors[0, :3] = [np.eye(2), np.zeros((2, 2)), np.diag([1.0, 3.0])]
    eigenvalues, eigenvectors = _symmetric_eigen(tensors)
    np.testing.assert_allclose(eigenvalues, np.linalg.eigvalsh(tensors), atol=1e-12)
    rebuilt = eigenvectors @ (eigenvalues[..., :, None] * np.swapaxes(eigenvectors, -1, -2))
    np.testing.assert_allclose(rebuilt, tensors, atol=1e-12)
    np.testing.assert_allclose(np.swapaxes(eigenvectors, -1, -2) @ eigenvectors,
                               np.broadcast_to(np.eye(2), tensors.shape), atol=1e-12)
