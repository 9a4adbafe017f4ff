"""Register Scan: the operator and the Registration panel.

It turns the Blender meshes into arrays and calls the core's batch driver
(:func:`facemorph_addon.registration.batch.register_batch`, one scan) as the command
line's ``register`` does; the reference's vertex groups ``face`` and ``eyes`` are the
regions of a reference file. The result is a new object ``<scan>_registered`` in the reference's topology, with its UVs
and materials, the quality measures as attributes and a heatmap. The scan is never modified.
"""

import threading
import time

import bpy
import numpy as np
from mathutils import Matrix

from ..facemorph_addon.geometry.heatmap import heatmap_colors
from ..facemorph_addon.geometry.mesh import median_edge_length
from ..facemorph_addon.registration.landmarks import missing_required
from ..facemorph_addon.registration.batch import BatchScan, register_batch
from ..facemorph_addon.registration.options import KNOBS, RegistrationOptions, options_from_knobs
from ..facemorph_addon.registration.pipeline import Reference, RegistrationCancelled
from ..facemorph_addon.registration.reference_file import EYES_REGION, FACE_REGION
from ..facemorph_addon.registration.results_folder import REGISTERED_SUFFIX
from ..facemorph_addon.texture.scan_texture import register_scan_texture
from . import landmark_objects, mesh_data, model_cache, model_texture, polls, reference, texture_data
from .panels import FacemorphPanel

BLENDER_UP = (0.0, 0.0, 1.0)
DISTANCE_ATTRIBUTE = "facemorph_distance"
SMOOTHNESS_ATTRIBUTE = "facemorph_smoothness"
HEATMAP_ATTRIBUTE = "facemorph_heatmap"
HEATMAP_EDGE_FRACTION = 0.5
"""Distance shown as full red in the heatmap, as a fraction of the reference's median edge."""


def core_reference(obj):
    """The registration :class:`Reference` of a reference object (Z up, Blender's frame).

    Raises
    ------
    ValueError
        If the object lacks any of the required landmarks.
    """
    stored = landmark_objects.reference_landmarks(obj)
    lacking = missing_required(stored)
    if lacking:
        raise ValueError(f"reference '{obj.name}' lacks the landmarks {lacking}: "
                         "place them with Place Landmarks")
    vertices, faces = mesh_data.mesh_vertices(obj.data), mesh_data.mesh_faces(obj.data)
    uv, uv_faces = mesh_data.mesh_uv(obj.data)
    face_mask = mesh_data.optional_vertex_group_mask(obj, FACE_REGION)
    return Reference.from_mesh(vertices, faces, stored, face_mask, uv=uv, uv_faces=uv_faces,
                               up=BLENDER_UP, name=f"reference '{obj.name}'")


def scan_inputs(obj, mask_group):
    """``(vertices, faces, landmarks, exclude)`` of a scan object, in its local coordinates."""
    placed = landmark_objects.scan_landmarks(obj)
    if len(placed) < 3:
        raise ValueError(f"scan '{obj.name}' has {len(placed)} landmarks, needs at least 3: "
                         "place them with Place Landmarks")
    exclude = mesh_data.optional_vertex_group_mask(obj, mask_group)
    return mesh_data.mesh_vertices(obj.data), mesh_data.mesh_faces(obj.data), placed, exclude



def heatmap_limit(reference_core, result):
    """The distance (scan units) shown as full red: half the reference's median edge."""
    spacing = median_edge_length(reference_core.vertices, reference_core.faces)
    return HEATMAP_EDGE_FRACTION * spacing / result.alignment.transform.scale


def write_quality(mesh, result, limit):
    """The quality measures as point attributes, and the distance heatmap as active colour."""
    distance = np.where(result.no_data, 0.0, np.nan_to_num(result.distance))
    for name, values in ((DISTANCE_ATTRIBUTE, distance), (SMOOTHNESS_ATTRIBUTE, result.smoothness)):
        mesh.attributes.new(name, "FLOAT", "POINT").data.foreach_set("value", values.astype(np.float32))
    mesh.attributes.new(mesh_data.NO_DATA_ATTRIBUTE, "BOOLEAN", "POINT").data.foreach_set(
        "value", result.no_data.astype(bool))
    colors = mesh.color_attributes.new(HEATMAP_ATTRIBUTE, "FLOAT_COLOR", "POINT")
    colors.data.foreach_set("color", heatmap_colors(result.distance, limit, result.no_data)
                            .astype(np.float32).ravel())
    mesh.color_attributes.active_color = colors


