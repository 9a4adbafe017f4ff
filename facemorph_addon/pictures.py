"""Combining rendered pictures into one (PNG in, PNG out)."""

import numpy as np
from skimage.io import imread, imsave

from .files import atomic_path


def stack_pictures(paths, out_path):
    """Stack same-width pictures top to bottom into ``out_path`` (PNG, RGB or RGBA kept)."""
    pictures = [imread(path) for path in paths]
    widths = {picture.shape[1] for picture in pictures}
    if len(widths) != 1:
        raise ValueError(f"pictures to stack have different widths {sorted(widths)}")
    with atomic_path(out_path) as temporary:
        imsave(temporary, np.concatenate(pictures, axis=0), check_contrast=False)
