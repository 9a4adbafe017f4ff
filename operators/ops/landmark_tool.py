"""Place Landmarks (a modal ray-cast tool), Make Reference, and landmark JSON import/export.

On a scan, a click puts the next landmark at the hit point (an empty parented to the
scan). On a reference, the landmark is the vertex nearest to the hit (stored as a vertex
index). Landmarks are asked for in a fixed order: the reference's, or the thesis's five
followed by optional ones.
"""

import bpy
import numpy as np
from bpy_extras import view3d_utils
from bpy_extras.io_utils import ExportHelper, ImportHelper
from mathutils import Vector

from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.registration.landmarks import (OPTIONAL_LANDMARKS, REQUIRED_LANDMARKS, match_landmark_names,
                                                      missing_required, read_landmarks, write_landmarks)
from ...facemorph_addon.words import listed_names
from ..data import landmark_objects, mesh_data, reference
from ..ui import polls
from ..ui.panels import FacemorphPanel
from . import detect_landmarks_tool, prior

WITHOUT_FACE_REGION = ("without a 'face' vertex group the whole head is registered (on the samples "
                       "about 6 mm median error instead of 1 mm)")
"""What a reference without a ``face`` region costs, as Make Reference and the panel say it."""


def landmark_order(context):
    """Names asked for, in order: the current reference's landmarks, else the defaults."""
    ref = context.scene.facemorph.reference
    names = list(landmark_objects.reference_landmarks(ref)) if ref is not None else []
    return names or [*REQUIRED_LANDMARKS, *OPTIONAL_LANDMARKS]


def place_landmark(obj, name, local_point):
    """Put landmark ``name`` of ``obj`` at ``local_point`` (object coordinates).

    A reference stores the index of the nearest vertex; a scan an empty at the point.
    """
    if reference.is_reference(obj):
        stored = landmark_objects.reference_landmarks(obj)
        stored.update(nearest_vertices(obj, {name: local_point}))
        landmark_objects.set_reference_landmarks(obj, stored)
        return
    placed = landmark_objects.scan_landmarks(obj)
    placed[name] = np.asarray(local_point, dtype=np.float64)
    landmark_objects.set_scan_landmarks(obj, placed)


def remove_landmark(obj, name):
    """Remove landmark ``name`` from a scan or a reference (no-op if absent)."""
    if reference.is_reference(obj):
        stored = landmark_objects.reference_landmarks(obj)
        stored.pop(name, None)
        landmark_objects.set_reference_landmarks(obj, stored)
        return
    placed = landmark_objects.scan_landmarks(obj)
    if placed.pop(name, None) is not None:
        landmark_objects.set_scan_landmarks(obj, placed)


def hit_on_object(obj, origin, direction):
    """First hit of the world-space ray ``origin + t direction`` on ``obj``, in object coordinates."""
    inverse = obj.matrix_world.inverted()
    local_origin = inverse @ Vector(origin)
    local_direction = inverse @ (Vector(origin) + Vector(direction)) - local_origin
    hit, location, _, _ = obj.ray_cast(local_origin, local_direction)
    return Vector(location) if hit else None


def ray_cast_view(obj, region, region_3d, coordinates):
    """The hit on ``obj`` of the view ray through ``coordinates`` (region pixels)."""
    origin = view3d_utils.region_2d_to_origin_3d(region, region_3d, coordinates)
    direction = view3d_utils.region_2d_to_vector_3d(region, region_3d, coordinates)
    return hit_on_object(obj, origin, direction)


