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


def save_picture(path, image):
    """Write a float (H, W, C) image in [0, 1], row 0 at the top, as an 8-bit PNG, atomically."""
    with atomic_path(path) as temporary:
        imsave(temporary, (np.clip(image, 0.0, 1.0) * 255 + 0.5).astype(np.uint8), check_contrast=False)
