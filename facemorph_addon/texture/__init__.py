"""Texture (thesis 4.3, 4.6): the texture registration of a scan (:func:`register_scan_texture`,
the one entry point), the reference's UV layout and warping a scan's image or vertex
colours onto it, push-pull filling, the texture model (PPCA of texture images) with its
colour transform, and the model's approximation of a scan's colours. (The front door
names no function after a submodule: ``texture.push_pull`` is the module.)
"""

from .approximation import complete_with_model, fit_scan_colors
from .color_transform import ColorTransform
from .model import TextureModel, TextureModelError, fit_texture_model, load_texture_model, save_texture_model
from .registration import RegisteredTexture, register_texture, register_vertex_colors
from .scan_texture import MATCH_EDGE_FRACTION, ScanColour, register_scan_texture
from .warp import uv_layout

__all__ = ["MATCH_EDGE_FRACTION", "ColorTransform", "RegisteredTexture", "ScanColour", "TextureModel",
           "TextureModelError", "complete_with_model", "fit_scan_colors", "fit_texture_model", "load_texture_model",
           "register_scan_texture", "register_texture", "register_vertex_colors", "save_texture_model",
           "uv_layout"]
