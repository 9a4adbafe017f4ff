"""Scene settings of facemorph (``scene.facemorph``): the current reference and model."""

import bpy


class FacemorphSceneSettings(bpy.types.PropertyGroup):
    reference: bpy.props.PointerProperty(
        name="Reference", type=bpy.types.Object,
        description="The reference head that scans are registered onto",
        poll=lambda self, obj: obj.type == "MESH")
    model_path: bpy.props.StringProperty(
        name="Model", subtype="FILE_PATH",
        description="The facemorph model file (.npz) used for fitting and hole filling")


CLASSES = (FacemorphSceneSettings,)


def register_properties():
    bpy.types.Scene.facemorph = bpy.props.PointerProperty(type=FacemorphSceneSettings)


def unregister_properties():
    del bpy.types.Scene.facemorph
