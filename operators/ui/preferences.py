"""facemorph's add-on preferences (Edit > Preferences > Add-ons > facemorph)."""

from pathlib import Path

import bpy

from .properties import BLEND_RELATIVE

ADDON_NAME = __package__.rsplit(".", 2)[0]
"""The extension's module name (``bl_ext.<repository>.facemorph``), the preferences' id."""


class FacemorphPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_NAME

    model_folder: bpy.props.StringProperty(
        name="Model Folder", subtype="DIR_PATH", options=BLEND_RELATIVE,
        description="Where Build Model writes the model file when the scene names none: "
                    "<folder>/<examples collection>.npz ('//' is the .blend file's folder)")

    def draw(self, context):
        self.layout.prop(self, "model_folder")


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


CLASSES = (FacemorphPreferences,)
