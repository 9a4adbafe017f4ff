"""Build Model (operator and commands): identity and expression models from meshes in
correspondence, written to a model file and shown as a model head with sliders.

Commands: ``build-model`` (the thesis's inputs, appendix B.4.4: identity meshes and a
config listing per person a neutral and that person's expression meshes), ``fit``
(coefficients of meshes as JSON) and ``import-model`` (ICT-FaceKit, or a neutral mesh
plus folders of identity and expression shapes in correspondence).
"""

import argparse
import configparser
import json
import re
from functools import partial
from pathlib import Path

import bpy
import numpy as np

from ...facemorph_addon.files.atomic import write_text_atomic
from ...facemorph_addon.files.meshes import mesh_paths, without_registered_suffix
from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.files.reads import read_limited
from ...facemorph_addon.models.coefficients import fit_coefficients
from ...facemorph_addon.models.example_sets import NEUTRAL, label_from_name, model_from_labelled
from ...facemorph_addon.models.ict import load_ict_facekit
from ...facemorph_addon.models.model_file import save_model
from ...facemorph_addon.models.shape_import import model_from_ict, model_from_modes
from ...facemorph_addon.prior import BUNDLED_PRIORS, load_prior
from ...facemorph_addon.registration.bootstrapping import grown_prior
from ..cli.arguments import existing_path, output_file, positive_count
from ..data import mesh_data, model_cache, model_head, model_texture, packed_model, reference, scene
from ..data.object_labels import object_label
from ..ui import preferences
from ..ui.panels import FacemorphPanel
from ..ui.progress import progress

MODEL_COLLECTION = "Model"

MAX_CONFIG_BYTES = 1 << 20
"""An expression config larger than this is refused."""
ICT_COMPONENTS = 100
"""Identity modes ``import-model --ict`` keeps by default."""


def same_topology_arrays(objects):
    """Vertices (m, n, 3) and the faces of meshes that must share one topology."""
    first = objects[0]
    faces = mesh_data.mesh_faces(first.data)
    for obj in objects[1:]:
        if len(obj.data.vertices) != len(first.data.vertices) or not np.array_equal(
                mesh_data.mesh_faces(obj.data), faces):
            raise ValueError(f"'{obj.name}' ({len(obj.data.vertices)} vertices) and '{first.name}' "
                             f"({len(first.data.vertices)} vertices) do not share one topology: "
                             "the meshes are not in correspondence")
    return np.stack([mesh_data.mesh_vertices(obj.data) for obj in objects]), faces


def n_identity_setting(settings):
    """The identity component choice of the scene settings: a count, a fraction or None."""
    if settings.identity_components > 0:
        return settings.identity_components
    if settings.identity_variance < 1.0:
        return settings.identity_variance
    return None


def build_from_objects(objects, n_identity, units, standard_names=False, prior=None):
    """A FaceModel from meshes in one topology, labelled by :func:`object_label` (expressions
    by their ARKit / FACS names with ``standard_names``): from nothing, or ``prior`` grown by
    them (:func:`~facemorph_addon.registration.bootstrapping.grown_prior`; ``n_identity``,
    ``units`` and ``standard_names`` are then the prior's own)."""
    shapes, faces = same_topology_arrays(objects)
    if prior is not None:
        return grown_prior(prior, shapes, [object_label(obj) for obj in objects],
                           names=[f"'{obj.name}'" for obj in objects])
    uv, uv_faces = mesh_data.mesh_uv(objects[0].data)
    topology = {} if uv is None else {"uv": uv, "uv_faces": uv_faces}
    return model_from_labelled(shapes, [object_label(obj) for obj in objects], faces, n_identity=n_identity,
                               units=units, names=[f"'{obj.name}'" for obj in objects],
                               standard_names=standard_names, **topology)


PRIOR_KEEPS = ("identity_components", "identity_variance", "standard_names")
"""Build Model settings that a model grown from a prior does not take: it keeps the prior's
components and slider names (``build-model --prior`` refuses their options)."""
PRIOR_KEEPS_REASON = "the reference's prior keeps its own components and names"


