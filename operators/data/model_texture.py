"""The texture model beside a face model (thesis 4.3, 4.6) and the model head's texture.

Build Model fits a texture model when every example carries a registered texture image
(Register Scan gives each result one), and writes it beside the model file as
``<model>.texture.npz``. The model head then shows the mean texture; Random Face and Fit
to Selected also set texture coefficients and update the head's image.
"""

from pathlib import Path

import bpy
import numpy as np

from ...facemorph_addon.texture.model import (fit_texture_model, load_texture_model, save_texture_model,
                                             texture_coefficients, texture_vectors)
from . import texture_data

MODEL_TEXTURE_SIZE = 256
"""Largest side of the model's textures: larger examples are downsampled before the PPCA fit."""
COEFFICIENTS_PROPERTY = "facemorph_texture_coefficients"


def texture_model_path(model_path):
    """``<model>.texture.npz`` beside the model file."""
    path = Path(model_path)
    return path.with_name(f"{path.stem}.texture.npz")


def example_textures(objects):
    """Textures (m, H, W, 3) of objects that all have an image of one size, else None."""
    images = [texture_data.material_image(obj) for obj in objects]
    if any(image is None for image in images) or len({tuple(image.size) for image in images}) != 1:
        return None
    return np.stack([texture_data.image_pixels(image) for image in images])


def build_texture_model(objects, uv, uv_faces, model_path):
    """Fit and save the texture model of textured examples; None if they are not all textured.

    Without textures, a texture model left beside ``model_path`` by an earlier build is removed.
    """
    textures = example_textures(objects)
    if textures is None or uv is None:
        texture_model_path(model_path).unlink(missing_ok=True)
        return None
    size = min(MODEL_TEXTURE_SIZE, *textures.shape[1:3])
    model = fit_texture_model(textures, size=size, uv=uv, uv_faces=uv_faces)
    save_texture_model(texture_model_path(model_path), model)
    return model


def texture_model_beside(model_path):
    """The texture model beside a model file (``//`` paths relative to the .blend), or None if there is none."""
    path = texture_model_path(bpy.path.abspath(str(model_path)))
    return load_texture_model(path) if path.is_file() else None


def head_texture_model(head, model_path_property):
    """The texture model beside a model head's model file, or None."""
    return texture_model_beside(head[model_path_property])


def show_texture(head, model, coefficients=None):
    """Show the model texture for ``coefficients`` (the mean if None) on the model head."""
    coefficients = np.zeros(model.n_components) if coefficients is None else np.asarray(coefficients)
    texture = model.texture(coefficients)
    image = texture_data.material_image(head)
    if image is None or tuple(image.size) != texture.shape[1::-1]:
        texture_data.apply_texture(head, texture)
    else:
        texture_data.set_image_pixels(image, texture)
    head[COEFFICIENTS_PROPERTY] = [float(value) for value in coefficients]


def random_texture(head, model, seed):
    """Random texture coefficients from the prior, shown on the head."""
    coefficients = np.random.default_rng(seed).standard_normal(model.n_components)
    show_texture(head, model, coefficients)


def fit_texture(head, model, target):
    """Texture coefficients of ``target``'s image (resized to the model's), shown on the head.

    Returns False when the target has no texture image.
    """
    image = texture_data.material_image(target)
    if image is None:
        return False
    vectors, _ = texture_vectors(texture_data.image_pixels(image)[None], tuple(model.texture_shape))
    texture = vectors[0].reshape(tuple(model.texture_shape) + (3,))
    show_texture(head, model, texture_coefficients(model, texture))
    return True

