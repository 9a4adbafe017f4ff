"""Move mesh data between Blender and numpy arrays, and read and write mesh files.

Only ``foreach_get`` / ``foreach_set``: a 27k-vertex head round-trips in milliseconds.
Files are read and written with Blender's own importers and exporters, with no axis
conversion, so a file's coordinates are the mesh's coordinates; their progress lines
("Writing to ...", "OBJ export of ... took ...") are discarded (:func:`importer_output_discarded`).
"""

import ctypes
import os
import sys
from contextlib import contextmanager
from pathlib import Path

import bmesh
import bpy
import numpy as np

from ...facemorph_addon.files.atomic import atomic_path, incomplete_write
from ...facemorph_addon.files.meshes import (MESH_SUFFIXES, MeshFileError, check_mesh_file,  # noqa: F401 (callers use
                                          check_mesh_suffix, written_obj_contents)       # mesh_data.MESH_SUFFIXES)


def mesh_vertices(mesh):
    """Vertex coordinates of a ``bpy.types.Mesh`` as a float64 (n, 3) array."""
    coords = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", coords)
    return coords.reshape(-1, 3).astype(np.float64)


def mesh_faces(mesh):
    """Faces as an int64 (f, 3) array, or (f, 4) padded with -1 if any face is a quad.

    Raises
    ------
    MeshFileError
        If a polygon has more than four corners (n-gons are triangulated by the caller
        with Blender's own tools first).
    """
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    corners = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    if len(sizes) and sizes.max() > 4:
        raise MeshFileError(f"mesh '{mesh.name}' has polygons with more than 4 corners")
    return _padded_faces(sizes, corners)


def mesh_uv(mesh):
    """Per-corner UVs: ``(uv (u, 2), uv_faces)`` with ``uv_faces`` shaped like the faces.

    Returns ``(None, None)`` when the mesh has no UV map.
    """
    layer = mesh.uv_layers.active
    if layer is None:
        return None, None
    uv = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    layer.data.foreach_get("uv", uv)
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    loop_indices = np.arange(len(mesh.loops), dtype=np.int64)
    return uv.reshape(-1, 2).astype(np.float64), _padded_faces(sizes, loop_indices)


def _padded_faces(sizes, corners):
    """Pack flat polygon corners into (f, 3) or -1 padded (f, 4) rows."""
    width = 4 if len(sizes) and sizes.max() == 4 else 3
    faces = np.full((len(sizes), width), -1, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    for corner in range(width):
        has_corner = sizes > corner
        faces[has_corner, corner] = corners[starts[has_corner] + corner]
    return faces


def new_mesh(name, vertices, faces, uv=None, uv_faces=None):
    """Create a ``bpy.types.Mesh`` from arrays (faces (f, 3) or -1 padded (f, 4))."""
    vertices = np.asarray(vertices, dtype=np.float32)
    faces = np.asarray(faces, dtype=np.int64)
    used = faces >= 0
    sizes = used.sum(axis=1).astype(np.int32)
    corners = faces[used].astype(np.int32)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.reshape(-1))
    mesh.loops.add(len(corners))
    mesh.loops.foreach_set("vertex_index", corners)
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32))
    mesh.polygons.foreach_set("loop_total", sizes)
    if uv is not None:
        layer = mesh.uv_layers.new(name="UVMap")
        corner_uv = np.asarray(uv, dtype=np.float32)[np.asarray(uv_faces)[used]]
        layer.data.foreach_set("uv", corner_uv.reshape(-1))
    mesh.update()
    mesh.validate(clean_customdata=False)
    return mesh


def new_object(name, mesh, collection=None):
    """Link a new object holding ``mesh`` into ``collection`` (default: the scene's)."""
    obj = bpy.data.objects.new(name, mesh)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def set_vertex_coordinates(mesh, vertices):
    """Overwrite the vertex positions of ``mesh`` from an (n, 3) array."""
    mesh.vertices.foreach_set("co", np.asarray(vertices, dtype=np.float32).reshape(-1))
    mesh.update()


