"""Texture model: PPCA of registered textures, its colour fit and its file (thesis 2.1, 4.3).

Two kinds of texture vectors, both flattened as ``(r0, g0, b0, r1, ...)`` so
that the PPCA code's "three values per item" masks (``ppca.observed_rows``)
apply per vertex or per texel:

- ``"vertex"``: per-vertex colours (n, 3) of meshes in the reference topology;
- ``"uv"``: texture maps (H, W, 3) in the reference UV layout, optionally
  downsampled (area averaging) to keep the model small.

:func:`fit_texture_and_color` is the texture half of the approximation step
(4.3): texture coefficients ``beta`` and colour transform ``gamma`` such that
``transform(T(beta))`` approximates the scan colours (posterior in ``beta``,
least squares in ``gamma``).

The texture-model file is a versioned ``.npz`` (no pickles), written
atomically:

========================  ==============  ======================================
key                       dtype, shape    meaning
========================  ==============  ======================================
``format_version``        int64 ()        :data:`FORMAT_VERSION`
``kind``                  str ()          ``"vertex"`` or ``"uv"``
``texture_shape``         int64 (1|2,)    ``(n,)`` vertices or ``(H, W)`` texels
``mean``                  float (d,)      PPCA model (see ``ppca``), d = 3 n or 3 H W
``components``            float (d, k)
``sigma2``                float64 ()
``variances``             float (k,)
``spectrum``              float (r,)
``uv``                    float (u, 2)    reference layout (optional, with uv_faces)
``uv_faces``              int64 (f, 3|4)
========================  ==============  ======================================
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from skimage.transform import resize

from .color_transform import (LUMINANCE, ColorTransform, apply_color_transform, contrast_matrix,
                              fit_color_transform)
from ..files import npz as npz_file
from ..files.atomic import atomic_path
from ..models.ppca import PPCAModel, check_ppca_model, fit_ppca, infer, reconstruct

FORMAT_VERSION = 1
"""Version of the layout written by :func:`save_texture_model`."""

KINDS = ("vertex", "uv")

_PPCA_FIELDS = ("mean", "components", "sigma2", "variances", "spectrum")
_REQUIRED = {"format_version", "kind", "texture_shape", *_PPCA_FIELDS}
_LAYOUT = {"uv", "uv_faces"}


class TextureModelError(ValueError):
    """A texture model or its file is unusable; the message names it and says why."""


@dataclass(frozen=True)
class TextureModel:
    """A PPCA model of textures.

    Attributes
    ----------
    ppca : PPCAModel
        Over flattened texture vectors of length ``3 * prod(texture_shape)``.
    kind : {"vertex", "uv"}
    texture_shape : tuple of int
        ``(n,)`` for per-vertex colours, ``(H, W)`` for texture maps.
    uv, uv_faces : ndarray, optional
        The reference UV layout of a ``"uv"`` model.
    """

    ppca: PPCAModel
    kind: str
    texture_shape: tuple
    uv: np.ndarray = None
    uv_faces: np.ndarray = None

    def __post_init__(self):
        check_texture_model(self)

    @property
    def n_components(self):
        """Number of retained components."""
        return self.ppca.n_components

    def texture(self, coefficients=None):
        """Texture(s) ``mean + C beta`` of shape ``texture_shape + (3,)``; a batch adds an axis."""
        if coefficients is None:
            vector = self.ppca.mean
        else:
            vector = reconstruct(self.ppca, coefficients)
        return vector.reshape(vector.shape[:-1] + tuple(self.texture_shape) + (3,))


def check_texture_model(model, name="texture model"):
    """Raise :class:`TextureModelError` unless the model's parts agree."""
    try:
        check_ppca_model(model.ppca, f"{name}: ppca")
    except ValueError as error:
        raise TextureModelError(str(error)) from error
    if model.kind not in KINDS:
        raise TextureModelError(f"{name}: kind must be one of {KINDS}, got {model.kind!r}")
    shape = tuple(int(s) for s in model.texture_shape)
    if len(shape) != (1 if model.kind == "vertex" else 2) or min(shape) <= 0:
        raise TextureModelError(f"{name}: texture_shape {shape} does not fit kind {model.kind!r}")
    if model.ppca.dim != 3 * int(np.prod(shape)):
        raise TextureModelError(f"{name}: model length {model.ppca.dim} is not 3 x {shape}")
    if (model.uv is None) != (model.uv_faces is None):
        raise TextureModelError(f"{name}: uv and uv_faces must be given together")
    if model.uv is not None:
        uv, uv_faces = np.asarray(model.uv), np.asarray(model.uv_faces)
        if uv.ndim != 2 or uv.shape[1:] != (2,) or uv.dtype.kind != "f" \
                or not np.isfinite(uv).all():
            raise TextureModelError(f"{name}: uv must be finite floats (u, 2), got {uv.shape}")
        if uv_faces.ndim != 2 or uv_faces.shape[1] not in (3, 4) \
                or uv_faces.dtype.kind not in "iu" or uv_faces.max(initial=-1) >= len(uv) \
                or uv_faces[:, :3].min(initial=0) < 0:
            raise TextureModelError(f"{name}: uv_faces must index uv, shape (f, 3|4)")


