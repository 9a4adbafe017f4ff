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

from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.geometry.heatmap import heatmap_colors
from ...facemorph_addon.geometry.mesh import median_edge_length
from ...facemorph_addon.registration.batch import BatchScan, register_batch
from ...facemorph_addon.registration.landmarks import MIN_MATCHING_LANDMARKS, missing_required
from ...facemorph_addon.registration.options import KNOBS, RegistrationOptions, options_from_knobs
from ...facemorph_addon.registration.cancellation import RegistrationCancelled
from ...facemorph_addon.registration.pipeline import Reference
from ...facemorph_addon.registration.reference_file import EYES_REGION, FACE_REGION, ReferenceLandmarksError
from ...facemorph_addon.registration.results_folder import REGISTERED_SUFFIX
from ...facemorph_addon.texture.scan_texture import register_scan_texture
from ...facemorph_addon.words import listed_names
from ..data import (landmark_objects, mesh_data, model_cache, model_texture, object_labels, reference, result_info,
                    scan_source, texture_data)
from ..ui import polls, preferences, scan_queue
from ..ui.panels import FacemorphPanel
from ..ui.scan_queue import RESULT_SCAN_PROPERTY

BLENDER_UP = (0.0, 0.0, 1.0)
DISTANCE_ATTRIBUTE = "facemorph_distance"
SMOOTHNESS_ATTRIBUTE = "facemorph_smoothness"
HEATMAP_ATTRIBUTE = "facemorph_heatmap"
HEATMAP_EDGE_FRACTION = 0.5
"""Distance shown as full red in the heatmap, as a fraction of the reference's median edge."""


def core_reference(obj, landmark_map=None):
    """The registration :class:`Reference` of a reference object (Z up, Blender's frame).

    ``landmark_map`` (own name -> a prior's name) lets a landmark count as the required
    one it maps to; the landmarks keep their own names.

    Raises
    ------
    ReferenceLandmarksError
        If the object lacks any of the required landmarks.
    """
    stored = landmark_objects.reference_landmarks(obj)
    lacking = missing_required((landmark_map or {}).get(name, name) for name in stored)
    if lacking:
        raise ReferenceLandmarksError(f"reference '{obj.name}' lacks the landmarks {listed_names(lacking)}: "
                         "place them with Place Landmarks")
    vertices, faces = mesh_data.mesh_vertices(obj.data), mesh_data.mesh_faces(obj.data)
    uv, uv_faces = mesh_data.mesh_uv(obj.data)
    face_mask = mesh_data.optional_vertex_group_mask(obj, FACE_REGION)
    return Reference.from_mesh(vertices, faces, stored, face_mask, uv=uv, uv_faces=uv_faces,
                               up=BLENDER_UP, name=f"reference '{obj.name}'", units=reference.reference_units(obj))


def scan_inputs(obj, mask_group, source=None):
    """``(vertices, faces, landmarks, exclude, detected)`` of a scan object, in its local
    coordinates.

    The landmarks are those of ``obj`` (``detected``: the names still where Detect Landmarks
    put them); the mesh and the mask are read from ``source`` (default ``obj``; e.g. its
    evaluated mesh, see :mod:`..data.scan_source`).
    """
    source = source or obj
    placed = landmark_objects.scan_landmarks(obj)
    if len(placed) < MIN_MATCHING_LANDMARKS:
        raise ValueError(f"scan '{obj.name}' has {len(placed)} landmarks, needs at least "
                         f"{MIN_MATCHING_LANDMARKS}: find them with Detect Landmarks (then check them) "
                         "or place them with Place Landmarks")
    exclude = mesh_data.optional_vertex_group_mask(source, mask_group)
    return (mesh_data.mesh_vertices(source.data), mesh_data.mesh_faces(source.data), placed, exclude,
            landmark_objects.still_detected(obj, placed))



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
    directly); its object transform places it onto the scan. It carries the scan's person
    and expression, so a second result (``.001``) keeps the scan's label.
    """
    name = f"{scan.name}{REGISTERED_SUFFIX}"
    mesh = mesh_data.new_mesh(name, result.model_vertices, reference_core.faces, reference_core.uv,
                              reference_core.uv_faces)
    copy_materials(reference_obj.data, mesh)
    write_quality(mesh, result, heatmap_limit(reference_core, result))
    collection = scan.users_collection[0] if scan.users_collection else bpy.context.scene.collection
    obj = mesh_data.new_object(name, mesh, collection)
    obj.matrix_world = scan.matrix_world @ Matrix(result.pose.matrix().tolist())
    obj[RESULT_SCAN_PROPERTY] = scan.name
    obj.facemorph_person, obj.facemorph_expression = object_labels.object_label(scan)
    return obj


def add_morph_target(reference_obj, scan, result):
    """A shape key on the reference holding the registered shape in the reference's frame."""
    return mesh_data.add_shape_key(reference_obj, scan.name, result.model_vertices, value=0.0)


def scan_colours(source):
    """Per-vertex RGB of a scan's colour source for registration, or None without one."""
    return None if source is None else source.vertex_rgb()


