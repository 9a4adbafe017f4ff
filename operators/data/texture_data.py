"""Textures between Blender and numpy: scan images and colours in (as the core's
:class:`~facemorph_addon.texture.scan_texture.ScanColour`), registered textures out.

Images in the core are float (H, W, C) arrays with row 0 at the top; Blender stores
pixels bottom row first, so rows are flipped on the way in and out.
"""

from pathlib import Path

import bpy
import numpy as np

from ...facemorph_addon.texture.scan_texture import ScanColour
from . import mesh_data


def material_image(obj):
    """The first image of an Image Texture node in the object's materials, or None."""
    for slot in obj.material_slots:
        material = slot.material
        if material is None or material.node_tree is None:
            continue
        for node in material.node_tree.nodes:
            if node.type == "TEX_IMAGE" and node.image is not None and node.image.size[0] > 0:
                return node.image
    return None


def image_pixels(image):
    """An image's RGB pixels as float (H, W, 3), row 0 at the top."""
    width, height = image.size
    pixels = np.empty(width * height * image.channels, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(height, width, image.channels)[::-1, :, :3].astype(np.float64)


def vertex_colors(mesh):
    """Per-vertex RGB (n, 3) from the active colour attribute (corner colours averaged), or None."""
    attribute = mesh.color_attributes.active_color
    if attribute is None:
        return None
    values = np.empty(len(attribute.data) * 4, dtype=np.float32)
    attribute.data.foreach_get("color", values)
    values = values.reshape(-1, 4)[:, :3].astype(np.float64)
    if attribute.domain == "POINT":
        return values
    corners = np.empty(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("vertex_index", corners)
    sums, counts = np.zeros((len(mesh.vertices), 3)), np.bincount(corners, minlength=len(mesh.vertices))
    np.add.at(sums, corners, values)
    return sums / np.maximum(counts, 1)[:, None]


def texture_source(scan):
    """The colour of a scan object (image texture on UVs, else colour attribute), or None."""
    vertices, faces = mesh_data.mesh_vertices(scan.data), mesh_data.mesh_faces(scan.data)
    image = material_image(scan)
    uv, uv_faces = mesh_data.mesh_uv(scan.data)
    if image is not None and uv is not None:
        return ScanColour(vertices, faces, uv, uv_faces, image=image_pixels(image))
    colors = vertex_colors(scan.data)
    return None if colors is None else ScanColour(vertices, faces, colors=colors)


def new_image(name, texture):
    """A Blender image holding ``texture`` (H, W, 3) floats in [0, 1], row 0 at the top."""
    height, width = texture.shape[:2]
    image = bpy.data.images.new(name, width, height, alpha=False)
    set_image_pixels(image, texture)
    return image


def set_image_pixels(image, texture):
    """Overwrite an image (of the texture's size) with ``texture`` (H, W, 3), row 0 at the top."""
    height, width = texture.shape[:2]
    rgba = np.concatenate([np.clip(texture, 0.0, 1.0), np.ones((height, width, 1))], axis=2)[::-1]
    image.pixels.foreach_set(rgba.astype(np.float32).ravel())
    image.update()
    if image.packed_file is not None:
        image.pack()


def textured_material(name, image):
    """A material whose base colour is ``image`` on the active UV map."""
    material = bpy.data.materials.new(name)
    if material.node_tree is None:
        material.use_nodes = True
    nodes = material.node_tree.nodes
    texture_node = nodes.new("ShaderNodeTexImage")
    texture_node.image = image
    shader = next(node for node in nodes if node.type == "BSDF_PRINCIPLED")
    material.node_tree.links.new(texture_node.outputs["Color"], shader.inputs["Base Color"])
    return material


def texture_folder(storage, folder):
    """The folder to save registered textures into, or None to pack them.

    ``storage`` is ``"PACK"`` or ``"SAVE"``; ``folder`` may be relative to the .blend
    file (``//``).

    Raises
    ------
    ValueError
        If ``folder`` is relative and the .blend file has never been saved, or it is empty.
    """
    if storage == "PACK":
        return None
    if not folder:
        raise ValueError("no Texture Folder is set to save the registered texture into: "
                         "choose one, or pack the texture")
    if folder.startswith("//") and not bpy.data.filepath:
        raise ValueError(f"Texture Folder '{folder}' is relative to the .blend file, which has not been "
                         "saved yet: save the .blend file first, choose an absolute folder, or pack the texture")
    return Path(bpy.path.abspath(folder))


def save_image_png(image, path):
    """Write ``image`` to the PNG file ``path`` and point the image at it (relative when possible)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image.filepath_raw = str(path)
    image.file_format = "PNG"
    image.save()
    image.filepath = bpy.path.relpath(str(path)) if bpy.data.filepath else str(path)


def apply_texture(obj, texture, save_path=None):
    """Give ``obj`` the registered texture as its only material; pack it, or save it as ``save_path`` (PNG)."""
    image = new_image(f"{obj.name}_texture", texture)
    if save_path is None:
        image.pack()
    else:
        save_image_png(image, save_path)
    obj.data.materials.clear()
    obj.data.materials.append(textured_material(f"{obj.name}_texture", image))
    obj.data.polygons.foreach_set("material_index", np.zeros(len(obj.data.polygons), dtype=np.int32))
    return image