def texture_vectors(textures, size=None):
    """Flatten textures to PPCA rows, optionally downsampling texture maps.

    Parameters
    ----------
    textures : array_like, shape (m, n, 3) or (m, H, W, 3)
        Per-vertex colours or texture maps.
    size : int or tuple of int, optional
        Texture-map size ``(h, w)`` (or side) to downsample to, by area
        averaging; ignored for per-vertex colours.

    Returns
    -------
    vectors : ndarray, shape (m, d)
    texture_shape : tuple of int
    """
    textures = np.asarray(textures, dtype=np.float64)
    if textures.ndim not in (3, 4) or textures.shape[-1] != 3:
        raise ValueError(f"textures must have shape (m, n, 3) or (m, H, W, 3), got "
                         f"{textures.shape}")
    if textures.ndim == 4 and size is not None:
        shape = (size, size) if np.isscalar(size) else tuple(size)
        textures = np.stack([resize(t, shape + (3,), order=1, anti_aliasing=True)
                             for t in textures])
    return textures.reshape(len(textures), -1), textures.shape[1:-1]


def fit_texture_model(textures, n_components=None, size=None, uv=None, uv_faces=None):
    """Fit a PPCA texture model (thesis eq. 2.5) to registered textures.

    Parameters
    ----------
    textures : array_like, shape (m, n, 3) or (m, H, W, 3)
        Registered per-vertex colours or complete texture maps (filled).
    n_components : int, float or None
        As for :func:`facemorph_addon.models.ppca.fit_ppca`.
    size : int or tuple of int, optional
        Downsample texture maps to this size first.
    uv, uv_faces : array_like, optional
        The reference layout, stored with a ``"uv"`` model.

    Returns
    -------
    TextureModel
    """
    vectors, shape = texture_vectors(textures, size)
    kind = "vertex" if len(shape) == 1 else "uv"
    layout = (None, None) if uv is None else (np.asarray(uv, dtype=np.float64),
                                              np.asarray(uv_faces, dtype=np.int64))
    return TextureModel(fit_ppca(vectors, n_components), kind, tuple(shape), *layout)


def texture_coefficients(model, texture, observed=None):
    """Posterior coefficients ``beta`` (k,) of a texture (eq. 2.7; 3.1 with missing colours).

    Parameters
    ----------
    model : TextureModel
    texture : array_like, shape ``texture_shape + (3,)``
    observed : array_like of bool, shape ``texture_shape``, optional
        Vertices or texels with a colour; all by default.
    """
    texture = np.asarray(texture, dtype=np.float64)
    if texture.shape != tuple(model.texture_shape) + (3,):
        raise ValueError(f"texture must have shape {tuple(model.texture_shape) + (3,)}, "
                         f"got {texture.shape}")
    mask = None if observed is None else np.asarray(observed, dtype=bool).reshape(-1)
    return infer(model.ppca, texture.reshape(-1), mask)


