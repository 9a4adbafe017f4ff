"""The texture half of the approximation step (thesis 4.3), for registration and texture fill.

A texture model and the colour transform of 4.3 (gains, contrast ``M(gamma)``,
offset) are fit to a scan's colours by
:func:`facemorph_addon.texture.model.fit_texture_and_color`, in two places:

- :func:`fit_scan_colors`, inside registration: per reference vertex, the
  scan's projected colours at the model fit's image positions; the fitted
  colours join the optical flow's features (4.4, 6 channels);
- :func:`complete_with_model`, for the registered texture: the texels warped
  from the scan; the fitted texture is the approximation whose residual
  push-pull fills (4.6).

A ``"uv"`` model is used per vertex through :func:`vertex_texture_model`
(its mean and components read at the vertices' texture coordinates), a
``"vertex"`` model in the texture map through
:func:`facemorph_addon.texture.warp.vertex_color_texture`.

Colours are in the units of the scan (e.g. [0, 1]); textures are (H, W, 3)
in the reference UV layout, as in :mod:`facemorph_addon.texture.registration`.
"""

import numpy as np
from skimage.transform import resize

from ..models.ppca import PPCAModel
from .push_pull import DEFAULT_SWEEPS, push_pull
from .registration import complete_texture, vertex_colors_from_texture
from .model import TextureModel, TextureModelError, fit_texture_and_color
from .warp import vertex_color_texture

MIN_OBSERVED = 10
"""Fewest observed vertices or texels for a colour fit; fewer leave the fill plain."""


def vertex_texture_model(model, faces, n_vertices, uv=None, uv_faces=None):
    """The per-vertex version of a texture model (n vertices of the reference topology).

    Parameters
    ----------
    model : TextureModel
        A ``"vertex"`` model is returned as it is.
    faces : array_like, shape (f, 3) or (f, 4)
        Reference faces.
    n_vertices : int
    uv, uv_faces : array_like, optional
        The reference layout, used when a ``"uv"`` model does not store its own.

    Returns
    -------
    TextureModel
        Kind ``"vertex"``; mean and components of a ``"uv"`` model are sampled
        bilinearly at each vertex's texture coordinates (averaged over a seam).

    Raises
    ------
    TextureModelError
        If the model does not fit the topology or has no layout to read from.
    """
    if model.kind == "vertex":
        if tuple(model.texture_shape) != (n_vertices,):
            raise TextureModelError(f"texture model has {model.texture_shape[0]} vertices, the "
                                    f"reference {n_vertices}")
        return model
    layout = (model.uv, model.uv_faces) if model.uv is not None else (uv, uv_faces)
    if layout[0] is None:
        raise TextureModelError("texture model in UV space has no layout and the reference no UVs")
    ppca, k = model.ppca, model.n_components
    stacked = np.concatenate([ppca.mean[:, None], ppca.components], axis=1)
    channels = stacked.reshape(tuple(model.texture_shape) + (3 * (k + 1),))
    at_vertices = vertex_colors_from_texture(channels, *layout, faces, n_vertices)
    if not np.isfinite(at_vertices).all():
        raise TextureModelError("texture model: some reference vertices have no texture coordinate")
    at_vertices = at_vertices.reshape(n_vertices * 3, k + 1)
    vertex_ppca = PPCAModel(at_vertices[:, 0].copy(), at_vertices[:, 1:].copy(), ppca.sigma2,
                            ppca.variances, ppca.spectrum)
    return TextureModel(vertex_ppca, "vertex", (n_vertices,))


def fit_scan_colors(model, projection, vertices, observed):
    """Texture coefficients and colour transform of a scan's colours at posed model vertices.

    Parameters
    ----------
    model : TextureModel
        Per vertex (:func:`vertex_texture_model`).
    projection : Projection
        The scan rasterized on the cylinder frame, with RGB ``colors`` (H, W, 3).
    vertices : array_like, shape (n, 3)
        The posed model fit in the frame's coordinates (``ModelFit.vertices``).
    observed : array_like of bool, shape (n,)
        Vertices that see the scan (e.g. ``ModelFit.used``).

    Returns
    -------
    TextureFit or None
        ``texture`` (n, 3) is the approximation's colour at every vertex, in
        scan colour units; None when fewer than :data:`MIN_OBSERVED` vertices
        see scan colour.

    Raises
    ------
    ValueError
        If the projection has no colours or not three channels.
    """
    if projection.colors is None or projection.colors.shape[-1] != 3:
        raise ValueError("the scan's colour fit needs RGB scan colours (three channels)")
    xy, _ = projection.frame.to_image(np.asarray(vertices, dtype=np.float64))
    colors, seen = projection.sample(projection.colors, xy)
    observed = np.asarray(observed, dtype=bool) & seen
    if observed.sum() < MIN_OBSERVED:
        return None
    return fit_texture_and_color(model, colors, observed)


