"""Mesh files read through Blender's importers: a mesh file as arrays or as a scan with its
colour (the importer's temporary object is removed again), and arrays written as a mesh file.
Which files of a folder a command reads is :func:`~facemorph_addon.files.meshes.mesh_paths`."""

from pathlib import Path

import bpy

from ...facemorph_addon.files.meshes import mesh_paths
from ...facemorph_addon.texture.scan_texture import ScanColour
from . import mesh_data, texture_data


def scan_files(inputs):
    """The scan files of a command's scan arguments (files and folders;
    :func:`~facemorph_addon.files.meshes.mesh_paths` without register's outputs), at least one.

    Raises
    ------
    ValueError
        If the files and folders ``inputs`` name no scan file.
    """
    paths = mesh_paths(inputs, registered=False)
    if not paths:
        raise ValueError(f"no .ply or .obj scan files in {', '.join(repr(str(item)) for item in inputs)}")
    return paths


def read_scan_file(path, what="scan file"):
    """A mesh file as a :class:`~facemorph_addon.texture.scan_texture.ScanColour` (arrays, colour if
    any); ``what`` names the file in messages."""
    obj = mesh_data.import_mesh_file(path, what)
    mesh = obj.data
    try:
        source = texture_data.texture_source(obj)
        if source is None:
            uv, uv_faces = mesh_data.mesh_uv(mesh)
            source = ScanColour(mesh_data.mesh_vertices(mesh), mesh_data.mesh_faces(mesh),
                                                uv, uv_faces)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
    return source


def read_mesh_arrays(path, what="mesh file"):
    """``(vertices, faces, uv, uv_faces)`` of a mesh file; ``what`` names it in messages."""
    source = read_scan_file(path, what)
    return source.vertices, source.faces, source.uv, source.uv_faces


def write_mesh_file(path, vertices, faces, uv=None, uv_faces=None):
    """Write a mesh given as arrays with Blender's exporter (format by suffix)."""
    write_mesh(mesh_data.new_mesh(Path(path).stem, vertices, faces, uv, uv_faces), path)


def write_mesh(mesh, path):
    """Export ``mesh`` through a temporary object, atomically, then remove both."""
    obj = mesh_data.new_object(mesh.name, mesh)
    try:
        mesh_data.export_mesh_file(obj, path)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
