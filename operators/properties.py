"""Scene settings of facemorph (``scene.facemorph``): the current reference and model."""

import bpy

from ..facemorph_addon.registration.pipeline import RegistrationOptions

DEFAULT_OPTIONS = RegistrationOptions()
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
    mask_group: bpy.props.StringProperty(
        name="Mask", default="facemorph_mask",
        description="Vertex group of each scan that marks regions to exclude (hair, clothes, mouth interior)")
    fsm_low: bpy.props.FloatProperty(
        name="Smoothness Low", min=0.0, default=DEFAULT_OPTIONS.fsm_low,
        description="Displacement smoothness below which a vertex follows the scan fully (--fsm-low)")
    wsmooth: bpy.props.FloatProperty(
        name="Smooth Weight", min=0.0, default=DEFAULT_OPTIONS.wsmooth,
        description="Data weight of vertices of medium smoothness (--wsmooth)")
    norm_cos: bpy.props.FloatProperty(
        name="Grazing Cosine", min=0.0, max=1.0, default=DEFAULT_OPTIONS.norm_cos,
        description="Ignore scan areas seen at a cosine below this (0: keep all) (--norm-cos)")
    no_rec: bpy.props.BoolProperty(
        name="No Model Fit", default=DEFAULT_OPTIONS.no_rec,
        description="Skip the model fit: start from the reference itself (--no-rec)")
    fill_with_expression: bpy.props.BoolProperty(
        name="Fill with Expression", default=DEFAULT_OPTIONS.fill_with_expression,
        description="Fill the parts the scan lacks from the expression model too; right for a model "
                    "built from complete shapes, not for one built from registrations, which knows only "
                    "its own fills there (--fill-with-expression)")
    identify_gallery: bpy.props.PointerProperty(
        name="Gallery", type=bpy.types.Collection,
        description="One neutral mesh per person (in the model's topology) that Identify ranks probes against")
    register_texture: bpy.props.BoolProperty(
        name="Texture", default=True,
        description="Also register the scan's texture (image or vertex colours) onto the reference's UVs")
    texture_size: bpy.props.IntProperty(
        name="Texture Size", default=1024, min=64, max=8192, description="Side of the registered texture (--tsize)")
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
    morph_target: bpy.props.BoolProperty(
        name="Morph Target", default=False,
        description="Register Scan also adds the registered shape as a shape key on the reference")


CLASSES = (FacemorphSceneSettings,)


def register_properties():
    bpy.types.Scene.facemorph = bpy.props.PointerProperty(
        type=FacemorphSceneSettings, description="facemorph's settings of this scene: reference, model, options")


def unregister_properties():
    del bpy.types.Scene.facemorph