def copy_materials(source_mesh, target_mesh):
    """Give ``target_mesh`` the material slots and per-face material indices of ``source_mesh``."""
    for material in source_mesh.materials:
        target_mesh.materials.append(material)
    indices = np.empty(len(source_mesh.polygons), dtype=np.int32)
    source_mesh.polygons.foreach_get("material_index", indices)
    target_mesh.polygons.foreach_set("material_index", indices)


def result_object(scan, reference_obj, reference_core, result):
    """Create ``<scan>_registered``: the reference topology at the registered positions.

    Its mesh is in the reference's frame and units (so registered scans can build a model
    directly); its object transform places it onto the scan.
    """
    name = f"{scan.name}{REGISTERED_SUFFIX}"
    mesh = mesh_data.new_mesh(name, result.model_vertices, reference_core.faces, reference_core.uv,
                              reference_core.uv_faces)
    copy_materials(reference_obj.data, mesh)
    write_quality(mesh, result, heatmap_limit(reference_core, result))
    collection = scan.users_collection[0] if scan.users_collection else bpy.context.scene.collection
    obj = mesh_data.new_object(name, mesh, collection)
    obj.matrix_world = scan.matrix_world @ Matrix(result.pose.matrix().tolist())
    obj["facemorph_scan"] = scan.name
    return obj


def add_morph_target(reference_obj, scan, result):
    """A shape key on the reference holding the registered shape in the reference's frame."""
    return mesh_data.add_shape_key(reference_obj, scan.name, result.model_vertices, value=0.0)


def summary(result, seconds):
    """One line of summary figures of a registration."""
    with_data = ~result.no_data
    median = float(np.median(result.distance[with_data])) if with_data.any() else float("nan")
    return (f"{seconds:.1f} s, median distance to the scan {median:.3g} (scan units), "
            f"{100 * result.no_data.mean():.0f}% of vertices without data")


def scan_colours(source):
    """Per-vertex RGB of a scan's colour source for registration, or None without one."""
    return None if source is None else source.vertex_rgb()


class RegistrationJob:
    """Inputs gathered on the main thread, and the registration run (possibly in a thread).

    ``texture_size`` None skips the registered texture; ``texture_folder`` None packs it,
    else it is saved there as ``<object>_texture.png``. A ``texture_model`` (thesis 4.3)
    joins the approximation step and fills the texture.
    """

    def __init__(self, scan, reference_obj, model=None, options=RegistrationOptions(), mask_group="",
                 texture_size=None, texture_model=None, texture_folder=None):
        self.scan, self.reference_obj, self.model, self.options = scan, reference_obj, model, options
        self.reference = core_reference(reference_obj)
        self.eyes = mesh_data.optional_vertex_group_mask(reference_obj, EYES_REGION)
        self.inputs = scan_inputs(scan, mask_group)
        self.texture_size, self.texture_model, self.texture_folder = texture_size, texture_model, texture_folder
        wants_colour = texture_size is not None or texture_model is not None
        self.colour = texture_data.texture_source(scan) if wants_colour else None
        self.result, self.texture, self.error, self.started = None, None, None, time.perf_counter()
        self.cancel = threading.Event()

    @classmethod
    def from_context(cls, context):
        """The job for the active scan and the scene's reference, model and settings."""
        settings = context.scene.facemorph
        texture_size = settings.texture_size if settings.register_texture else None
        folder = texture_data.texture_folder(settings.texture_storage, settings.texture_folder) \
            if texture_size else None
        texture_model = model_texture.texture_model_beside(settings.model_path) if settings.model_path else None
        return cls(context.active_object, settings.reference, model_cache.scene_model(context, required=False),
                   options_from_knobs(settings), settings.mask_group, texture_size, texture_model, folder)

    def run(self):
        """Register the scan through the core's batch driver (one scan) and its texture."""
        vertices, faces, placed, exclude = self.inputs
        scan = BatchScan.from_arrays(vertices, faces, placed, colors=scan_colours(self.colour), exclude=exclude,
                                     name=f"scan '{self.scan.name}'")
        try:
            outcome = register_batch([scan], self.reference, self.model, options=self.options,
                                     texture_model=self.texture_model, keep_results=True,
                                     cancelled=self.cancel.is_set).outcomes[0]
            if outcome.status == "failed":
                self.error = outcome.message
                return
            self.result = outcome.result
            if self.colour is not None and self.texture_size:
                self.texture = register_scan_texture(self.colour, self.reference, self.result,
                                                     self.texture_size, self.texture_model, self.eyes)
        except (ValueError, OSError, RegistrationCancelled) as error:
            self.error = error

    def finish(self, add_morph_target_key=False):
        """Create the result object (main thread); return it and the report line."""
        obj = result_object(self.scan, self.reference_obj, self.reference, self.result)
        if self.texture is not None:
            save_path = None if self.texture_folder is None else self.texture_folder / f"{obj.name}_texture.png"
            texture_data.apply_texture(obj, self.texture.texture, save_path)
        if add_morph_target_key:
            add_morph_target(self.reference_obj, self.scan, self.result)
        return obj, f"registered '{self.scan.name}' as '{obj.name}': " + summary(
            self.result, time.perf_counter() - self.started)


