"""Blender's own bake (Cycles, CPU, diffuse colour, selected to active): the texture peer.

Run by ``benchmarks/texture.py`` in its own process, with the Python that has
``bpy`` (``.venv/bin/python``)::

    python benchmarks/texture_bake.py INPUT.npz OUTPUT.npz

``INPUT.npz`` holds ``scan_vertices (s, 3)``, ``scan_triangles (g, 3)``,
``scan_corner_uv (g, 3, 2)``, ``scan_image (h, w, 3)`` float in [0, 1] (row 0
at the top), ``target_vertices (n, 3)``, ``target_triangles (t, 3)``,
``target_corner_uv (t, 3, 2)``, ``size ()``, ``cage_extrusion ()`` (scene
units), ``max_ray_distance ()`` and ``samples ()``. The scan is textured with
its image (Image Texture node, linear interpolation, Non-Color so no colour
management touches the values), the target gets an empty float image of
``size`` x ``size`` as the active node, and ``bpy.ops.object.bake`` writes the
scan's diffuse colour into it. ``OUTPUT.npz`` gets ``texture (size, size, 3)``
(row 0 at the top) and ``bake_seconds`` (the bake operator alone) and
``setup_seconds`` (scene building).
"""

import sys
import time

import bpy
import numpy as np


def build_mesh(name, vertices, triangles, corner_uv):
    """A mesh object from arrays, built with ``foreach_set``."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.astype(np.float32).ravel())
    mesh.loops.add(triangles.size)
    mesh.loops.foreach_set("vertex_index", triangles.astype(np.int32).ravel())
    mesh.polygons.add(len(triangles))
    mesh.polygons.foreach_set("loop_start", np.arange(0, triangles.size, 3, dtype=np.int32))
    mesh.update()
    layer = mesh.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", corner_uv.astype(np.float32).ravel())
    mesh.validate()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def float_image(name, pixels_rgb):
    """A float, Non-Color Blender image from an (h, w, 3) array with row 0 at the top."""
    height, width = pixels_rgb.shape[:2]
    image = bpy.data.images.new(name, width, height, alpha=True, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    rgba = np.ones((height, width, 4), dtype=np.float32)
    rgba[..., :3] = pixels_rgb[::-1]
    image.pixels.foreach_set(rgba.ravel())
    return image


def textured_material(name, image, active):
    """A material with an Image Texture node.

    The scan's (``active`` False) drives a plain Diffuse BSDF, so the baked
    diffuse colour is the image colour itself (a Principled BSDF would scale
    it by its specular energy compensation). The target's node is the active
    one, the bake destination.
    """
    material = bpy.data.materials.new(name)
    if material.node_tree is None:
        material.use_nodes = True
    nodes = material.node_tree.nodes
    for node in list(nodes):
        nodes.remove(node)
    texture = nodes.new("ShaderNodeTexImage")
    texture.image = image
    texture.interpolation = "Linear"
    texture.extension = "EXTEND"
    if active:
        nodes.active = texture
        texture.select = True
        return material
    diffuse = nodes.new("ShaderNodeBsdfDiffuse")
    output = nodes.new("ShaderNodeOutputMaterial")
    links = material.node_tree.links
    links.new(texture.outputs["Color"], diffuse.inputs["Color"])
    links.new(diffuse.outputs["BSDF"], output.inputs["Surface"])
    return material


def main(source, destination):
    start = time.perf_counter()
    data = dict(np.load(source))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(data["samples"])
    scene.render.bake.margin = 0
    scan = build_mesh("scan", data["scan_vertices"], data["scan_triangles"], data["scan_corner_uv"])
    target = build_mesh("target", data["target_vertices"], data["target_triangles"],
                        data["target_corner_uv"])
    size = int(data["size"])
    scan.data.materials.append(textured_material("scan", float_image("scan", data["scan_image"]),
                                                 active=False))
    baked = float_image("baked", np.zeros((size, size, 3), dtype=np.float32))
    target.data.materials.append(textured_material("target", baked, active=True))
    for obj in scene.objects:
        obj.select_set(obj is scan)
    target.select_set(True)
    bpy.context.view_layer.objects.active = target
    setup = time.perf_counter() - start
    clock = time.perf_counter()
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"COLOR"}, use_selected_to_active=True,
                        cage_extrusion=float(data["cage_extrusion"]),
                        max_ray_distance=float(data["max_ray_distance"]), margin=0,
                        target="IMAGE_TEXTURES")
    seconds = time.perf_counter() - clock
    pixels = np.empty(size * size * 4, dtype=np.float32)
    baked.pixels.foreach_get(pixels)
    texture = pixels.reshape(size, size, 4)[::-1, :, :3]
    np.savez(destination, texture=texture, bake_seconds=seconds, setup_seconds=setup)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
