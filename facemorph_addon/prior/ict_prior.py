"""The generic face prior built from ICT-FaceKit: face region, identity modes, blendshapes.

:func:`build_ict_prior` turns ICT-FaceKit (:mod:`facemorph_addon.models.ict`) into a
:class:`~facemorph_addon.models.model_file.FaceModel` in millimetres on ICT's face
sub-mesh (vertices 0 .. 9408):

- identity: the principal components of ICT's 100 identity modes restricted
  to the face region (ICT's modes are orthogonal on the whole head, not on the
  face), as many as explain :data:`IDENTITY_VARIANCE_FRACTION` of their
  variance there, each at +1 standard deviation (weights ~ N(0, 1));
- expression: ICT's 57 blendshapes (coefficients are blendshape weights),
  each also a named expression (a slider) under its ARKit name;
- landmarks: ICT's 68 Multi-PIE landmark vertices, named by
  :data:`MULTIPIE_NAMES` (the project's landmark names where they exist);
- regions: ``face`` (everything), ``eyes``, ``lips`` and ``mouth_interior``,
  found from the landmark contours (:func:`prior_regions`).

The result is deterministic: the same ICT files give the same arrays (signs of
the components are fixed by :func:`_fixed_signs`). Shape arrays are stored as
float32, which keeps the file small and is far below a micrometre.
"""

import numpy as np
from skimage.measure import points_in_poly

from ..models.ict import CENTIMETRES_TO_MILLIMETRES, FACE_VERTEX_COUNT, load_ict_facekit
from ..models.model_file import FaceModel, check_face_model, save_model
from ..models.ppca import PPCAModel

IDENTITY_VARIANCE_FRACTION = 0.98
"""Share of ICT's identity variance on the face region that the kept modes explain."""

MULTIPIE_NAMES = (
    "jaw_00", "jaw_01", "jaw_02", "jaw_03", "jaw_04", "jaw_05", "jaw_06", "jaw_07", "chin",
    "jaw_09", "jaw_10", "jaw_11", "jaw_12", "jaw_13", "jaw_14", "jaw_15", "jaw_16",
    "brow_right_outer", "brow_right_2", "brow_right_middle", "brow_right_4", "brow_right_inner",
    "brow_left_inner", "brow_left_4", "brow_left_middle", "brow_left_2", "brow_left_outer",
    "nasion", "nose_bridge_upper", "nose_bridge_lower", "nose_tip",
    "nose_ala_right", "nostril_right", "subnasale", "nostril_left", "nose_ala_left",
    "eye_outer_right", "eyelid_upper_right_outer", "eyelid_upper_right_inner", "eye_inner_right",
    "eyelid_lower_right_inner", "eyelid_lower_right_outer",
    "eye_inner_left", "eyelid_upper_left_inner", "eyelid_upper_left_outer", "eye_outer_left",
    "eyelid_lower_left_outer", "eyelid_lower_left_inner",
    "mouth_corner_right", "upper_lip_right_outer", "upper_lip_right_inner", "upper_lip_centre",
    "upper_lip_left_inner", "upper_lip_left_outer", "mouth_corner_left",
    "lower_lip_left_outer", "lower_lip_left_inner", "lower_lip_centre", "lower_lip_right_inner",
    "lower_lip_right_outer",
    "inner_lip_corner_right", "inner_upper_lip_right", "inner_upper_lip_centre",
    "inner_upper_lip_left", "inner_lip_corner_left", "inner_lower_lip_left",
    "inner_lower_lip_centre", "inner_lower_lip_right",
)
"""Names of the 68 Multi-PIE (iBUG) landmarks in their order; left and right are the person's.
Those of the project's reference landmarks (``operators.ops.landmark_tool``: the thesis's five,
nasion, subnasale, nose alae, lip centres, chin) are the same names as there."""

EYE_CONTOURS = {"right": range(36, 42), "left": range(42, 48)}
OUTER_LIP_CONTOUR = range(48, 60)
INNER_LIP_CONTOUR = range(60, 68)
EYE_REGION_GROWTH = 1.4
"""The eyes region is each eye's landmark contour scaled by this about its centre: the lids
and the rim of the eye opening."""


def region_pca(deltas, fraction):
    """Principal components of displacement modes, enough for ``fraction`` of their variance.

    Parameters
    ----------
    deltas : ndarray, shape (m, d)
        Modes at +1 standard deviation of independent N(0, 1) weights.
    fraction : float
        In (0, 1].

    Returns
    -------
    components : ndarray, shape (k, d)
        Orthogonal modes at +1 standard deviation of the same distribution,
        in decreasing variance, signs fixed by :func:`_fixed_signs`.
    explained : ndarray, shape (m,)
        Cumulative share of the variance of the first 1 .. m components.
    """
    _, singular, rows = np.linalg.svd(np.asarray(deltas, dtype=np.float64), full_matrices=False)
    explained = np.cumsum(singular ** 2) / np.sum(singular ** 2)
    count = int(np.searchsorted(explained, fraction - 1e-12) + 1)
    return _fixed_signs(singular[:count, None] * rows[:count]), explained