class FACEMORPH_OT_place_landmarks(bpy.types.Operator):
    """Click landmarks onto the active mesh in a fixed order (Ctrl+Z undoes the last click)"""

    bl_idname = "facemorph.place_landmarks"
    bl_label = "Place Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    only: bpy.props.StringProperty(name="Landmark", description="Place only this landmark (re-place it)")

    @classmethod
    def poll(cls, context):
        if polls.active_mesh(cls, context, "Select the scan or reference mesh to place landmarks on") is None:
            return False
        if context.area is None or context.area.type != "VIEW_3D":
            cls.poll_message_set("Run it from the 3D viewport")
            return False
        return True

    def invoke(self, context, event):
        self.obj = context.active_object
        self.queue = [self.only] if self.only else [name for name in landmark_order(context)]
        self.placed = []
        context.window_manager.modal_handler_add(self)
        self.update_header(context)
        return {"RUNNING_MODAL"}

    def update_header(self, context):
        if self.queue:
            context.area.header_text_set(
                f"Place '{self.queue[0]}' ({len(self.placed) + 1} of {len(self.placed) + len(self.queue)}): "
                "click on the mesh | Ctrl+Z undo last | S skip | Enter/Esc finish")
        else:
            context.area.header_text_set(None)

    def modal(self, context, event):
        if event.type == "LEFTMOUSE" and event.value == "PRESS":
            coordinates = (event.mouse_region_x, event.mouse_region_y)
            hit = ray_cast_view(self.obj, context.region, context.region_data, coordinates)
            if hit is not None:
                name = self.queue.pop(0)
                place_landmark(self.obj, name, hit)
                self.placed.append(name)
        elif event.type == "Z" and event.ctrl and event.value == "PRESS" and self.placed:
            name = self.placed.pop()
            remove_landmark(self.obj, name)
            self.queue.insert(0, name)
        elif event.type == "S" and event.value == "PRESS" and self.queue:
            self.queue.pop(0)
        elif event.type in {"RET", "ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            self.queue = []
        elif event.type in {"MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE"}:
            return {"PASS_THROUGH"}
        self.update_header(context)
        if not self.queue:
            self.report({"INFO"}, f"placed {len(self.placed)} landmarks on '{self.obj.name}'")
            return {"FINISHED"}
        return {"RUNNING_MODAL"}


def nearest_vertices(obj, points):
    """``{name: index}``: the vertex of ``obj`` nearest to each of ``{name: xyz}`` (local coordinates)."""
    vertices = mesh_data.mesh_vertices(obj.data)
    return {name: int(np.argmin(np.linalg.norm(vertices - np.asarray(point), axis=1)))
            for name, point in points.items()}


class FACEMORPH_OT_make_reference(bpy.types.Operator):
    """Make the active mesh the reference that scans are registered onto"""

    bl_idname = "facemorph.make_reference"
    bl_label = "Make Reference"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return polls.active_mesh(cls, context, "Select the mesh to use as the reference") is not None

    def execute(self, context):
        obj = context.active_object
        stored = {**landmark_objects.reference_landmarks(obj), **nearest_vertices(obj, landmark_objects.scan_landmarks(obj))}
        landmark_objects.set_scan_landmarks(obj, {})
        reference.mark_reference(obj, stored, {}, context.scene.facemorph.units)
        context.scene.facemorph.reference = obj
        lacking = missing_required(landmark_objects.reference_landmarks(obj))
        offer = ("Regions from Prior takes the face, eyes, lips and mouth-interior regions from the "
                 "bundled prior (or paint a 'face' group)")
        if lacking:
            self.report({"WARNING"}, f"reference '{obj.name}' still needs landmarks {listed_names(lacking)}: place them "
                                     "with Place Landmarks"
                        + (f"; {WITHOUT_FACE_REGION}: then {offer}" if prior.lacks_face_region(obj) else ""))
        elif prior.lacks_face_region(obj):
            self.report({"WARNING"}, f"'{obj.name}' is the reference, but {WITHOUT_FACE_REGION}: {offer}")
        else:
            self.report({"INFO"}, f"'{obj.name}' is the reference ({len(stored)} landmarks)")
        return {"FINISHED"}


class FACEMORPH_OT_import_landmarks(bpy.types.Operator, ImportHelper):
    """Read landmarks (JSON: name -> [x, y, z] in the mesh's coordinates) onto the active mesh"""

    bl_idname = "facemorph.import_landmarks"
    bl_label = "Import Landmarks"
    bl_options = {"REGISTER", "UNDO"}
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return polls.active_mesh(cls, context, "Select the mesh to read landmarks onto") is not None

    def execute(self, context):
        obj = context.active_object
        try:
            read = read_landmarks(self.filepath)
        except ValueError as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        for name, point in read.items():
            place_landmark(obj, name, point)
        warning = None if reference.is_reference(obj) else match_landmark_names(read, landmark_order(context)).warning(
            "not the reference's, so Register Scan ignores them until renamed")
        self.report({"WARNING"} if warning else {"INFO"}, f"read {len(read)} landmarks onto '{obj.name}'"
                    + (f"; {warning}" if warning else ""))
        return {"FINISHED"}


class FACEMORPH_OT_export_landmarks(bpy.types.Operator, ExportHelper):
    """Write the active mesh's landmarks as JSON (name -> [x, y, z] in the mesh's coordinates)"""

    bl_idname = "facemorph.export_landmarks"
    bl_label = "Export Landmarks"
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return polls.active_mesh(cls, context, "Select the mesh whose landmarks to write") is not None

    def execute(self, context):
        obj = context.active_object
        positions = landmark_positions(obj)
        try:
            write_landmarks(self.filepath, positions)
        except OSError as error:
            self.report({"ERROR"}, f"cannot write '{self.filepath}': {error.strerror or error}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"wrote {len(positions)} landmarks of '{obj.name}' to {self.filepath}")
        return {"FINISHED"}


def landmark_positions(obj):
    """``{name: xyz}`` of a scan's or a reference's landmarks, in object coordinates."""
    if reference.is_reference(obj):
        vertices = mesh_data.mesh_vertices(obj.data)
        return {name: vertices[index] for name, index in landmark_objects.reference_landmarks(obj).items()}
    return landmark_objects.scan_landmarks(obj)


class FACEMORPH_PT_landmarks(FacemorphPanel, bpy.types.Panel):
    bl_label = "Reference and Landmarks"
    bl_parent_id = "FACEMORPH_PT_main"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        layout.operator("facemorph.make_reference")
        if obj is None or obj.type != "MESH":
            layout.label(text="Select a scan or the reference")
            return
        row = layout.row(align=True)
        row.operator("facemorph.place_landmarks").only = ""
        row.operator("facemorph.detect_landmarks", text="", icon="SHADERFX")
        row.operator("facemorph.import_landmarks", text="", icon="IMPORT")
        row.operator("facemorph.export_landmarks", text="", icon="EXPORT")
        placed = landmark_positions(obj)
        doubtful = detect_landmarks_tool.low_confidence(obj, placed)
        column = layout.column(align=True)
        for name in landmark_order(context):
            row = column.row(align=True)
            row.label(text=name, icon="ERROR" if name in doubtful
                      else "CHECKMARK" if name in placed else "BLANK1")
            row.operator("facemorph.place_landmarks", text="", icon="RESTRICT_SELECT_OFF").only = name
        lacking = missing_required(landmark_objects.reference_landmarks(obj)) if reference.is_reference(obj) else []
        if lacking:
            layout.label(text=f"Missing: {', '.join(lacking)}", icon="ERROR")
        if obj == context.scene.facemorph.reference and prior.lacks_face_region(obj):
            column = layout.column(align=True)
            column.label(text="No 'face' region: the whole head is registered", icon="ERROR")
            column.label(text="(samples: about 6 mm median error instead of 1 mm)")
            column.operator("facemorph.regions_from_prior")
        if not reference.is_reference(obj):
            layout.prop_search(context.scene.facemorph, "mask_group", obj, "vertex_groups",
                               text="Mask")


CLASSES = (FACEMORPH_OT_place_landmarks, FACEMORPH_OT_make_reference,
           FACEMORPH_OT_import_landmarks, FACEMORPH_OT_export_landmarks, FACEMORPH_PT_landmarks)