def import_mesh_file(path, what="mesh file"):
    """Import a PLY or OBJ file as one new object with no axis conversion; return it.

    The file is checked first (:func:`~facemorph_addon.files.meshes.check_mesh_file`): a
    header Blender's importer would crash on is refused. Vertices the file gives as NaN or
    infinite are NaN in the mesh too (:func:`restore_nonfinite`); n-gons are triangulated.
    ``what`` names the file in messages (``"scan file"``, ``"reference mesh"``).

    Raises
    ------
    MeshFileError
        If the file is missing, not a regular file, has an unsupported suffix, fails the
        check, or holds no mesh.
    """
    path = Path(path)
    nonfinite = check_mesh_file(path, what)
    suffix = path.suffix.lower()
    before = set(bpy.data.objects)
    axes = {"forward_axis": "Y", "up_axis": "Z"}
    try:
        with importer_output_discarded():
            if suffix == ".ply":
                bpy.ops.wm.ply_import(filepath=str(path), **axes)
            else:
                bpy.ops.wm.obj_import(filepath=str(path), use_split_objects=False,
                                      use_split_groups=False, **axes)
    except RuntimeError as error:
        raise MeshFileError(f"{what} '{path}' could not be read: {error}") from error
    added = [obj for obj in bpy.data.objects if obj not in before]
    meshes = [obj for obj in added if obj.type == "MESH"]
    if len(meshes) != 1:
        for obj in added:
            bpy.data.objects.remove(obj)
        raise MeshFileError(f"{what} '{path}' holds {len(meshes)} meshes, expected one")
    triangulate_ngons(meshes[0].data)
    restore_nonfinite(meshes[0].data, nonfinite)
    return meshes[0]


@contextmanager
def importer_output_discarded():
    """Discard what Blender's importers and exporters print for the block (progress lines
    written by C code to the process's standard output, file descriptor 1).

    Python's and C's buffers are flushed at both ends, so no line of anyone else's moves
    into the block or out of it. Only on POSIX systems (C's ``fflush`` of the process's own
    C library); elsewhere the lines stay. Call it on the main thread only, where every
    Blender call of facemorph runs.
    """
    if os.name != "posix":
        yield
        return
    flush_c = ctypes.CDLL(None).fflush
    sys.stdout.flush()
    flush_c(None)
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        flush_c(None)
        os.dup2(saved, 1)
        os.close(saved)


def restore_nonfinite(mesh, rows):
    """Set the vertices ``rows`` of ``mesh`` to NaN: the file gave them NaN or infinite
    coordinates, which Blender's importers read as the origin (a plausible position that
    would spoil a registration unnoticed)."""
    if len(rows) == 0 or rows.max() >= len(mesh.vertices):
        return
    vertices = mesh_vertices(mesh)
    vertices[rows] = np.nan
    set_vertex_coordinates(mesh, vertices)


def triangulate_ngons(mesh):
    """Split the polygons of more than four corners of ``mesh`` into triangles (Blender's
    own triangulation); triangles and quads are kept."""
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    if not len(sizes) or sizes.max() <= 4:
        return
    editable = bmesh.new()
    editable.from_mesh(mesh)
    bmesh.ops.triangulate(editable, faces=[face for face in editable.faces if len(face.verts) > 4])
    editable.to_mesh(mesh)
    editable.free()
    mesh.update()


def export_mesh_file(obj, path):
    """Write ``obj`` alone to a PLY (binary) or OBJ file with no axis conversion, atomically.

    The written file is read back before it is moved into place: Blender's exporters
    report success on a full disk, so a short file fails here instead of replacing
    ``path`` (:func:`check_written_mesh`).

    Raises
    ------
    MeshFileError
        If ``path`` does not end in ``.ply`` or ``.obj``.
    IncompleteWriteError
        ``disk full writing 'PATH'`` when the file read back is not the mesh written.
    """
    path = Path(path)
    check_mesh_suffix(path, "output mesh")
    with atomic_path(path) as temporary:
        export_mesh_to_temporary(obj, temporary, path)


def export_mesh_to_temporary(obj, temporary, path):
    """Write ``obj`` alone to ``temporary``, a temporary file of ``path`` (:func:`atomic_path`:
    same suffix; ``path`` names it in messages), and read it back (:func:`check_written_mesh`);
    for a caller that moves several files into place together.

    Raises
    ------
    IncompleteWriteError
        ``disk full writing 'PATH'`` when the file read back is not the mesh written.
    """
    for other in bpy.context.view_layer.objects.selected:
        if other is not None:
            other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    axes = {"forward_axis": "Y", "up_axis": "Z"}
    with importer_output_discarded():
        if Path(path).suffix.lower() == ".ply":
            bpy.ops.wm.ply_export(filepath=str(temporary), export_selected_objects=True, ascii_format=False,
                                  export_normals=False, export_colors="NONE", export_uv=False,
                                  export_attributes=False, **axes)
        else:
            bpy.ops.wm.obj_export(filepath=str(temporary), export_selected_objects=True, export_uv=True,
                                  export_normals=False, export_materials=False, **axes)
        check_written_mesh(temporary, obj.data, path)