class RegistrationJob:
    """Inputs gathered on the main thread, and the registration run (possibly in a thread).

    ``texture_size`` None skips the registered texture; ``texture_folder`` None packs it,
    else it is saved there as ``<object>_texture.png``. A ``texture_model`` (thesis 4.3)
    joins the approximation step and fills the texture. ``source`` is the object whose mesh
    is registered (default the scan), ``source_name`` says which mesh it is. The scan and
    the reference are held by name: either may be removed (or undone) while the job runs.
    """

    def __init__(self, scan, reference_obj, model=None, options=RegistrationOptions(), mask_group="",
                 texture_size=None, texture_model=None, texture_folder=None, source=None,
                 source_name="base mesh"):
        source = source or scan
        self.scan_name, self.reference_name, self.source_name = scan.name, reference_obj.name, source_name
        self.model, self.options = model, options
        self.reference = core_reference(reference_obj)
        self.reference_units = reference.reference_units(reference_obj)
        self.eyes = mesh_data.optional_vertex_group_mask(reference_obj, EYES_REGION)
        self.inputs = scan_inputs(scan, mask_group, source)
        self.texture_size, self.texture_model, self.texture_folder = texture_size, texture_model, texture_folder
        wants_colour = texture_size is not None or texture_model is not None
        self.colour = texture_data.texture_source(source) if wants_colour else None
        self.result, self.texture, self.error, self.started = None, None, None, time.perf_counter()
        self.cancel = threading.Event()
        self.stages_done = 0

    @classmethod
    def from_context(cls, context, scan=None):
        """The job for ``scan`` (default the active object) and the scene's reference, model and settings."""
        settings = context.scene.facemorph
        scan = scan or context.active_object
        texture_size = preferences.texture_size(context) if settings.register_texture else None
        folder = texture_data.texture_folder(settings.texture_storage, settings.texture_folder) \
            if texture_size else None
        texture_model = model_texture.texture_model_beside(settings.model_path) if settings.model_path else None
        with scan_source.scan_geometry(context, scan, settings.use_modifiers) as (source, source_name):
            return cls(scan, settings.reference, model_cache.scene_model(context, required=False),
                       options_from_knobs(settings), settings.mask_group, texture_size, texture_model, folder,
                       source, source_name)

    def stage_finished(self, stage):
        """Called by the core as each stage ends: count it (the progress)."""
        self.stages_done += 1

    def run(self):
        """Register the scan through the core's batch driver (one scan) and its texture."""
        vertices, faces, placed, exclude, detected = self.inputs
        scan = BatchScan.from_arrays(vertices, faces, placed, colors=scan_colours(self.colour), exclude=exclude,
                                     name=f"scan '{self.scan_name}'", detected_landmarks=sorted(detected))
        try:
            outcome = register_batch([scan], self.reference, self.model, options=self.options,
                                     texture_model=self.texture_model, keep_results=True,
                                     cancelled=self.cancel.is_set,
                                     stage_finished=self.stage_finished).outcomes[0]
            if outcome.status == "failed":
                self.error = outcome.message
                return
            self.result = outcome.result
            if self.colour is not None and self.texture_size:
                self.texture = register_scan_texture(self.colour, self.reference, self.result,
                                                     self.texture_size, self.texture_model, self.eyes)
        except (ValueError, OSError, RegistrationCancelled) as error:
            self.error = error

    def removed(self):
        """A message when the scan or the reference left the scene since the job started, else None."""
        objects = bpy.context.scene.objects
        for role, name in (("scan", self.scan_name), ("reference", self.reference_name)):
            if objects.get(name) is None:
                return f"the {role} '{name}' was removed (or undone) during its registration; nothing was changed"
        return None

    def finish(self, add_morph_target_key=False):
        """Create the result object (main thread); return it and the report line.

        Raises
        ------
        ValueError
            If the scan or the reference was removed while the job ran.
        """
        removed = self.removed()
        if removed is not None:
            raise ValueError(removed)
        scan, reference_obj = bpy.data.objects[self.scan_name], bpy.data.objects[self.reference_name]
        obj = result_object(scan, reference_obj, self.reference, self.result)
        info = result_info.registration_info(self.result, heatmap_limit(self.reference, self.result),
                                             self.reference_units, self.source_name)
        result_info.store_info(obj, info)
        if self.texture is not None:
            save_path = None if self.texture_folder is None else self.texture_folder / f"{obj.name}_texture.png"
            texture_data.apply_texture(obj, self.texture.texture, save_path)
        if add_morph_target_key:
            add_morph_target(reference_obj, scan, self.result)
        return obj, f"registered '{scan.name}' as '{obj.name}': " + result_info.summary_line(
            info, time.perf_counter() - self.started)