def ignored_by_prior(settings):
    """The labels of the :data:`PRIOR_KEEPS` settings changed from their defaults."""
    properties = settings.bl_rna.properties
    return [properties[name].name for name in PRIOR_KEEPS if getattr(settings, name) != properties[name].default]


def show_model_head(model, path):
    """A new model head for the model file ``path`` in the Model collection; earlier heads stay."""
    collection = scene.ensure_collection(MODEL_COLLECTION)
    head = model_head.create_model_head(model, model_cache.stored_path(path), collection=collection)
    texture = model_texture.head_texture_model(head, model_head.MODEL_PATH_PROPERTY)
    if texture is not None:
        model_texture.show_texture(head, texture)
    return head


def model_output_path(context):
    """Where Build Model writes: the scene's Model, else the preferences' Model Folder; None without either."""
    settings = context.scene.facemorph
    if settings.model_path:
        return Path(bpy.path.abspath(settings.model_path))
    return preferences.default_model_path(context, settings.examples)


def starting_prior_path(context):
    """The prior transferred onto the scene's reference, which Build Model starts from, or None."""
    stored = reference.reference_prior(context.scene.facemorph.reference)
    return Path(bpy.path.abspath(stored)).resolve() if stored else None


class FACEMORPH_OT_build_model(bpy.types.Operator):
    """Build identity and expression models from a collection's meshes, write the model file, add a model head"""

    bl_idname = "facemorph.build_model"
    bl_label = "Build Model"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        settings = context.scene.facemorph
        if settings.examples is None:
            cls.poll_message_set("Choose the collection of example meshes (Examples)")
            return False
        path = model_output_path(context)
        if path is None:
            cls.poll_message_set("Choose where to write the model file (Model, or Model Folder in the preferences)")
            return False
        if path.resolve() == starting_prior_path(context):
            cls.poll_message_set("The Model file is the reference's transferred prior, which Build Model "
                                 "starts from: choose another Model file to write")
            return False
        return True

    def execute(self, context):
        settings = context.scene.facemorph
        objects = [obj for obj in settings.examples.all_objects if obj.type == "MESH"]
        path = model_output_path(context)
        prior_path = starting_prior_path(context)
        try:
            prior = model_cache.load_cached(prior_path) if prior_path is not None else None
            model = build_from_objects(objects, n_identity_setting(settings), settings.units,
                                       settings.standard_names, prior)
            save_model(path, model)
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        texture = model_texture.build_texture_model(objects, model.uv, model.uv_faces, path)
        head = show_model_head(model, path)
        if settings.pack_model:
            packed_model.pack_model_file(head, path)
        context.view_layer.objects.active = head
        expression = model.expression.n_components if model.expression is not None else 0
        textured = "" if texture is None else f" and a texture model of {texture.n_components} components"
        start = "" if prior is None else f"the reference's prior {prior_path.name} grown by "
        ignored = ignored_by_prior(settings) if prior is not None else []
        self.report({"WARNING"} if ignored else {"INFO"},
                    f"model of {start}{len(objects)} examples: {model.identity.n_components} identity "
                    f"and {expression} expression components{textured}, written to {path}; new model head "
                    f"'{head.name}'" + (f"; {', '.join(ignored)} not applied: {PRIOR_KEEPS_REASON}" if ignored else ""))
        return {"FINISHED"}


class FACEMORPH_PT_build_model(FacemorphPanel, bpy.types.Panel):
    bl_label = "Build Model"
    bl_parent_id = "FACEMORPH_PT_main"

    def draw(self, context):
        settings = context.scene.facemorph
        layout = self.layout
        layout.prop(settings, "examples")
        grows_prior = starting_prior_path(context) is not None
        kept = layout.column(align=True)
        kept.active = not grows_prior
        row = kept.row(align=True)
        row.prop(settings, "identity_components")
        row.prop(settings, "identity_variance")
        kept.prop(settings, "standard_names")
        if grows_prior:
            kept.label(text=f"Not applied: {PRIOR_KEEPS_REASON}", icon="INFO")
        layout.prop(settings, "pack_model")
        obj = context.active_object
        if obj is not None and obj.type == "MESH":
            person, expression = object_label(obj)
            column = layout.column(align=True)
            column.label(text=f"'{obj.name}': person '{person}', expression '{expression}'")
            column.prop(obj, "facemorph_person")
            column.prop(obj, "facemorph_expression")
        layout.operator("facemorph.build_model")


