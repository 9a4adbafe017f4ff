"""Pictures as PNG files: stacking rendered rows, writing textures."""

import numpy as np
from skimage.io import imread, imsave

from .atomic import atomic_path


def stack_pictures(paths, out_path):
    """Stack same-width pictures top to bottom into ``out_path`` (PNG, RGB or RGBA kept)."""
    pictures = [imread(path) for path in paths]
    widths = {picture.shape[1] for picture in pictures}
    if len(widths) != 1:
        raise ValueError(f"pictures to stack have different widths {sorted(widths)}")
    with atomic_path(out_path) as temporary:
        imsave(temporary, np.concatenate(pictures, axis=0), check_contrast=False)


def eight_bit(image):
    """The 8-bit picture :func:`save_picture` writes of an image.

    Parameters
    ----------
    image : ndarray, shape (H, W, C)
        Floats in [0, 1] (clipped), or 8-bit already (returned as it is).

    Returns
    -------
    ndarray, shape (H, W, C), uint8
    """
    if image.dtype == np.uint8:
        return image
    return (np.clip(image, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)


def save_picture(path, image):
    """Write an (H, W, C) image, floats in [0, 1] or 8-bit (:func:`eight_bit`), row 0 at the
    top, as an 8-bit PNG, atomically."""
    with atomic_path(path) as temporary:
        imsave(temporary, eight_bit(image), check_contrast=False)