def texture_target(sampled, shape):
    """The scan colours of a sampled texture at a model's texture size, and where they are.

    Parameters
    ----------
    sampled : RegisteredTexture
        From :func:`facemorph_addon.texture.registration.sample_scan_texture` or
        :func:`facemorph_addon.texture.registration.sample_vertex_colors`.
    shape : tuple of int
        ``(h, w)`` of the model's textures.

    Returns
    -------
    target : ndarray, shape (h, w, 3)
        Area averages of the texels with colour; NaN where not ``observed``.
    observed : ndarray, shape (h, w), bool
        Model texels covered entirely by texels with colour.
    """
    known = (sampled.warped | sampled.recovered).astype(np.float64)[..., None]
    weight = _resized(known, shape)[..., 0]
    total = _resized(np.where(known > 0, np.nan_to_num(sampled.texture), 0.0), shape)
    observed = weight > 0.999
    target = np.where(observed[..., None], total / np.maximum(weight, 1e-9)[..., None], np.nan)
    return target, observed


def approximation_texture(model, sampled, layout, sweeps=DEFAULT_SWEEPS):
    """The model's approximation of a sampled texture in the reference map (thesis 4.3, 4.6).

    Parameters
    ----------
    model : TextureModel
        ``"uv"`` (in the reference layout) or ``"vertex"`` (reference topology).
    sampled : RegisteredTexture
        The texels with scan colour (NaN elsewhere).
    layout : UVLayout
        The reference layout at the output size.
    sweeps : int
        Push-pull sweeps for the margin of a per-vertex approximation.

    Returns
    -------
    texture : ndarray, shape (H, W, 3) or None
        ``transform(T(beta))`` at every texel; None when fewer than
        :data:`MIN_OBSERVED` model texels or vertices have colour.
    fit : TextureFit or None

    Raises
    ------
    TextureModelError
        If a ``"vertex"`` model has fewer vertices than the layout's mesh uses.
    """
    size = sampled.texture.shape[:2]
    if model.kind == "uv":
        target, observed = texture_target(sampled, tuple(model.texture_shape))
    else:
        n_vertices = model.texture_shape[0]
        if layout.triangles.max() >= n_vertices:
            raise TextureModelError(f"texture model has {n_vertices} vertices, the reference's "
                                    f"faces use {int(layout.triangles.max()) + 1}")
        target = vertex_colors_from_texture(sampled.texture, layout.uv, layout.uv_triangles,
                                            layout.triangles, n_vertices)
        observed = np.isfinite(target).all(axis=1)
    if observed.sum() < MIN_OBSERVED:
        return None, None
    fit = fit_texture_and_color(model, target, observed)
    if model.kind == "uv":
        return _resized(fit.texture, size), fit
    texture, covered = vertex_color_texture(layout, fit.texture)
    return push_pull(texture, covered, sweeps=sweeps), fit


def complete_with_model(sampled, layout, model=None, sweeps=DEFAULT_SWEEPS):
    """Fill a sampled texture by push-pull of its residual to the model approximation.

    Parameters
    ----------
    sampled : RegisteredTexture
    layout : UVLayout
    model : TextureModel, optional
        Without it (or without enough scan colour to fit it) the fill is plain push-pull.
    sweeps : int

    Returns
    -------
    texture : RegisteredTexture
        Every texel set (:func:`facemorph_addon.texture.registration.complete_texture`).
    fit : TextureFit or None
        The texture coefficients and colour transform of the approximation.
    """
    approximation, fit = (None, None) if model is None else \
        approximation_texture(model, sampled, layout, sweeps)
    return complete_texture(sampled, approximation, sweeps), fit


def _resized(image, shape):
    """``image`` (h, w, C) resized to ``shape`` (H, W), bilinear, area-averaged when shrinking."""
    if image.shape[:2] == tuple(shape):
        return image
    return resize(image, tuple(shape) + image.shape[2:], order=1, anti_aliasing=True)