class FACEMORPH_OT_register_scan(bpy.types.Operator):
    """Deform the reference onto the active scan; the scan is left untouched"""

    bl_idname = "facemorph.register_scan"
    bl_label = "Register Scan"
    bl_options = {"REGISTER", "UNDO"}

    morph_target: bpy.props.BoolProperty(
        name="Morph Target", default=False,
        description="Also add the registered shape as a shape key on the reference")

    @classmethod
    def poll(cls, context):
        obj, ref = context.active_object, context.scene.facemorph.reference
        if ref is None:
            cls.poll_message_set("Choose the reference (Make Reference on a mesh with landmarks)")
            return False
        hint = "Select the scan to register (not the reference)"
        if polls.active_mesh(cls, context, hint, object_mode=True) is None:
            return False
        if obj == ref or reference.is_reference(obj):
            cls.poll_message_set(hint)
            return False
        return True

    def prepare(self, context):
        try:
            return RegistrationJob.from_context(context)
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, str(error))
            return None

    def execute(self, context):
        job = self.prepare(context)
        if job is None:
            return {"CANCELLED"}
        job.run()
        return self.complete(job)

    def complete(self, job):
        if job.error is not None:
            self.report({"ERROR"}, str(job.error))
            return {"CANCELLED"}
        obj, line = job.finish(self.morph_target)
        self.report({"INFO"}, line)
        return {"FINISHED"}

    def invoke(self, context, event):
        self.job = self.prepare(context)
        if self.job is None:
            return {"CANCELLED"}
        self.thread = threading.Thread(target=self.job.run, daemon=True)
        self.thread.start()
        self.timer = context.window_manager.event_timer_add(0.2, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self.job.cancel.set()
            self.stop(context)
            self.report({"WARNING"}, f"registration of '{self.job.scan.name}' cancelled; nothing was changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if self.thread.is_alive():
            elapsed = time.perf_counter() - self.job.started
            context.workspace.status_text_set(f"facemorph: registering '{self.job.scan.name}' "
                                              f"({elapsed:.0f} s) - Esc to cancel")
            return {"RUNNING_MODAL"}
        self.stop(context)
        return self.complete(self.job)

    def stop(self, context):
        context.window_manager.event_timer_remove(self.timer)
        context.workspace.status_text_set(None)


class FACEMORPH_PT_register(FacemorphPanel, bpy.types.Panel):
    bl_label = "Registration"
    bl_parent_id = "FACEMORPH_PT_main"

    def draw(self, context):
        settings = context.scene.facemorph
        layout = self.layout
        column = layout.column(align=True)
        for name in (*(knob.name for knob in KNOBS), "register_texture"):
            column.prop(settings, name)
        texture = layout.column(align=True)
        texture.enabled = settings.register_texture
        texture.prop(settings, "texture_size")
        texture.prop(settings, "texture_storage", expand=True)
        if settings.texture_storage == "SAVE":
            texture.prop(settings, "texture_folder")
        layout.operator("facemorph.register_scan")


CLASSES = (FACEMORPH_OT_register_scan, FACEMORPH_PT_register)
