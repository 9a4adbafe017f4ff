"""docs/demo.png, the README's picture: the preview ``bash dev demo`` renders, at half size.

Run ``bash dev demo -o out/demo`` first, then ``.venv/bin/python tools/demo_picture.py``
(or ``tools/demo_picture.py PREVIEW OUT``). The preview (1600 x 1260, transparent
background) is averaged over 2 x 2 pixel blocks, its colours weighted by their opacity so
the heads' edges do not darken, and kept transparent.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from skimage.io import imread
from skimage.transform import downscale_local_mean

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from facemorph_addon.files.pictures import save_picture  # noqa: E402
PREVIEW = ROOT / "out" / "demo" / "facemorph_demo.png"
PICTURE = ROOT / "docs" / "demo.png"


def half_size(picture):
    """An RGBA picture (H, W, 4) uint8 at half its size (H // 2, W // 2, 4) uint8."""
    rgba = picture[: picture.shape[0] // 2 * 2, : picture.shape[1] // 2 * 2].astype(np.float64) / 255.0
    alpha = downscale_local_mean(rgba[..., 3], (2, 2))
    colour = downscale_local_mean(rgba[..., :3] * rgba[..., 3:], (2, 2, 1))
    colour = np.divide(colour, alpha[..., None], out=np.zeros_like(colour), where=alpha[..., None] > 0)
    return (np.clip(np.dstack([colour, alpha]), 0.0, 1.0) * 255 + 0.5).astype(np.uint8)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("preview", nargs="?", type=Path, default=PREVIEW)
    parser.add_argument("output", nargs="?", type=Path, default=PICTURE)
    args = parser.parse_args()
    save_picture(args.output, half_size(imread(args.preview)))
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
