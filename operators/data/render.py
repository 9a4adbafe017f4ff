"""Headless preview renders with the Workbench engine (seconds, no GPU needed)."""

import tempfile
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

from ...facemorph_addon.files.pictures import stack_pictures

ROW_RESOLUTION = (1600, 420)
MARGIN = 1.08


def world_bounds(objects):
    """Axis-aligned world bounding box ``(low (3,), high (3,))`` of mesh objects."""
    corners = np.array([obj.matrix_world @ Vector(corner) for obj in objects for corner in obj.bound_box])
    return corners.min(axis=0), corners.max(axis=0)


def ortho_scale(bounds, aspect):
    """Orthographic scale that frames every ``(low, high)`` box seen from the front."""
    return MARGIN * max(max(high[0] - low[0], (high[2] - low[2]) * aspect) for low, high in bounds)


def front_camera(low, high, scale):
    """An orthographic camera looking along +Y at the centre of the box ``low``-``high``."""
    centre, depth = (low + high) / 2, float(np.max(high - low))
    data = bpy.data.cameras.new("facemorph_preview")
    data.type, data.ortho_scale, data.clip_end = "ORTHO", scale, 4.0 * depth + scale
    camera = bpy.data.objects.new("facemorph_preview", data)
    camera.location = (centre[0], low[1] - depth - scale, centre[2])
    camera.rotation_euler = (np.pi / 2, 0.0, 0.0)
    bpy.context.scene.collection.objects.link(camera)
    return camera


def setup_workbench(resolution, color_type):
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    shading = scene.display.shading
    shading.light, shading.color_type, shading.show_cavity = "STUDIO", color_type, True


def render_still(path, objects, low, high, scale, resolution, color_type):
    """Render only ``objects`` (others hidden) through a front camera on the box."""
    scene = bpy.context.scene
    hidden = {obj: obj.hide_render for obj in scene.objects}
    for obj in scene.objects:
        obj.hide_render = obj not in objects
    setup_workbench(resolution, color_type)
    camera = front_camera(low, high, scale)
    scene.camera = camera
    try:
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
    finally:
        bpy.data.objects.remove(camera)
        for obj, state in hidden.items():
            obj.hide_render = state


def render_rows(path, rows, resolution=ROW_RESOLUTION):
    """Render rows of objects at one common scale and stack them into the PNG ``path``.

    Parameters
    ----------
    path : str or Path
    rows : list of (objects, color_type)
        ``color_type`` is Workbench's: ``"OBJECT"`` (each object's colour) or
        ``"VERTEX"`` (the active colour attribute, e.g. a heatmap).
    resolution : (int, int)
        Pixel size of each row.
    """
    bounds = [world_bounds(objects) for objects, _ in rows]
    low = np.min([b[0] for b in bounds], axis=0)
    high = np.max([b[1] for b in bounds], axis=0)
    scale = ortho_scale([(np.array([low[0], 0, b[0][2]]), np.array([high[0], 0, b[1][2]])) for b in bounds],
                        resolution[0] / resolution[1])
    with tempfile.TemporaryDirectory(prefix="facemorph-render-") as folder:
        pictures = []
        for index, ((objects, color_type), (row_low, row_high)) in enumerate(zip(rows, bounds)):
            picture = Path(folder) / f"row{index}.png"
            row_low, row_high = np.array([low[0], low[1], row_low[2]]), np.array([high[0], high[1], row_high[2]])
            render_still(picture, objects, row_low, row_high, scale, resolution, color_type)
            pictures.append(picture)
        stack_pictures(pictures, path)


def render_preview(path, objects, resolution=(1600, 600)):
    """Render ``objects`` from the front, each in its object colour, to the PNG ``path``."""
    render_rows(path, [(objects, "OBJECT")], resolution)
