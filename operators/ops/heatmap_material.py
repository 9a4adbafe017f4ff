"""Show Heatmap: a ready material that shows a registered result's distance heatmap in
Material Preview and renders, so the viewport's colour mode need not change."""

import bpy

from ..data import result_info
from ..ui import polls
from .registration import HEATMAP_ATTRIBUTE

MATERIAL_NAME = "facemorph_heatmap"


def heatmap_material():
    """The shared heatmap material (created once): the heatmap colour attribute as base colour."""
    material = bpy.data.materials.get(MATERIAL_NAME)
    if material is not None:
        return material
    material = bpy.data.materials.new(MATERIAL_NAME)
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    nodes = material.node_tree.nodes
    shader = next(node for node in nodes if node.type == "BSDF_PRINCIPLED")
    shader.inputs["Roughness"].default_value = 1.0
    colour = nodes.new("ShaderNodeVertexColor")
    colour.layer_name = HEATMAP_ATTRIBUTE
    material.node_tree.links.new(colour.outputs["Color"], shader.inputs["Base Color"])
    return material


def shows_heatmap(obj):
    """Whether the object's slots show the heatmap material (linked to the object)."""
    return bool(obj.material_slots) and all(slot.link == "OBJECT" and slot.material is not None
                                            and slot.material.name == MATERIAL_NAME for slot in obj.material_slots)


def toggle_heatmap(obj):
    """Show the heatmap material in every slot of ``obj`` (object-linked, so the mesh keeps its
    own materials), or go back to them; True when the heatmap is shown after the call."""
    if shows_heatmap(obj):
        for slot in obj.material_slots:
            slot.link = "DATA"
        return False
    if not obj.material_slots:
        obj.data.materials.append(None)
    material = heatmap_material()
    for slot in obj.material_slots:
        slot.link = "OBJECT"
        slot.material = material
    return True


class FACEMORPH_OT_show_heatmap(bpy.types.Operator):
    """Show the active registered result's distance heatmap as its material, or its own materials again"""

    bl_idname = "facemorph.show_heatmap"
    bl_label = "Show Heatmap"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = polls.active_mesh(cls, context, "Select a registered result", object_mode=True)
        if obj is not None and result_info.stored_info(obj) is None:
            cls.poll_message_set("Select a registered result (Register Scan makes them)")
            return False
        return obj is not None

    def execute(self, context):
        obj = context.active_object
        shown = toggle_heatmap(obj)
        self.report({"INFO"}, f"'{obj.name}' shows " + ("its distance heatmap" if shown else "its own materials"))
        return {"FINISHED"}


CLASSES = (FACEMORPH_OT_show_heatmap,)
