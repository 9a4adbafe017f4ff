"""Headless preview renders with the Workbench engine (about 2 s, no GPU needed)."""

import bpy
import numpy as np
from mathutils import Vector

from ..facemorph_addon.files import atomic_path


def world_bounds(objects):
    """Axis-aligned world bounding box ``(low (3,), high (3,))`` of mesh objects."""
    corners = np.array([obj.matrix_world @ Vector(corner) for obj in objects for corner in obj.bound_box])
    return corners.min(axis=0), corners.max(axis=0)


def front_camera(objects, aspect, margin=1.08):
    """An orthographic camera looking along +Y at ``objects``, framing them all."""
    low, high = world_bounds(objects)
    centre = (low + high) / 2
    width, height = high[0] - low[0], high[2] - low[2]
    distance = float(np.max(high - low))
    data = bpy.data.cameras.new("facemorph_preview")
    data.type = "ORTHO"
    data.ortho_scale = margin * max(width, height * aspect)
    data.clip_end = 3.0 * distance
    camera = bpy.data.objects.new("facemorph_preview", data)
    camera.location = (centre[0], low[1] - distance, centre[2])
    camera.rotation_euler = (np.pi / 2, 0.0, 0.0)
    bpy.context.scene.collection.objects.link(camera)
    return camera


def render_preview(path, objects, resolution=(1600, 600), color_type="OBJECT"):
    """Render ``objects`` from the front to a PNG at ``path`` with Workbench.

    ``color_type`` is Workbench's: ``"OBJECT"`` uses each object's colour,
    ``"ATTRIBUTE"`` the active colour attribute (heatmaps).
    """
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.color_type = color_type
    shading.show_cavity = True
    camera = front_camera(objects, resolution[0] / resolution[1])
    scene.camera = camera
    try:
        with atomic_path(path) as temporary:
            scene.render.filepath = str(temporary)
            bpy.ops.render.render(write_still=True)
    finally:
        bpy.data.objects.remove(camera)
