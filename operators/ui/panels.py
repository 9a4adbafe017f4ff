"""The facemorph sidebar in the 3D viewport (N panel, tab "facemorph")."""

import bpy


class FacemorphPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "facemorph"


class FACEMORPH_PT_main(FacemorphPanel, bpy.types.Panel):
    bl_label = "facemorph"

    def draw(self, context):
        settings = context.scene.facemorph
        layout = self.layout
        layout.prop(settings, "reference")
        layout.prop(settings, "model_path")
        layout.prop(settings, "units")


CLASSES = (FACEMORPH_PT_main,)
