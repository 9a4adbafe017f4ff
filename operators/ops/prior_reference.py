"""The "ICT face" reference preset: in one click in Blender, and as ``--reference ict`` of
``register`` and ``detect-landmarks``, with the model those commands use by default.

The preset is the bundled prior's mean face (:mod:`facemorph_addon.prior`) with its UVs,
landmarks and regions (as vertex groups). In Blender it is turned into Blender's frame
(Z up, looking along -Y) and the prior is transferred onto the new object, which gives the
scene a model in that frame (the surfaces coincide, so nothing is registered).
"""

from pathlib import Path

import bpy
import numpy as np

from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.models.model_file import save_model
from ...facemorph_addon.prior import load_prior, prior_path, prior_reference, transfer_prior
from ...facemorph_addon.registration.reference_file import ReferenceFile, read_reference_file
from ...facemorph_addon.words import listed_names
from ..data import mesh_data, model_cache, reference
from ..data.mesh_files import read_mesh_arrays
from ..ui.panels import FacemorphPanel
from ..ui.progress import progress
from .registration import BLENDER_UP, core_reference

PRESET_NAME = "ict"
"""The value of ``register --reference`` that selects the preset."""
OBJECT_NAME = "ICT face"
PRIOR_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""ICT's frame (Y up, looking along +Z) to Blender's (Z up, looking along -Y)."""
EYES_REGION = "eyes"


def is_preset(value):
    """Whether a ``--reference`` argument names the preset rather than a file."""
    return str(value) == PRESET_NAME


def preset_path():
    """The bundled prior file that the preset is read from."""
    return prior_path(PRESET_NAME)


def preset_reference():
    """The preset as a :class:`~facemorph_addon.registration.reference_file.ReferenceFile`
    in the prior's own frame (mm, Y up)."""
    prior = load_prior(PRESET_NAME)
    return ReferenceFile(prior_reference(prior, name="reference 'ict'"), prior.units,
                         prior.region_masks.get(EYES_REGION))


def transferred_prior_path(reference_path):
    """Where ``transfer-model`` puts a reference file's prior by default: ``<reference>.prior.npz``."""
    return Path(reference_path).with_suffix(".prior.npz")


def read_reference_argument(argument):
    """The reference of a ``--reference`` argument and the file it comes from: the preset
    (:func:`preset_reference`, from :func:`preset_path`) or a reference file read through
    Blender's importers.

    Returns
    -------
    reference_file : ReferenceFile
    path : pathlib.Path
    """
    if is_preset(argument):
        return preset_reference(), preset_path()
    return read_reference_file(argument, read_mesh_arrays, up=BLENDER_UP), Path(argument)


def default_model_path(reference_argument):
    """The model a command with ``--reference`` uses without ``--model``: the bundled prior
    for the preset, the prior transferred beside a reference file
    (:func:`transferred_prior_path`) if there is one, else None."""
    if is_preset(reference_argument):
        return preset_path()
    path = transferred_prior_path(reference_argument)
    return path if path.is_file() else None


def chosen_model_path(reference_argument, model_argument):
    """The model file of a command with ``--reference`` and ``--model`` (``register``,
    ``detect-landmarks``): ``--model``, else :func:`default_model_path`; prints which, or
    that there is none."""
    if model_argument:
        progress(f"model: {model_argument}")
        return model_argument
    path = default_model_path(reference_argument)
    if path is None:
        progress(f"model: none (no {transferred_prior_path(reference_argument).name} beside the "
                 "reference: transfer-model makes it; --model names another)")
    else:
        progress(f"model: {path} (the reference's prior; --model names another)")
    return path


def model_folder():
    """A folder for models the add-on writes for the user (the extension's user folder)."""
    if hasattr(bpy.utils, "extension_path_user") and __package__.startswith("bl_ext."):
        return Path(bpy.utils.extension_path_user(__package__.rsplit(".", 2)[0], path="models",
                                                  create=True))
    folder = Path(bpy.app.tempdir or "/tmp") / "facemorph_models"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def add_preset_object(context):
    """Create the ICT face object (Blender frame) with landmarks and regions; return it."""
    prior = load_prior(PRESET_NAME)
    vertices = prior.identity.mean.reshape(-1, 3) @ PRIOR_TO_BLENDER.T
    mesh = mesh_data.new_mesh(OBJECT_NAME, vertices, prior.faces, prior.uv, prior.uv_faces)
    obj = mesh_data.new_object(OBJECT_NAME, mesh, context.scene.collection)
    regions = {name: np.flatnonzero(mask) for name, mask in prior.region_masks.items()}
    reference.mark_reference(obj, prior.landmarks, regions, prior.units)
    return obj, prior


class FACEMORPH_OT_load_ict_reference(bpy.types.Operator):
    """Add the ICT face (bundled prior: landmarks, regions, UVs) and make it the reference with its model"""

    bl_idname = "facemorph.load_ict_reference"
    bl_label = "ICT Face Reference"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            obj, prior = add_preset_object(context)
            transfer = transfer_prior(prior, core_reference(obj), units=prior.units)
            path = model_folder() / "ict_face_blender.npz"
            save_model(path, transfer.model, compress=True)
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        settings = context.scene.facemorph
        settings.reference, settings.model_path, settings.units = obj, str(path), prior.units
        reference.set_reference_prior(obj, model_cache.stored_path(path))
        for selected in context.selected_objects:
            selected.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        self.report({"INFO"}, f"'{obj.name}' is the reference ({len(prior.landmarks)} landmarks, "
                              f"regions {listed_names(sorted(prior.region_masks))}); model {path}")
        return {"FINISHED"}


class FACEMORPH_PT_reference_presets(FacemorphPanel, bpy.types.Panel):
    bl_label = "Reference Presets and Priors"
    bl_parent_id = "FACEMORPH_PT_main"

    def draw(self, context):
        layout = self.layout
        layout.operator("facemorph.load_ict_reference")
        row = layout.row(align=True)
        row.operator("facemorph.load_reference")
        row.operator("facemorph.save_reference")
        layout.operator("facemorph.transfer_prior")
        layout.prop(context.scene.facemorph, "prior_landmark_map")


CLASSES = (FACEMORPH_OT_load_ict_reference, FACEMORPH_PT_reference_presets)