@dataclass(frozen=True)
class TextureFit:
    """Result of :func:`fit_texture_and_color`.

    Attributes
    ----------
    coefficients : ndarray, shape (k,)
        Texture coefficients ``beta``.
    transform : ColorTransform
        Colour transform ``gamma`` from the model texture to the target.
    texture : ndarray, shape ``texture_shape + (3,)``
        The approximation ``transform(T(beta))`` at every vertex or texel.
    """

    coefficients: np.ndarray
    transform: ColorTransform
    texture: np.ndarray


def fit_texture_and_color(model, target, observed=None, iterations=5):
    """Fit texture coefficients and the colour transform to a target (thesis 4.3).

    Minimises ``|| transform(T(beta)) - target ||^2 + sigma2 |beta|^2`` (the
    PPCA posterior of ``beta``, eq. 2.7) over the observed colours. A few
    rounds of block coordinate descent give the start: for a fixed transform
    ``(A, a)`` the model is linear in ``beta`` with the transformed components
    ``A C`` (solved through the k x k normal equations); for a fixed texture
    the transform is :func:`fit_color_transform`. A joint Gauss-Newton
    (Levenberg-Marquardt) solve over ``beta``, gains, contrast and offset then
    converges where the alternation only creeps (the two blocks are coupled).

    Parameters
    ----------
    model : TextureModel
    target : array_like, shape ``texture_shape + (3,)``
        Scan colours at the reference vertices or texels.
    observed : array_like of bool, shape ``texture_shape``, optional
        Where the target has colour; by default where it is finite.
    iterations : int
        Rounds of the alternation before the joint solve.

    Returns
    -------
    TextureFit
    """
    target = np.asarray(target, dtype=np.float64)
    finite = np.isfinite(target).all(axis=-1)
    observed = finite if observed is None else np.asarray(observed, dtype=bool) & finite
    wanted = target[observed]
    mean = model.ppca.mean.reshape(-1, 3)[observed.reshape(-1)]
    components = model.ppca.components.reshape(-1, 3, model.n_components)[observed.reshape(-1)]
    transform = ColorTransform()
    coefficients = np.zeros(model.n_components)
    for _ in range(iterations):
        basis = np.einsum("ij,mjk->mik", transform.matrix, components)
        residual = wanted - apply_color_transform(mean, transform)
        coefficients = _posterior(basis, residual, model.ppca.sigma2)
        texture = mean + np.einsum("mjk,k->mj", components, coefficients)
        transform = fit_color_transform(texture, wanted)
    coefficients, transform = _joint_solve(mean, components, wanted, model.ppca.sigma2,
                                           coefficients, transform)
    return TextureFit(coefficients, transform,
                      apply_color_transform(model.texture(coefficients), transform))


def _posterior(basis, residual, sigma2):
    """``argmin |basis beta - residual|^2 + sigma2 |beta|^2`` through the k x k normal equations.

    ``basis`` is (m, 3, k) and ``residual`` (m, 3); the minimum-norm solution
    when the system is singular.
    """
    gram = np.einsum("mjk,mjl->kl", basis, basis) + sigma2 * np.eye(basis.shape[2])
    return np.linalg.lstsq(gram, np.einsum("mjk,mj->k", basis, residual), rcond=None)[0]