CLASSES = (FACEMORPH_OT_build_model, FACEMORPH_PT_build_model)


def register_properties():
    bpy.types.Object.facemorph_person = bpy.props.StringProperty(
        name="Person", description="Who this face is (empty: the name before the first '_')")
    bpy.types.Object.facemorph_expression = bpy.props.StringProperty(
        name="Expression", description=f"Which expression it shows, '{NEUTRAL}' for the neutral face "
                                       "(empty: the name after the first '_')")


def unregister_properties():
    del bpy.types.Object.facemorph_person
    del bpy.types.Object.facemorph_expression


def read_shapes(paths):
    """Vertices (m, n, 3), faces and UVs of mesh files that share one topology."""
    objects = [mesh_data.import_mesh_file(path) for path in paths]
    try:
        shapes, faces = same_topology_arrays(objects)
        uv, uv_faces = mesh_data.mesh_uv(objects[0].data)
    finally:
        for obj in objects:
            mesh = obj.data
            bpy.data.objects.remove(obj)
            bpy.data.meshes.remove(mesh)
    return shapes, faces, uv, uv_faces


def read_expression_config(path):
    """Per person a neutral mesh and expression meshes, from the thesis's INI config.

    Each section is a person: ``neutral = FILE`` and ``xps = DIR`` (every .ply/.obj in
    it, ``register``'s outputs ``*_registered.*`` included) or a list of files and folders
    separated by commas and/or whitespace; paths are relative to the config file. Returns a
    list of ``(file, person, expression)``; an expression is named by its file's stem, less a
    leading ``<person>_`` and a trailing ``_registered``.
    """
    parser = configparser.ConfigParser(interpolation=None)
    try:
        text = read_limited(path, MAX_CONFIG_BYTES, "expression config", ValueError).decode("utf-8-sig")
        parser.read_string(text, source=str(path))
    except (configparser.Error, UnicodeDecodeError) as error:
        raise ValueError(f"expression config '{path}' is not a valid INI file: {error}") from None
    base = Path(path).parent
    entries = []
    for person in parser.sections():
        section = parser[person]
        if "neutral" not in section or "xps" not in section:
            raise ValueError(f"expression config '{path}': section [{person}] needs 'neutral' and 'xps'")
        entries.append((base / section["neutral"], person, NEUTRAL))
        files = mesh_paths([base / item for item in config_list(section["xps"])], registered=True)
        entries += [(file, person, without_registered_suffix(file.stem).removeprefix(f"{person}_"))
                    for file in files]
    return entries


def config_list(value):
    """The items of a config list: separated by commas and/or whitespace."""
    return [item for item in re.split(r"[\s,]+", value) if item]


def run_build_model(args):
    entries = [(Path(p), label_from_name(Path(p).stem)[0], NEUTRAL) for p in args.identity]
    if args.xp:
        entries += read_expression_config(args.xp)
    if not entries:
        raise ValueError("no example meshes: give identity meshes or --xp CONFIG")
    progress(f"reading {len(entries)} meshes")
    shapes, faces, uv, uv_faces = read_shapes([file for file, _, _ in entries])
    if args.topology:
        topology_shape, faces, uv, uv_faces = read_shapes([args.topology])
        if topology_shape.shape[1] != shapes.shape[1]:
            raise ValueError(f"topology mesh '{args.topology}' has {topology_shape.shape[1]} vertices, "
                             f"the example meshes {shapes.shape[1]}: it is not their topology")
    labels, names = [(person, expression) for _, person, expression in entries], [f"'{file}'" for file, _, _ in entries]
    if args.prior:
        progress(f"growing the prior {args.prior}")
        model = grown_prior(load_prior(args.prior), shapes, labels, names=names)
    else:
        topology = {} if uv is None else {"uv": uv, "uv_faces": uv_faces}
        n_identity = args.components if args.components else args.variance
        model = model_from_labelled(shapes, labels, faces, n_identity=n_identity, units=args.units, names=names,
                                    standard_names=args.standard_names, **topology)
    save_model(args.output, model)
    progress(f"wrote {args.output}: {model.identity.n_components} identity components"
             + (f", {model.expression.n_components} expression components" if model.expression else ""))
    return write_model_blend(model, args)


