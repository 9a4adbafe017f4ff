"""Texture registration of one scan (thesis section 4.6).

The steps of the thesis, in its order:

1. locate every registered reference vertex on the scan surface and give it
   the scan's texture coordinate there (:mod:`facemorph_addon.texture.warp`);
2. *texture-coordinate reconstruction*: in a chosen region (e.g. the eyes,
   where the scanner saw colour but no surface) the per-texel scan
   coordinates are filled by push-pull, so the original image is used there
   too;
3. *texture warping*: every texel with a scan coordinate samples the scan
   image;
4. *texture reconstruction*: the remaining texels are filled by push-pull of
   the residual to the approximation texture (:mod:`facemorph_addon.texture.push_pull`).

Scans coloured per vertex go through :func:`register_vertex_colors`: the scan
colours are interpolated at the located points and then in the reference
triangles, and filled in the same way. The model approximation of step 4
comes from :mod:`facemorph_addon.texture.approximation`.

Textures are float (H, W, 3) images in the UV convention of
:mod:`facemorph_addon.texture.warp` (Blender's: v up, row 0 at the top),
colours in the units of the scan image (uint8 and uint16 become [0, 1]).
"""

from dataclasses import dataclass, replace

import numpy as np

from ..geometry.mesh import vertex_normals
from .push_pull import DEFAULT_SWEEPS, push_pull
from ..geometry.raster import interpolate
from ..geometry.closest_points import locate_on_surface
from .warp import (sample_texture, scan_texture_coordinates, vertex_color_texture,
                   vertex_colors_on_surface, warp_texture)


@dataclass(frozen=True)
class RegisteredTexture:
    """A scan's texture in the reference texture map.

    Attributes
    ----------
    texture : ndarray, shape (H, W, 3)
        Complete texture (every texel, including the margin outside the layout).
    warped : ndarray, shape (H, W), bool
        Texels sampled from the scan through the registered surface.
    recovered : ndarray, shape (H, W), bool
        Texels sampled from the scan image at reconstructed texture coordinates.
    filled : ndarray, shape (H, W), bool
        Texels of the reference layout filled by push-pull.
    texel_uv : ndarray, shape (H, W, 2)
        Scan texture coordinate of the warped and recovered texels, NaN elsewhere.
    """

    texture: np.ndarray
    warped: np.ndarray
    recovered: np.ndarray
    filled: np.ndarray
    texel_uv: np.ndarray


def vertex_mask_texels(layout, mask):
    """Texels (H, W) of the reference triangles with a corner in a vertex mask (n,)."""
    mask = np.asarray(mask, dtype=bool)
    raster = layout.raster
    selected = mask[layout.triangles].any(axis=1)
    return raster.covered & selected[np.maximum(raster.triangle, 0)]


def fill_texture_coordinates(texel_uv, covered, region, sweeps=DEFAULT_SWEEPS):
    """Reconstruct scan texture coordinates inside ``region`` by push-pull (thesis 4.6).

    Parameters
    ----------
    texel_uv : array_like, shape (H, W, 2)
        Scan coordinates of the ``covered`` texels.
    covered : array_like of bool, shape (H, W)
    region : array_like of bool, shape (H, W)
        Where coordinates may be reconstructed: small holes of the scan
        surface whose colour the scan image still holds (the eyes).
    sweeps : int
        See :func:`facemorph_addon.texture.push_pull.push_pull`.

    Returns
    -------
    texel_uv : ndarray, shape (H, W, 2)
        With the reconstructed coordinates added.
    recovered : ndarray, shape (H, W), bool
        The texels of ``region`` that were not covered.
    """
    covered = np.asarray(covered, dtype=bool)
    recovered = np.asarray(region, dtype=bool) & ~covered
    texel_uv = np.array(texel_uv, dtype=np.float64)
    if not covered.any():
        return texel_uv, np.zeros_like(covered)
    if not recovered.any():
        return texel_uv, recovered
    window = _window(recovered)
    filled = push_pull(texel_uv[window], covered[window], sweeps=sweeps)
    texel_uv[window] = np.where(recovered[window][..., None], filled, texel_uv[window])
    return texel_uv, recovered


