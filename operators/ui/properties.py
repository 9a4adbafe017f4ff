"""Scene settings of facemorph (``scene.facemorph``): the current reference and model."""

import bpy

from ...facemorph_addon.registration.options import KNOBS, TEXTURE_SIZE

BLEND_RELATIVE = {"PATH_SUPPORTS_BLEND_RELATIVE"} if bpy.app.version >= (5, 0, 0) else set()
"""Options of a path property that accepts ``//`` (relative to the .blend file); older Blenders
accept it without the option."""


class FacemorphSceneSettings(bpy.types.PropertyGroup):
    reference: bpy.props.PointerProperty(
        name="Reference", type=bpy.types.Object,
        description="The reference head that scans are registered onto",
        poll=lambda self, obj: obj.type == "MESH")
    model_path: bpy.props.StringProperty(
        name="Model", subtype="FILE_PATH", options=BLEND_RELATIVE,
        description="The facemorph model file (.npz): written by Build Model, used for fitting and hole filling")
    examples: bpy.props.PointerProperty(
        name="Examples", type=bpy.types.Collection,
        description="Meshes in one topology (e.g. registered scans) to build the model from")
    identity_components: bpy.props.IntProperty(
        name="Components", min=0, default=0,
        description="Identity components to keep (0: decide by Variance)")
    identity_variance: bpy.props.FloatProperty(
        name="Variance", min=0.01, max=1.0, default=1.0,
        description="Fraction of the identity variance to keep when Components is 0 (1: all, plain PCA)")
    pack_model: bpy.props.BoolProperty(
        name="Pack Model", default=False,
        description="Build Model also packs the model file into the .blend, so the model head works "
                    "after the .blend moves without the file")
    standard_names: bpy.props.BoolProperty(
        name="ARKit / FACS Names", default=False,
        description="Build Model names the expression sliders by their ARKit blendshape names (jawopen, "
                    "mouthSmile_L -> jawOpen, mouthSmileLeft) and the six basic expressions by their FACS "
                    "action units (smile -> AU6+AU12); other labels are kept")
    mask_group: bpy.props.StringProperty(
        name="Mask", default="facemorph_mask",
        description="Vertex group of each scan that marks regions to exclude (hair, clothes, mouth interior)")
    identify_gallery: bpy.props.PointerProperty(
        name="Gallery", type=bpy.types.Collection,
        description="One neutral mesh per person (in the model's topology) that Identify ranks probes against")
    register_texture: bpy.props.BoolProperty(
        name="Texture", default=True,
        description="Also register the scan's texture (image or vertex colours) onto the reference's UVs")
    texture_storage: bpy.props.EnumProperty(
        name="Texture Image", default="PACK",
        items=(("PACK", "Pack", "Pack the registered texture image into the .blend file"),
               ("SAVE", "Save PNG", "Save the registered texture as <object>_texture.png into Texture Folder")),
        description="Where the registered texture image is kept")
    texture_folder: bpy.props.StringProperty(
        name="Texture Folder", default="//", subtype="DIR_PATH", options=BLEND_RELATIVE,
        description="Folder for the registered texture PNG files ('//' is the .blend file's folder)")
    units: bpy.props.StringProperty(
        name="Units", default="mm", description="Length unit of the scans and models, e.g. mm")
    use_modifiers: bpy.props.BoolProperty(
        name="Use Modifiers", default=True,
        description="Register what the viewport shows (the scan's modifiers applied); off: the scan's base mesh")
    prior_landmark_map: bpy.props.StringProperty(
        name="Landmark Map",
        description="For Transfer Prior and Regions from Prior: the reference's own landmark names as "
                    "the prior's, NAME=PRIOR_NAME separated by commas (pronasale=nose_tip, ...)")
    morph_target: bpy.props.BoolProperty(
        name="Morph Target", default=False,
        description="Register Scan also adds the registered shape as a shape key on the reference")


def knob_property(knob):
    """The scene property of a registration knob (:data:`KNOBS`): its label, default, range
    and help text with the command-line option."""
    common = {"name": knob.label, "default": knob.default, "description": f"{knob.help} ({knob.flag})"}
    if knob.kind is bool:
        return bpy.props.BoolProperty(**common)
    bounds = {key: value for key, value in (("min", knob.low), ("max", knob.high)) if value is not None}
    kind = bpy.props.IntProperty if knob.kind is int else bpy.props.FloatProperty
    return kind(**common, **bounds)


for _knob in (*KNOBS, TEXTURE_SIZE):
    FacemorphSceneSettings.__annotations__[_knob.name] = knob_property(_knob)

CLASSES = (FacemorphSceneSettings,)


def register_properties():
    bpy.types.Scene.facemorph = bpy.props.PointerProperty(
        type=FacemorphSceneSettings, description="facemorph's settings of this scene: reference, model, options")


def unregister_properties():
    del bpy.types.Scene.facemorph
