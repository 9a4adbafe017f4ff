"""Fill Holes: rebuild the missing vertices of a mesh in a model's topology (thesis ch. 3).

The missing vertices come from a vertex group, or from the ``facemorph_no_data`` flag
that registration writes. The result goes into a new shape key or a new object; the
original vertex positions are never changed.
"""

from functools import partial
from pathlib import Path

import bpy
import numpy as np

from ...facemorph_addon.files.meshes import check_mesh_suffix
from ...facemorph_addon.files.reads import error_text, read_json, regular_file_size
from ...facemorph_addon.files.vertex_indices import vertex_index_array
from ...facemorph_addon.holes.fill import FILL_METHODS, fill_holes
from ...facemorph_addon.models.model_file import check_topology
from ..cli.arguments import existing_path, output_file
from ..data import mesh_data, model_cache
from ..ui import polls
from ..ui.panels import FacemorphPanel
from ..ui.progress import progress

METHOD_ITEMS = [
    ("poisson", "Poisson (learned weights)", "Statistical guide, edge weights learned from the model"),
    ("poisson_umbrella", "Poisson (umbrella)", "Statistical guide, uniform edge weights"),
    ("statistical", "Statistical", "The model's reconstruction from the known vertices"),
    ("poisson_mean", "Poisson (model mean)", "The model's mean shape as the guide"),
    ("laplace", "Laplace", "A smooth membrane over the hole; needs no model"),
]

MODEL_FREE_METHOD = "laplace"
"""The method that needs no face model."""

NO_DATA_SOURCE = "NO_DATA"
OUTPUT_ITEMS = [("SHAPE_KEY", "Shape Key", "Add the result as a new shape key of the mesh"),
                ("OBJECT", "New Object", "Add the result as a new object")]
PANEL_SETTINGS = ("method", "output")
"""Options of Fill Holes that the panel shows, kept as ``Scene.facemorph_fill_<name>``."""


def missing_vertices(obj, source):
    """(n,) bool mask of the vertices to fill: a vertex group's or the no-data flag."""
    if source == NO_DATA_SOURCE:
        mask = mesh_data.bool_attribute(obj.data, mesh_data.NO_DATA_ATTRIBUTE)
        if mask is None:
            raise ValueError(f"'{obj.name}' has no '{mesh_data.NO_DATA_ATTRIBUTE}' attribute: "
                             "choose a vertex group that marks the missing vertices")
    else:
        mask = mesh_data.vertex_group_mask(obj, source)
    if not mask.any():
        raise ValueError(f"'{obj.name}': no vertex is marked missing by {source!r}, nothing to fill")
    return mask


def filled_vertices(obj, missing, method, model):
    """The filled vertex positions (n, 3) of ``obj`` (checked against the model's topology)."""
    vertices, faces = mesh_data.mesh_vertices(obj.data), mesh_data.mesh_faces(obj.data)
    if model is not None:
        check_topology(model, len(vertices), faces, name=f"'{obj.name}'")
    return fill_holes(vertices, faces, missing, method=method, model=model)


def missing_source_items(self, context):
    obj = context.active_object
    groups = [] if obj is None else [(g.name, g.name, f"Vertex group '{g.name}'") for g in obj.vertex_groups]
    return [(NO_DATA_SOURCE, "No-data flag", "Vertices registration found no scan data for"), *groups]


class FACEMORPH_OT_fill_holes(bpy.types.Operator):
    """Rebuild missing vertices from the face model and the surrounding surface"""

    bl_idname = "facemorph.fill_holes"
    bl_label = "Fill Holes"
    bl_options = {"REGISTER", "UNDO"}

    method: bpy.props.EnumProperty(name="Method", items=METHOD_ITEMS, default="poisson",
                                   description="How the missing vertices are rebuilt")
    missing: bpy.props.EnumProperty(name="Missing", items=missing_source_items,
                                    description="Which vertices to rebuild")
    output: bpy.props.EnumProperty(name="Output", default="SHAPE_KEY", items=OUTPUT_ITEMS,
                                   description="Where the rebuilt shape goes (the mesh itself is never changed)")

    @classmethod
    def poll(cls, context):
        hint = "Select a mesh in the topology of the face model"
        return polls.active_mesh(cls, context, hint, object_mode=True) is not None

    def execute(self, context):
        obj = context.active_object
        try:
            needs_model = self.method != MODEL_FREE_METHOD
            model = model_cache.scene_model(context, required=needs_model)
            missing = missing_vertices(obj, self.missing)
            result = filled_vertices(obj, missing, self.method, model)
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        name = f"filled_{self.method}"
        if self.output == "SHAPE_KEY":
            mesh_data.add_shape_key(obj, name, result)
            target = f"shape key '{name}'"
        else:
            uv, uv_faces = mesh_data.mesh_uv(obj.data)
            mesh = mesh_data.new_mesh(f"{obj.name}_{name}", result, mesh_data.mesh_faces(obj.data), uv, uv_faces)
            copy = mesh_data.new_object(mesh.name, mesh, obj.users_collection[0])
            copy.matrix_world = obj.matrix_world
            target = f"object '{copy.name}'"
        self.report({"INFO"}, f"filled {int(missing.sum())} vertices of '{obj.name}' ({self.method}) into {target}")
        return {"FINISHED"}