def write_model_blend(model, args):
    """Save a .blend with the model head when ``--blend`` is given."""
    if args.blend:
        scene.empty_scene()
        show_model_head(model, Path(args.output).resolve())
        scene.save_blend(args.blend)
        progress(f"saved the model head to {args.blend}")
    return 0


def run_fit(args):
    model = model_cache.load_cached(args.model)
    paths = mesh_paths(args.meshes, registered=True)
    if not paths:
        raise ValueError(f"no .ply or .obj meshes in {', '.join(repr(str(item)) for item in args.meshes)}")
    results = {}
    for path in paths:
        shapes, _, _, _ = read_shapes([path])
        fit = fit_coefficients(model, shapes[0], name=f"'{path}'")
        results[str(path)] = {"identity": fit.identity.tolist(),
                              "expression": None if fit.expression is None else fit.expression.tolist(),
                              "rms": fit.rms, "units": model.units}
        progress(f"{path}: residual {fit.rms:.4g} {model.units} RMS")
    write_text_atomic(args.output, json.dumps(results, indent=1) + "\n")
    progress(f"wrote {args.output}")
    return 0


def run_import_model(args):
    if args.ict:
        model = model_from_ict(load_ict_facekit(args.ict), n_identity=args.components or ICT_COMPONENTS,
                               face_only=not args.whole_head, units=args.units)
    else:
        identity, faces, uv, uv_faces = read_shapes([args.neutral, *mesh_files(args.identity_dir)])
        neutral = identity[0]
        expression_files = mesh_files(args.expression_dir) if args.expression_dir else []
        expression = read_shapes([args.neutral, *expression_files])[0][1:] - neutral if expression_files else None
        topology = {} if uv is None else {"uv": uv, "uv_faces": uv_faces}
        model = model_from_modes(neutral, identity[1:] - neutral, faces, expression_deltas=expression,
                                 units=args.units, expression_names=[without_registered_suffix(p.stem)
                                                                     for p in expression_files], **topology)
    save_model(args.output, model)
    progress(f"wrote {args.output}: {model.identity.n_components} identity modes, "
             f"{0 if model.expression is None else model.expression.n_components} expression shapes")
    return write_model_blend(model, args)


def mesh_files(folder):
    """The .ply / .obj files of ``folder`` (``register``'s outputs included), sorted by name."""
    files = mesh_paths([folder], registered=True)
    if not files:
        raise ValueError(f"no .ply or .obj files in '{folder}'")
    return files


