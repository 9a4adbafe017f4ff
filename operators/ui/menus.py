"""facemorph in Blender's menus, so its tools are found with F3 and where artists look:
File > Import / Export (reference files, landmarks), Object > facemorph (reference, landmarks, registration,
model, hole filling, identify) and the Shape Keys menu of the mesh properties (the model
head's sliders)."""

import bpy

OBJECT_OPERATORS = ("facemorph.make_reference", "facemorph.regions_from_prior", "facemorph.detect_landmarks",
                    "facemorph.place_landmarks", "facemorph.register_scan", "facemorph.show_heatmap",
                    "facemorph.build_model", "facemorph.fill_holes", "facemorph.identify")
SHAPE_KEY_OPERATORS = ("facemorph.random_face", "facemorph.reset_identity", "facemorph.remove_expression",
                       "facemorph.fit_to_selected", "facemorph.transfer_expression", "facemorph.pack_model")


class FACEMORPH_MT_object(bpy.types.Menu):
    bl_label = "facemorph"
    bl_idname = "FACEMORPH_MT_object"

    def draw(self, context):
        for name in OBJECT_OPERATORS:
            self.layout.operator(name)


def draw_import(self, context):
    self.layout.operator("facemorph.load_reference", text="facemorph Reference (.json)")
    self.layout.operator("facemorph.import_landmarks", text="facemorph Landmarks (.json)")


def draw_export(self, context):
    self.layout.operator("facemorph.save_reference", text="facemorph Reference (.json)")
    self.layout.operator("facemorph.export_landmarks", text="facemorph Landmarks (.json)")


def draw_object(self, context):
    self.layout.separator()
    self.layout.menu(FACEMORPH_MT_object.bl_idname)


def draw_shape_keys(self, context):
    self.layout.separator()
    for name in SHAPE_KEY_OPERATORS:
        self.layout.operator(name)


MENU_ENTRIES = (("TOPBAR_MT_file_import", draw_import), ("TOPBAR_MT_file_export", draw_export),
                ("VIEW3D_MT_object", draw_object), ("MESH_MT_shape_key_context_menu", draw_shape_keys))
"""Blender menu (by class name) and the function that draws facemorph's entries into it."""

CLASSES = (FACEMORPH_MT_object,)


def append_menus():
    for menu, draw in MENU_ENTRIES:
        getattr(bpy.types, menu).append(draw)


def remove_menus():
    for menu, draw in MENU_ENTRIES:
        getattr(bpy.types, menu).remove(draw)