def load_default_reference(context):
    """Load the preferences' Default Reference when the scene has no reference, keeping the
    selection; return the report line, or None when the scene has one.

    Raises
    ------
    ValueError
        If it cannot be loaded (the message names it).
    """
    if context.scene.facemorph.reference is not None:
        return None
    source = preferences.default_reference(context)
    view_layer = context.view_layer
    active, selected = view_layer.objects.active, set(context.selected_objects)
    try:
        if source == preferences.ICT_PRESET:
            bpy.ops.facemorph.load_ict_reference()
        else:
            bpy.ops.facemorph.load_reference(filepath=bpy.path.abspath(source))
    except RuntimeError as error:
        raise ValueError(f"the Default Reference '{source}' of the preferences: {error}") from error
    for obj in view_layer.objects:
        obj.select_set(obj in selected)
    view_layer.objects.active = active
    return f"loaded the Default Reference '{source}' of the preferences as '{context.scene.facemorph.reference.name}'"


class FACEMORPH_OT_register_scan(bpy.types.Operator):
    """Deform the reference onto each selected scan in turn; the scans are left untouched"""

    bl_idname = "facemorph.register_scan"
    bl_label = "Register Scan"
    bl_options = {"REGISTER", "UNDO"}

    morph_target: bpy.props.BoolProperty(
        name="Morph Target", default=False,
        description="Also add the registered shape as a shape key on the reference")

    @classmethod
    def poll(cls, context):
        uses_default = context.scene.facemorph.reference is None and preferences.default_reference(context)
        if not uses_default and polls.scene_reference(cls, context) is None:
            return False
        return polls.active_scan(cls, context, "Select the scan to register") is not None

    def prepare(self, context, name):
        try:
            return RegistrationJob.from_context(context, bpy.data.objects[name])
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return None

    def reference_ready(self, context):
        """Load the Default Reference if the scene needs it; False after reporting why it failed."""
        try:
            loaded = load_default_reference(context)
        except ValueError as error:
            self.report({"ERROR"}, error_text(error))
            return False
        if loaded:
            self.report({"INFO"}, loaded)
        return True

    def execute(self, context):
        if not self.reference_ready(context):
            return {"CANCELLED"}
        finished = 0
        for name in scan_queue.selected_scans(context):
            job = self.prepare(context, name)
            if job is not None:
                job.run()
                finished += self.complete(job)
        return {"FINISHED"} if finished else {"CANCELLED"}

    def complete(self, job):
        """Report the job's outcome and create its result; 1 when a result was made, else 0."""
        if job.error is None:
            try:
                _, line = job.finish(self.morph_target)
            except ValueError as error:
                job.error = error
        if job.error is not None:
            self.report({"ERROR"}, error_text(job.error))
            return 0
        self.report({"WARNING"} if job.result.warnings else {"INFO"}, line)
        return 1

    def invoke(self, context, event):
        if not self.reference_ready(context):
            return {"CANCELLED"}
        self.run = scan_queue.QueueRun(scan_queue.selected_scans(context), lambda name: self.prepare(context, name),
                                       self.complete)
        if not self.run.start_next():
            return {"CANCELLED"}
        self.timer = context.window_manager.event_timer_add(0.2, window=context.window)
        context.window_manager.progress_begin(0, 100)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            return self.end(context, self.run.stop(f"registration of '{self.run.job.scan_name}' cancelled; "
                                                   "it changed nothing"))
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        ended = self.run.step()
        if ended is None:
            text, percent = self.run.status()
            context.workspace.status_text_set(text)
            context.window_manager.progress_update(percent)
            return {"RUNNING_MODAL"}
        return self.end(context, ended)

    def end(self, context, message):
        """Clear the timer, progress and status; report ``message`` (why it stopped early) if any."""
        context.window_manager.event_timer_remove(self.timer)
        context.window_manager.progress_end()
        context.workspace.status_text_set(None)
        if message:
            self.report({"WARNING"}, message)
        return {"FINISHED"} if self.run.finished else {"CANCELLED"}


class FACEMORPH_PT_register(FacemorphPanel, bpy.types.Panel):
    bl_label = "Registration"
    bl_parent_id = "FACEMORPH_PT_main"

    def draw(self, context):
        settings = context.scene.facemorph
        layout = self.layout
        column = layout.column(align=True)
        for name in (*(knob.name for knob in KNOBS), "use_modifiers", "morph_target", "register_texture"):
            column.prop(settings, name)
        texture = layout.column(align=True)
        texture.enabled = settings.register_texture
        texture.prop(settings, "texture_size")
        texture.prop(settings, "texture_storage", expand=True)
        if settings.texture_storage == "SAVE":
            texture.prop(settings, "texture_folder")
        draw_landmark_offer(layout, context)
        layout.operator("facemorph.register_scan").morph_target = settings.morph_target
        result_info.draw_info(layout, context.active_object)


def draw_landmark_offer(layout, context):
    """Above Register Scan: Detect Landmarks, when the active scan has too few landmarks."""
    scan = context.active_object
    if not scan_queue.is_scan(scan, context):
        return
    count = len(landmark_objects.landmark_empties(scan))
    if count >= MIN_MATCHING_LANDMARKS:
        return
    box = layout.box()
    box.label(text=f"'{scan.name}' has {count} landmarks: detect them, check, then register",
              icon="INFO")
    box.operator("facemorph.detect_landmarks")


CLASSES = (FACEMORPH_OT_register_scan, FACEMORPH_PT_register)
