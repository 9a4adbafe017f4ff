"""The intermediate images of a registration (the thesis tool's ``--debug``), as PNG files."""

from pathlib import Path

import numpy as np
from skimage.io import imsave

from ..files.atomic import atomic_path


def normals_picture(projection):
    """The normals image of a projection as RGB bytes (H, W, 3); void pixels black."""
    picture = np.clip((np.nan_to_num(projection.normals) + 1.0) * 127.5, 0, 255).astype(np.uint8)
    picture[projection.void] = 0
    return picture


def depth_picture(projection):
    """The radius image of a projection as grey bytes (H, W); void pixels black."""
    rho = np.where(projection.void, np.nan, projection.rho)
    low, high = np.nanmin(rho), np.nanmax(rho)
    grey = (np.nan_to_num((rho - low) / max(high - low, 1e-12), nan=0.0) * 255).astype(np.uint8)
    return grey


def flow_picture(flow):
    """The flow magnitude (pixels) as grey bytes (H, W), scaled to its 99th percentile."""
    magnitude = np.linalg.norm(flow, axis=-1)
    return (np.clip(magnitude / max(np.percentile(magnitude, 99), 1e-12), 0, 1) * 255).astype(np.uint8)


def debug_pictures(debug):
    """``{name: uint8 image}`` from ``RegistrationResult.debug``."""
    scan, correspondence = debug["scan"], debug["correspondence"]
    return {"scan_normals": normals_picture(scan), "scan_depth": depth_picture(scan),
            "approximation_normals": normals_picture(correspondence.approximation),
            "approximation_depth": depth_picture(correspondence.approximation),
            "flow_magnitude": flow_picture(correspondence.flow.flow)}


def save_debug_pictures(debug, folder, prefix):
    """Write the debug pictures as ``folder/<prefix>_<name>.png``; return their paths."""
    paths = []
    for name, picture in debug_pictures(debug).items():
        path = Path(folder) / f"{prefix}_{name}.png"
        with atomic_path(path) as temporary:
            imsave(temporary, picture, check_contrast=False)
        paths.append(path)
    return paths