def _window(mask):
    """Slices of the bounding box of ``mask`` widened by its own size on each side.

    Diffusion into the box is decided by the values around it, so the
    coordinate fill runs on this window instead of the whole texture.
    """
    rows, columns = np.nonzero(mask)
    slices = []
    for values, length in ((rows, mask.shape[0]), (columns, mask.shape[1])):
        low, high = int(values.min()), int(values.max()) + 1
        pad = high - low
        slices.append(slice(max(low - pad, 0), min(high + pad, length)))
    return tuple(slices)


def sample_scan_texture(layout, points, scan_vertices, scan_faces, scan_uv, scan_uv_faces, image,
                        *, valid=None, coordinate_region=None, max_distance=np.inf,
                        normal_cos=None, sweeps=DEFAULT_SWEEPS):
    """Steps 1 - 3 of :func:`register_texture`: the texels with colour from the scan.

    Parameters are those of :func:`register_texture` but ``approximation``.

    Returns
    -------
    RegisteredTexture
        ``texture`` is NaN at the texels without colour, ``filled`` marks
        those of the layout, to be filled by :func:`complete_texture`.
    """
    normals = _registered_normals(layout, points, normal_cos)
    located = locate_on_surface(points, scan_vertices, scan_faces, valid, max_distance, normals,
                                normal_cos or 0.0)
    texel_uv, warped = scan_texture_coordinates(layout, points, located, scan_uv, scan_uv_faces,
                                                max_distance=max_distance, normals=normals,
                                                normal_cos=normal_cos or 0.0)
    recovered = np.zeros_like(warped)
    if coordinate_region is not None:
        texel_uv, recovered = fill_texture_coordinates(texel_uv, warped, coordinate_region, sweeps)
    known = warped | recovered
    return RegisteredTexture(warp_texture(texel_uv, known, image), warped, recovered,
                             layout.inside & ~known, texel_uv)  # NaN where not known


def _registered_normals(layout, points, normal_cos):
    """Unit vertex normals (n, 3) of the registered surface, or None when not matching normals."""
    if normal_cos is None:
        return None
    return vertex_normals(np.asarray(points, dtype=np.float64), layout.triangles)


def complete_texture(sampled, approximation=None, sweeps=DEFAULT_SWEEPS):
    """Step 4 of :func:`register_texture`: push-pull fill of the texels without colour.

    Parameters
    ----------
    sampled : RegisteredTexture
        From :func:`sample_scan_texture` (or :func:`register_vertex_colors`).
    approximation : array_like, shape (H, W, 3), optional
        The model's approximation texture; the residual to it is filled.
    sweeps : int

    Returns
    -------
    RegisteredTexture
        With every texel of ``texture`` set.
    """
    known = sampled.warped | sampled.recovered
    return replace(sampled, texture=push_pull(sampled.texture, known, approximation, sweeps))


def register_texture(layout, points, scan_vertices, scan_faces, scan_uv, scan_uv_faces, image, *,
                     valid=None, approximation=None, coordinate_region=None,
                     max_distance=np.inf, normal_cos=None, sweeps=DEFAULT_SWEEPS):
    """Register the texture of a texture-mapped scan onto the reference map.

    Parameters
    ----------
    layout : UVLayout
        The reference layout at the output size
        (:func:`facemorph_addon.texture.warp.uv_layout`).
    points : array_like, shape (n, 3)
        Registered reference vertices, in scan units and coordinates.
    scan_vertices : array_like, shape (s, 3)
    scan_faces : array_like, shape (g, 3) or (g, 4)
    scan_uv : array_like, shape (q, 2)
    scan_uv_faces : array_like, shape like ``scan_faces``
    image : array_like, shape (h, w[, C])
        The scan's texture image.
    valid : array_like of bool, shape (n,), optional
        Vertices with a correspondence on the scan; all by default.
    approximation : array_like, shape (H, W, 3), optional
        The model's approximation texture (thesis 4.3); its structure is kept
        where the scan has no colour. Without it the fill is plain push-pull.
    coordinate_region : array_like of bool, shape (H, W), optional
        Texels whose scan coordinates may be reconstructed
        (:func:`fill_texture_coordinates`, e.g. :func:`vertex_mask_texels`
        of the eye region).
    max_distance : float
        Vertices (and seam texels) farther than this from the scan have no
        correspondence, scan units.
    normal_cos : float, optional
        Match only scan triangles whose normal is within this cosine of the
        registered surface's (tells the walls of closed lips apart; both
        meshes must be oriented alike). None matches regardless of facing.
    sweeps : int
        Push-pull smoothing sweeps per level.

    Returns
    -------
    RegisteredTexture
    """
    sampled = sample_scan_texture(layout, points, scan_vertices, scan_faces, scan_uv,
                                  scan_uv_faces, image, valid=valid,
                                  coordinate_region=coordinate_region, max_distance=max_distance,
                                  normal_cos=normal_cos, sweeps=sweeps)
    return complete_texture(sampled, approximation, sweeps)


