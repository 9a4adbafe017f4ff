"""facemorph's add-on preferences (Edit > Preferences > Add-ons > facemorph): where model
files go, and the defaults the operators use when the scene sets none (the reference
Register Scan loads, the prior Transfer Prior carries over, the registered texture's size)."""

from pathlib import Path

import bpy

from ...facemorph_addon.registration.options import TEXTURE_SIZE
from .properties import BLEND_RELATIVE

ADDON_NAME = __package__.rsplit(".", 2)[0]
"""The extension's module name (``bl_ext.<repository>.facemorph``), the preferences' id."""
ICT_PRESET = "ict"
"""The Default Reference / Default Prior value that names the bundled ICT face and its prior."""


class FacemorphPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_NAME

    model_folder: bpy.props.StringProperty(
        name="Model Folder", subtype="DIR_PATH", options=BLEND_RELATIVE,
        description="Where Build Model writes the model file when the scene names none: "
                    "<folder>/<examples collection>.npz ('//' is the .blend file's folder)")
    default_reference: bpy.props.StringProperty(
        name="Default Reference", subtype="FILE_PATH",
        description="The reference Register Scan loads when the scene has none: a reference file "
                    "(reference.json) or 'ict' for the bundled ICT face with its model; empty: none")
    default_prior: bpy.props.StringProperty(
        name="Default Prior", default=ICT_PRESET, subtype="FILE_PATH",
        description="The prior Transfer Prior carries onto the reference unless it is given one: "
                    "'ict' (the bundled ICT face prior) or a model file (.npz)")
    texture_size: bpy.props.IntProperty(
        name=TEXTURE_SIZE.label, default=TEXTURE_SIZE.default, min=TEXTURE_SIZE.low, max=TEXTURE_SIZE.high,
        description=f"{TEXTURE_SIZE.help}, used by Register Scan while the scene's own is not set")

    def draw(self, context):
        for name in ("model_folder", "default_reference", "default_prior", "texture_size"):
            self.layout.prop(self, name)


def addon_preferences(context):
    """The preferences, or None while the extension is not enabled under its name."""
    addon = context.preferences.addons.get(ADDON_NAME)
    return None if addon is None else addon.preferences


def default_model_path(context, examples):
    """The model file Build Model writes for the collection ``examples`` when the scene names
    none: in the preferences' Model Folder, or None without one."""
    preferences = addon_preferences(context)
    if preferences is None or not preferences.model_folder or examples is None:
        return None
    return Path(bpy.path.abspath(preferences.model_folder)) / f"{bpy.path.clean_name(examples.name)}.npz"


def default_reference(context):
    """The preferences' Default Reference (``"ict"`` or a reference file path), or ``""``."""
    preferences = addon_preferences(context)
    return "" if preferences is None else preferences.default_reference.strip()


def default_prior(context):
    """The preferences' Default Prior (``"ict"`` or a model file path; ``"ict"`` without preferences)."""
    preferences = addon_preferences(context)
    value = ICT_PRESET if preferences is None else preferences.default_prior.strip()
    return bpy.path.abspath(value) if value and value != ICT_PRESET else ICT_PRESET


def texture_size(context):
    """The registered texture's side: the scene's Texture Size once set, else the preferences'."""
    settings, preferences = context.scene.facemorph, addon_preferences(context)
    if settings.is_property_set(TEXTURE_SIZE.name) or preferences is None:
        return settings.texture_size
    return preferences.texture_size


CLASSES = (FacemorphPreferences,)