def add_command(subparsers):
    build = subparsers.add_parser(
        "build-model", help="build identity + expression models from meshes in correspondence",
        description="Build a face model (thesis appendix B.4.4): identity meshes (neutral faces, one "
                    "per person) and an expression config listing per person a neutral and "
                    "expression meshes.")
    build.add_argument("identity", nargs="*", type=existing_path("mesh file"),
                       help="neutral meshes of further persons")
    build.add_argument("--xp", type=existing_path("expression config"), metavar="CONFIG",
                       help="expression config, INI: a section [person] each with neutral = FILE and "
                            "xps = DIR or FILE... (separated by commas and/or spaces); paths are relative "
                            "to the config file")
    build.add_argument("--topology", type=existing_path("topology mesh"), metavar="MESH",
                       help="reference mesh whose faces and UVs the model gets (default: the first mesh's)")
    build.add_argument("--standard-names", action="store_true",
                       help="name the expressions (sliders) by their ARKit names and the six basic "
                            "expressions by their FACS action units (smile -> AU6+AU12)")
    choice = build.add_mutually_exclusive_group()
    choice.add_argument("--components", type=positive_count, metavar="N",
                        help="identity components to keep (default: all)")
    choice.add_argument("--variance", type=variance_fraction, metavar="SHARE",
                        help="fraction of identity variance to keep, e.g. 0.98 (default: all)")
    build.add_argument("--prior", metavar="MODEL", type=existing_path("prior", tuple(BUNDLED_PRIORS)),
                       help="start from this prior instead of from nothing: a model file in the examples' "
                            "topology (the prior transferred onto their reference, REFERENCE.prior.npz "
                            "beside its reference.json) or 'ict' for the bundled ICT prior; the examples "
                            "grow it, and its components, units and sliders stay")
    add_output_arguments(build)
    build.set_defaults(run=run_build_model, check=partial(check_build_model, build))

    fit = subparsers.add_parser("fit", help="write the model coefficients of meshes as JSON",
                                description="Fit the identity (and expression) coefficients of meshes "
                                            "in the model's topology.")
    fit.add_argument("meshes", nargs="+", type=existing_path("mesh file"),
                     help="meshes (.ply or .obj) in the model's topology, or folders of them "
                          "(register's *_registered outputs included)")
    fit.add_argument("--model", type=existing_path("model file"), required=True, metavar="MODEL",
                     help="face model (.npz) to fit")
    fit.add_argument("-o", "--output", type=output_file, required=True, metavar="JSON",
                     help="JSON file: per mesh its identity and expression coefficients and residual")
    fit.set_defaults(run=run_fit)

    imported = subparsers.add_parser(
        "import-model", help="a model from ICT-FaceKit or from shapes in correspondence",
        description="Import a face model: ICT-FaceKit's npz (--ict), or a neutral mesh with folders "
                    "of identity shapes and expression shapes in its topology.")
    imported.add_argument("--ict", type=existing_path("ICT-FaceKit file"), metavar="PATH",
                          help="ICT-FaceKit npz file or its folder")
    imported.add_argument("--whole-head", action="store_true", help="ICT: keep the whole head, not the face")
    imported.add_argument("--components", type=positive_count, metavar="N",
                          help=f"ICT: identity modes to keep (default {ICT_COMPONENTS})")
    imported.add_argument("--neutral", type=existing_path("neutral mesh"), metavar="MESH",
                          help="the neutral face (.ply or .obj) whose topology the shapes share")
    imported.add_argument("--identity-dir", type=existing_path("identity folder"), metavar="DIR",
                          help="with --neutral: one identity shape (+1 sigma) per file")
    imported.add_argument("--expression-dir", type=existing_path("expression folder"), metavar="DIR",
                          help="with --neutral: one expression shape per file (default: none)")
    add_output_arguments(imported)
    imported.set_defaults(run=run_import_model, check=partial(check_import_model, imported))


def check_build_model(parser, args):
    """Usage errors before any work: options that a model grown from ``--prior`` cannot honour
    (it keeps the prior's own)."""
    if args.prior is None:
        return
    fixed = [flag for flag, given in (("--topology", args.topology), ("--components", args.components),
                                      ("--variance", args.variance), ("--standard-names", args.standard_names))
             if given]
    if fixed:
        parser.error(f"{', '.join(fixed)}: not with --prior (the model keeps the prior's topology, "
                     "components and names)")


def check_import_model(parser, args):
    """Usage errors before any work: neither source, or options of the source not chosen."""
    ict_only = [flag for flag, given in (("--whole-head", args.whole_head), ("--components", args.components))
                if given]
    shape_only = [flag for flag, given in (("--neutral", args.neutral), ("--identity-dir", args.identity_dir),
                                           ("--expression-dir", args.expression_dir)) if given]
    if args.ict and shape_only:
        parser.error(f"{', '.join(shape_only)}: not with --ict (the model is ICT-FaceKit's)")
    if not args.ict and ict_only:
        parser.error(f"{', '.join(ict_only)}: only with --ict")
    if not args.ict and not (args.neutral and args.identity_dir):
        parser.error("give --ict, or --neutral with --identity-dir")


def variance_fraction(text):
    """An argparse type: a fraction of the variance, above 0 and at most 1."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a fraction above 0 and at most 1, got {text!r}")
    return value


def add_output_arguments(parser):
    """``--units``, ``-o`` (the model file) and ``--blend`` of the commands that write a model."""
    parser.add_argument("--units", default="mm", help="length unit of the meshes (default %(default)s)")
    parser.add_argument("-o", "--output", type=output_file, required=True, metavar="MODEL",
                        help="model file (.npz)")
    parser.add_argument("--blend", type=output_file, metavar="BLEND",
                        help="also save a .blend with the model head (default: none)")