def sample_vertex_colors(layout, points, scan_vertices, scan_faces, scan_colors, *, valid=None,
                         max_distance=np.inf, normal_cos=None):
    """The texels with colour from a per-vertex coloured scan (:func:`register_vertex_colors`).

    Parameters are those of :func:`register_vertex_colors` but ``approximation`` and ``sweeps``.

    Returns
    -------
    RegisteredTexture
        ``texture`` is NaN at the texels without colour, ``recovered`` is
        empty and ``texel_uv`` all NaN.
    """
    located = locate_on_surface(points, scan_vertices, scan_faces, valid, max_distance,
                                _registered_normals(layout, points, normal_cos),
                                normal_cos or 0.0)
    colors = vertex_colors_on_surface(located, scan_colors, scan_faces)
    sampled, warped = vertex_color_texture(layout, colors)
    nowhere = np.full(warped.shape + (2,), np.nan)
    return RegisteredTexture(sampled, warped, np.zeros_like(warped), layout.inside & ~warped,
                             nowhere)


def register_vertex_colors(layout, points, scan_vertices, scan_faces, scan_colors, *, valid=None,
                           approximation=None, max_distance=np.inf, normal_cos=None,
                           sweeps=DEFAULT_SWEEPS):
    """Register the colours of a per-vertex coloured scan onto the reference map.

    The scan colours are interpolated at the closest points of the registered
    vertices and then linearly inside each reference triangle, so the detail
    is that of the reference's vertex spacing.

    Parameters
    ----------
    layout, points, scan_vertices, scan_faces
        As for :func:`register_texture`.
    scan_colors : array_like, shape (s, 3)
        Scan vertex colours.
    valid, approximation, max_distance, normal_cos, sweeps
        As for :func:`register_texture`.

    Returns
    -------
    RegisteredTexture
        ``recovered`` is empty and ``texel_uv`` all NaN.
    """
    sampled = sample_vertex_colors(layout, points, scan_vertices, scan_faces, scan_colors,
                                   valid=valid, max_distance=max_distance, normal_cos=normal_cos)
    return complete_texture(sampled, approximation, sweeps)


def vertex_colors_from_texture(texture, uv, uv_faces, faces, n_vertices):
    """Per-vertex colours (n, C) read from a texture map at the vertices' coordinates.

    A vertex on a UV seam has several coordinates; its colour is the mean of
    the samples at all of them.

    Parameters
    ----------
    texture : array_like, shape (H, W, C)
    uv : array_like, shape (u, 2)
    uv_faces : array_like, shape like ``faces``
    faces : array_like, shape (f, 3) or (f, 4)
    n_vertices : int

    Returns
    -------
    ndarray, shape (n, C)
        NaN for vertices used by no face.
    """
    faces = np.asarray(faces, dtype=np.int64)
    uv_faces = np.asarray(uv_faces, dtype=np.int64)
    used = faces >= 0
    samples = sample_texture(texture, np.asarray(uv, dtype=np.float64)[uv_faces[used]])
    total = np.zeros((n_vertices, samples.shape[1]))
    np.add.at(total, faces[used], samples)
    count = np.bincount(faces[used], minlength=n_vertices)[:, None]
    return np.divide(total, count, out=np.full_like(total, np.nan), where=count > 0)


def texture_points(layout, vertices):
    """3D point (H, W, 3) of each texel on a mesh in the reference topology; NaN outside."""
    return interpolate(layout.raster, vertices, layout.triangles)