def _fixed_signs(components):
    """Each row (k, d) with its largest-magnitude entry positive (SVD signs are arbitrary)."""
    largest = components[np.arange(len(components)), np.argmax(np.abs(components), axis=1)]
    return components * np.where(largest < 0, -1.0, 1.0)[:, None]


def _float32_model(mean, components):
    """A PCA model (sigma2 = 0) with float32 components (d, k) and float64 mean (d,)."""
    components = np.asarray(components, dtype=np.float32)
    singular = np.linalg.svd(components.astype(np.float64), compute_uv=False)
    variances = np.sort(singular ** 2)[::-1]
    return PPCAModel(mean=np.asarray(mean, dtype=np.float64), components=components, sigma2=0.0,
                     variances=variances, spectrum=variances.copy())


def _inside(points_xy, contour_xy, growth=1.0):
    """Mask (n,) of 2D points inside a closed contour (c, 2) scaled by ``growth`` about its centre."""
    centre = contour_xy.mean(axis=0)
    return points_in_poly(points_xy, centre + growth * (contour_xy - centre))


def prior_regions(vertices, landmarks):
    """The ``face``, ``eyes``, ``lips`` and ``mouth_interior`` regions of ICT's face sub-mesh.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Neutral face in mm, Y up, looking along +Z.
    landmarks : ndarray, shape (68,)
        Multi-PIE landmark vertex indices.

    Returns
    -------
    dict of str to ndarray of bool, shape (n,)
        Regions on the front (``z`` above the mouth corners minus 25 mm)
        inside the landmark contours seen from the front: eyes (grown by
        :data:`EYE_REGION_GROWTH`), lips (inside the outer lip contour and
        not the mouth interior), mouth interior (inside the outer lip contour,
        behind the deepest inner lip landmark: the lining that turns into the mouth).
    """
    xy, depth = vertices[:, :2], vertices[:, 2]
    front = depth > vertices[landmarks[[48, 54]], 2].min() - 25.0
    eyes = np.zeros(len(vertices), dtype=bool)
    for contour in EYE_CONTOURS.values():
        eyes |= _inside(xy, xy[landmarks[list(contour)]], EYE_REGION_GROWTH)
    mouth = _inside(xy, xy[landmarks[list(OUTER_LIP_CONTOUR)]]) & front
    interior = mouth & (depth < vertices[landmarks[list(INNER_LIP_CONTOUR)], 2].min())
    return {"face": np.ones(len(vertices), dtype=bool), "eyes": eyes & front,
            "lips": mouth & ~interior, "mouth_interior": interior}


def build_ict_prior(ict, fraction=IDENTITY_VARIANCE_FRACTION):
    """The generic face prior from ICT-FaceKit (see the module docstring).

    Parameters
    ----------
    ict : IctFaceKit
        From :func:`~facemorph_addon.models.ict.load_ict_facekit`.
    fraction : float
        Identity variance share to keep.

    Returns
    -------
    model : FaceModel
        In mm; ``person_names`` is empty, ``expression_names`` ICT's 57.
    explained : float
        Share of ICT's identity variance on the face region that the kept
        identity modes explain.
    """
    n = FACE_VERTEX_COUNT
    scale = CENTIMETRES_TO_MILLIMETRES
    neutral = ict.neutral[:n] * scale
    identity, cumulative = region_pca(
        ict.identity_deltas[:, :n].reshape(len(ict.identity_deltas), -1) * scale, fraction)
    blendshapes = ict.expression_deltas[:, :n].reshape(len(ict.expression_deltas), -1) * scale
    blendshapes = blendshapes.astype(np.float32)
    keep = (ict.faces < n).all(axis=1)
    landmarks = {name: int(index) for name, index in zip(MULTIPIE_NAMES, ict.landmarks_multipie68)
                 if index < n}
    used_uv = np.unique(ict.uv_faces[keep][ict.uv_faces[keep] >= 0])
    uv_index = np.full(len(ict.uv), -1, dtype=np.int64)
    uv_index[used_uv] = np.arange(len(used_uv))
    uv_faces = np.where(ict.uv_faces[keep] >= 0, uv_index[ict.uv_faces[keep]], -1)
    model = FaceModel(
        identity=_float32_model(neutral.reshape(-1), identity.T),
        expression=_float32_model(np.zeros(3 * n), blendshapes.T),
        faces=ict.faces[keep], uv=ict.uv[used_uv], uv_faces=uv_faces, landmarks=landmarks,
        units="mm", expression_names=list(ict.expression_names),
        named_expressions=dict(zip(ict.expression_names, blendshapes)),
        region_masks=prior_regions(neutral, ict.landmarks_multipie68))
    check_face_model(model, "ICT face prior")
    return model, float(cumulative[identity.shape[0] - 1])


def make_ict_prior(ict_path, path):
    """Build the ICT prior from ICT-FaceKit's files and save it (compressed) to ``path``.

    Parameters
    ----------
    ict_path : str or Path
        ``ict_facekit_light_float32.npz`` or its folder.
    path : str or Path
        The model file to write.

    Returns
    -------
    model : FaceModel
    explained : float
        Identity variance share of the kept modes (see :func:`build_ict_prior`).
    """
    model, explained = build_ict_prior(load_ict_facekit(ict_path))
    save_model(path, model, compress=True)
    return model, explained