class FACEMORPH_PT_fill_holes(FacemorphPanel, bpy.types.Panel):
    bl_label = "Hole Filling"
    bl_parent_id = "FACEMORPH_PT_main"

    def draw(self, context):
        layout = self.layout
        for name in PANEL_SETTINGS:
            layout.prop(context.scene, f"facemorph_fill_{name}")
        operator = layout.operator("facemorph.fill_holes")
        for name in PANEL_SETTINGS:
            setattr(operator, name, getattr(context.scene, f"facemorph_fill_{name}"))


CLASSES = (FACEMORPH_OT_fill_holes, FACEMORPH_PT_fill_holes)


MAX_INDEX_FILE_BYTES = 1 << 26
"""A JSON list of missing vertices larger than this is refused (a million indices take 8 MB)."""


def register_properties():
    for name in PANEL_SETTINGS:
        setting = FACEMORPH_OT_fill_holes.__annotations__[name]
        setattr(bpy.types.Scene, f"facemorph_fill_{name}", bpy.props.EnumProperty(**setting.keywords))


def unregister_properties():
    for name in PANEL_SETTINGS:
        delattr(bpy.types.Scene, f"facemorph_fill_{name}")


def read_missing(path, n_vertices):
    """Missing vertices from a ``.npy`` bool mask or a JSON list of vertex indices."""
    path = Path(path)
    if path.suffix == ".npy":
        regular_file_size(path, "missing-vertex mask", ValueError)
        mask = np.load(path, allow_pickle=False)
        if mask.dtype != bool or mask.shape != (n_vertices,):
            raise ValueError(f"'{path}': expected a bool mask of shape ({n_vertices},), got {mask.dtype} {mask.shape}")
        return mask
    mask = np.zeros(n_vertices, dtype=bool)
    indices = read_json(path, MAX_INDEX_FILE_BYTES, "missing-vertex list", ValueError)
    mask[vertex_index_array(indices, n_vertices, f"missing-vertex list '{path}'")] = True
    return mask


def check_arguments(parser, args):
    """Usage errors before any work: the output is no mesh file or is the input, ``--model`` is
    missing for a method that needs one or given to the one that needs none."""
    try:
        check_mesh_suffix(args.output, "output mesh")
    except ValueError as error:
        parser.error(f"argument -o/--output: {error}")
    if Path(args.output).resolve() == Path(args.mesh).resolve():
        parser.error(f"argument -o/--output: '{args.output}' is the input mesh: choose another file")
    if args.method != MODEL_FREE_METHOD and args.model is None:
        parser.error(f"--method {args.method} needs --model MODEL (a face model in the mesh's topology); "
                     f"--method {MODEL_FREE_METHOD} needs none")
    if args.method == MODEL_FREE_METHOD and args.model is not None:
        parser.error(f"--model: not with --method {MODEL_FREE_METHOD}, which uses no model")


def run(args):
    model = model_cache.load_cached(args.model) if args.model else None
    obj = mesh_data.import_mesh_file(args.mesh)
    missing = read_missing(args.missing, len(obj.data.vertices))
    progress(f"filling {int(missing.sum())} of {len(missing)} vertices of '{args.mesh}' with {args.method}")
    result = filled_vertices(obj, missing, args.method, model)
    mesh_data.set_vertex_coordinates(obj.data, result)
    mesh_data.export_mesh_file(obj, args.output)
    progress(f"wrote {args.output}")
    return 0


def add_command(subparsers):
    parser = subparsers.add_parser(
        "fill-holes", help="rebuild missing vertices of a mesh in a model's topology",
        description="Fill the missing vertices of a mesh (PLY/OBJ in the model's topology) "
                    "with a statistical, Poisson or Laplace reconstruction (thesis ch. 3).")
    parser.add_argument("mesh", type=existing_path("mesh file"), help="input mesh (.ply or .obj), not modified")
    parser.add_argument("--missing", type=existing_path("missing-vertex file"), required=True, metavar="FILE",
                        help="missing vertices: a .npy bool mask or a JSON list of vertex indices")
    parser.add_argument("--model", type=existing_path("model file"), metavar="MODEL",
                        help=f"face model (.npz) in the mesh's topology; needed by every method but "
                             f"{MODEL_FREE_METHOD}")
    parser.add_argument("--method", choices=FILL_METHODS, default="poisson",
                        help=f"how the missing vertices are rebuilt: {', '.join(FILL_METHODS)} "
                             f"(default %(default)s; {MODEL_FREE_METHOD}: a smooth membrane, no model)")
    parser.add_argument("-o", "--output", type=output_file, required=True, metavar="MESH",
                        help="output mesh (.ply or .obj)")
    parser.set_defaults(run=run, check=partial(check_arguments, parser))