def check_written_mesh(written, mesh, path):
    """Read the file ``written`` back and compare it with ``mesh`` (vertex and face counts,
    the positions of finite vertices within the format's precision); ``path`` names it in
    messages.

    Raises
    ------
    IncompleteWriteError
        If the file cannot be read back or holds another mesh.
    """
    try:
        found, faces = _written_contents(written)
    except (MeshFileError, ValueError) as error:
        raise incomplete_write(path, f"the file cannot be read back: {error}") from error
    if (len(found), faces) != (len(mesh.vertices), len(mesh.polygons)):
        raise incomplete_write(path, f"read back {len(found)} vertices and {faces} faces of "
                                     f"{len(mesh.vertices)} and {len(mesh.polygons)}")
    expected = mesh_vertices(mesh)
    finite = np.isfinite(expected).all(axis=1)
    scale = float(np.abs(expected[finite]).max(initial=1.0))
    if not np.allclose(found[finite], expected[finite], rtol=0.0, atol=1e-5 * scale):
        raise incomplete_write(path, "the vertex positions read back differ from those written")


def _written_contents(written):
    """``(vertices, face count)`` of a file just written: an OBJ file parsed by
    :func:`~facemorph_addon.files.meshes.written_obj_contents` (a third of the time of
    Blender's importer, which a batch's coordinator spent on every scan), a PLY file read by
    Blender's importer."""
    if Path(written).suffix.lower() == ".obj":
        return written_obj_contents(written)
    reread = import_mesh_file(written, "written mesh")
    try:
        return mesh_vertices(reread.data), len(reread.data.polygons)
    finally:
        reread_mesh = reread.data
        bpy.data.objects.remove(reread)
        bpy.data.meshes.remove(reread_mesh)


NO_DATA_ATTRIBUTE = "facemorph_no_data"
"""Boolean point attribute that registration writes: True where the scan had no data."""


def bool_attribute(mesh, name):
    """A boolean point attribute as an (n,) array, or None if the mesh lacks it."""
    attribute = mesh.attributes.get(name)
    if attribute is None or attribute.domain != "POINT":
        return None
    values = np.empty(len(mesh.vertices), dtype=bool)
    attribute.data.foreach_get("value", values)
    return values


def vertex_group_mask(obj, group_name):
    """(n,) bool mask of the vertices in vertex group ``group_name`` of ``obj``.

    Uses Blender's own vertex-group selection (no per-vertex Python loop) and restores
    the mesh's selection and the object's mode afterwards.

    Raises
    ------
    ValueError
        If ``obj`` has no vertex group of that name.
    """
    group = obj.vertex_groups.get(group_name)
    if group is None:
        raise ValueError(f"object '{obj.name}' has no vertex group '{group_name}'")
    mesh = obj.data
    saved = np.empty(len(mesh.vertices), dtype=bool)
    mesh.vertices.foreach_get("select", saved)
    view_layer = bpy.context.view_layer
    active, mode = view_layer.objects.active, obj.mode
    view_layer.objects.active = obj
    active_group = obj.vertex_groups.active_index
    select_mode = tuple(bpy.context.tool_settings.mesh_select_mode)
    obj.vertex_groups.active_index = group.index
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_mode(type="VERT")
    bpy.ops.mesh.select_all(action="DESELECT")
    bpy.ops.object.vertex_group_select()
    bpy.ops.object.mode_set(mode="OBJECT")
    mask = np.empty(len(mesh.vertices), dtype=bool)
    mesh.vertices.foreach_get("select", mask)
    mesh.vertices.foreach_set("select", saved)
    obj.vertex_groups.active_index = active_group
    bpy.context.tool_settings.mesh_select_mode = select_mode
    bpy.ops.object.mode_set(mode=mode)
    view_layer.objects.active = active
    return mask


def optional_vertex_group_mask(obj, group_name):
    """:func:`vertex_group_mask`, or None if ``obj`` has no vertex group of that name."""
    return vertex_group_mask(obj, group_name) if group_name in obj.vertex_groups else None


def add_shape_key(obj, name, vertices, value=1.0):
    """Add shape key ``name`` holding ``vertices`` (n, 3) (a Basis is created first if needed)."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    key = obj.shape_key_add(name=name, from_mix=False)
    key.data.foreach_set("co", np.asarray(vertices, dtype=np.float32).reshape(-1))
    key.value = value
    obj.data.update()
    return key
