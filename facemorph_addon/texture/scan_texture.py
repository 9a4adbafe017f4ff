"""The texture registration of a scan (thesis 4.3, 4.6): the one entry point that Register
Scan, the ``register`` batch and the tests call.

A scan's colour is a :class:`ScanColour`: an image on texture coordinates, or per-vertex
colours. :func:`register_scan_texture` samples it at the registered surface, reconstructs
the scan's texture coordinates in the reference's ``eyes`` region (image-textured scans),
and fills the texels without colour by push-pull of the residual to the texture model's
approximation (plain push-pull without a model).
"""

from dataclasses import dataclass

import numpy as np

from ..geometry.mesh import median_edge_length
from .approximation import complete_with_model
from .registration import sample_scan_texture, sample_vertex_colors, vertex_colors_from_texture, vertex_mask_texels
from .warp import DEFAULT_TEXTURE_SIZE, uv_layout

MATCH_EDGE_FRACTION = 0.25
"""Registered vertices farther from the scan than this fraction of the reference's median
edge take no colour from it (they are filled)."""


@dataclass(frozen=True)
class ScanColour:
    """A scan's geometry and colour: an image on UVs or per-vertex colours (or neither).

    Attributes
    ----------
    vertices : ndarray, shape (s, 3)
    faces : ndarray, shape (g, 3) or (g, 4)
    uv : ndarray, shape (q, 2), optional
    uv_faces : ndarray, shape like ``faces``, optional
    image : ndarray, shape (h, w, 3), optional
        Floats in [0, 1], row 0 at the top.
    colors : ndarray, shape (s, 3), optional
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray = None
    uv_faces: np.ndarray = None
    image: np.ndarray = None
    colors: np.ndarray = None

    @property
    def has_colour(self):
        """Whether the scan has an image or vertex colours."""
        return self.image is not None or self.colors is not None

    def vertex_rgb(self):
        """Per-vertex RGB (s, 3): the colours, or the image read at the vertices' UVs; None
        without colour. Vertices used by no face get black (registration ignores them)."""
        if self.colors is not None or self.image is None:
            return self.colors
        return np.nan_to_num(vertex_colors_from_texture(self.image, self.uv, self.uv_faces, self.faces,
                                                        len(self.vertices)))


def register_scan_texture(colour, reference, result, size=DEFAULT_TEXTURE_SIZE, texture_model=None,
                          eyes=None):
    """The scan's colour in the reference's UV map.

    Parameters
    ----------
    colour : ScanColour
        With an image or colours.
    reference : Reference
        With ``uv`` and ``uv_faces``.
    result : RegistrationResult
        The scan's registration (its ``vertices`` in scan coordinates, ``no_data``,
        ``alignment``).
    size : int
        Side of the texture in texels.
    texture_model : TextureModel, optional
    eyes : ndarray, shape (n,), bool, optional
        Reference vertices whose scan texture coordinates are reconstructed.

    Returns
    -------
    RegisteredTexture or None
        None when the reference has no UVs or the scan no colour.
    """
    if reference.uv is None or not colour.has_colour:
        return None
    layout = uv_layout(reference.uv, reference.uv_faces, reference.faces, size)
    reach = {"valid": ~result.no_data, "max_distance": MATCH_EDGE_FRACTION * median_edge_length(
        reference.vertices, reference.faces) / result.alignment.transform.scale}
    if colour.image is not None:
        region = None if eyes is None else vertex_mask_texels(layout, eyes)
        sampled = sample_scan_texture(layout, result.vertices, colour.vertices, colour.faces, colour.uv,
                                      colour.uv_faces, colour.image, coordinate_region=region, **reach)
    else:
        sampled = sample_vertex_colors(layout, result.vertices, colour.vertices, colour.faces, colour.colors,
                                       **reach)
    return complete_with_model(sampled, layout, texture_model)[0]