def _joint_solve(mean, components, wanted, sigma2, coefficients, transform):
    """Levenberg-Marquardt over ``(beta, gains, contrast, offset)`` from a start.

    ``mean`` (m, 3), ``components`` (m, 3, k) and ``wanted`` (m, 3) are the
    observed rows; the prior adds the residuals ``sqrt(sigma2) beta``.
    """
    k = components.shape[2]
    weight = np.sqrt(sigma2)

    def unpack(x):
        return x[:k], x[k:k + 3], x[k + 3], x[k + 4:]

    def colors(x):
        beta = unpack(x)[0]
        return mean + np.einsum("mjk,k->mj", components, beta)

    def residuals(x):
        beta, gains, contrast, offset = unpack(x)
        transformed = apply_color_transform(colors(x), ColorTransform(gains, contrast, offset))
        return np.concatenate([(transformed - wanted).ravel(), weight * beta])

    def jacobian(x):
        _, gains, contrast, _ = unpack(x)
        c = colors(x)
        chroma = c - (c @ LUMINANCE)[:, None]
        matrix = ColorTransform(gains, contrast).matrix
        rows = len(c) * 3
        contrasted = c @ contrast_matrix(contrast).T
        blocks = [np.einsum("ij,mjk->mik", matrix, components).reshape(rows, k),
                  (np.eye(3)[None] * contrasted[:, :, None]).reshape(rows, 3),
                  (gains * chroma).reshape(rows, 1),
                  np.tile(np.eye(3), (len(c), 1))]
        prior = np.hstack([weight * np.eye(k), np.zeros((k, 7))])
        return np.vstack([np.hstack(blocks), prior])

    start = np.concatenate([coefficients, transform.gains, [transform.contrast], transform.offset])
    solution = least_squares(residuals, start, jac=jacobian, method="lm").x
    beta, gains, contrast, offset = unpack(solution)
    return beta, ColorTransform(gains, float(contrast), offset)


def save_texture_model(path, model, compress=False):
    """Write a texture model to ``path`` (``.npz``) atomically.

    Raises
    ------
    TextureModelError
        If the model is inconsistent; nothing is written then.
    """
    check_texture_model(model, f"texture model to save to {path}")
    arrays = {"format_version": np.array(FORMAT_VERSION, dtype=np.int64),
              "kind": np.array(model.kind),
              "texture_shape": np.array(model.texture_shape, dtype=np.int64)}
    for name in _PPCA_FIELDS:
        arrays[name] = np.asarray(getattr(model.ppca, name))
    arrays["sigma2"] = np.array(model.ppca.sigma2, dtype=np.float64)
    if model.uv is not None:
        arrays["uv"] = np.asarray(model.uv)
        arrays["uv_faces"] = np.asarray(model.uv_faces, dtype=np.int64)
    with atomic_path(path) as temporary:
        (np.savez_compressed if compress else np.savez)(temporary, **arrays)


def load_texture_model(path):
    """Read a texture model written by :func:`save_texture_model`.

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    TextureModelError
        If the file is unreadable, of another version, or any array is
        missing, unexpected, of the wrong type or shape, or inconsistent
        (pickled objects are refused, never loaded).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"texture model file not found: {path}")
    arrays = _read_arrays(path)
    name = str(path)
    _check_keys(arrays, name)
    ppca = {field: _expect(arrays, field, "f", ndim, name)
            for field, ndim in zip(_PPCA_FIELDS, (1, 2, 0, 1, 1))}
    ppca["sigma2"] = float(ppca["sigma2"])
    layout = ((_expect(arrays, "uv", "f", 2, name), _expect(arrays, "uv_faces", "iu", 2, name))
              if "uv" in arrays else (None, None))
    try:
        return TextureModel(PPCAModel(**ppca), str(_expect(arrays, "kind", "U", 0, name)),
                            tuple(int(s) for s in _expect(arrays, "texture_shape", "iu", 1, name)),
                            *layout)
    except ValueError as error:
        raise TextureModelError(f"{name}: {error}") from error


def _read_arrays(path):
    return npz_file.read_arrays(path, TextureModelError, "facemorph texture model")


def _check_keys(arrays, name):
    npz_file.check_keys(arrays, name, TextureModelError, "facemorph texture model", FORMAT_VERSION,
                        _REQUIRED, (_LAYOUT,))


def _expect(arrays, key, kind, ndim, name):
    return npz_file.expect(arrays, key, kind, ndim, name, TextureModelError)
