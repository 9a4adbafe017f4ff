"""Load Reference and Save Reference: a reference head as a ``reference.json`` file and its mesh.

The file (``samples/reference/reference.json`` is one) names its mesh (``"mesh"``, an OBJ
or PLY relative to the file), ``"units"``, ``"landmarks"`` (name -> vertex index) and
``"regions"`` (name -> vertex indices). Load Reference imports the mesh, stores the
landmarks, makes the regions vertex groups and sets the object as the scene's reference;
Save Reference writes the reference object's mesh (``<stem>_mesh.obj``) and such a file beside it,
all of them or none; a path without ``.json`` gets it (as the file browser adds it), so that
``ref`` and ``ref.txt`` cannot both write ``ref_mesh.obj``.
A prior transferred onto the reference travels with it as ``<stem>.prior.npz`` beside the file
(where ``register`` looks for it): Save Reference writes it (or renames an older one there
``.old`` when the reference has none), Load Reference makes it the model.
"""

import json
import os
import shutil
from contextlib import ExitStack
from pathlib import Path

import bpy
import numpy as np
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ...facemorph_addon.files import atomic_path, check_file_targets, move_aside, vertex_index_array
from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.registration.landmarks import missing_required
from ...facemorph_addon.registration.reference_file import read_reference_info
from ...facemorph_addon.words import listed_names
from ..data import landmark_objects, mesh_data, model_cache, reference
from ..ui import polls
from .prior_reference import transferred_prior_path


def vertex_indices(info, path, count):
    """The landmarks (name -> index) and regions (name -> (k,) int64) of a reference file's
    :class:`~facemorph_addon.registration.reference_file.ReferenceInfo`, checked as vertex
    indices of a mesh of ``count`` vertices (a ``ValueError`` naming the file otherwise)."""
    what = f"reference file '{path}'"
    names = list(info.landmarks)
    indices = vertex_index_array(list(info.landmarks.values()), count, f"{what}: landmarks", labels=names)
    regions = {name: vertex_index_array(value, count, f"{what}: region '{name}'")
               for name, value in info.regions.items()}
    return dict(zip(names, indices.tolist())), regions


def load_reference_file(path, context):
    """Import a reference file as a new object, marked as the scene's reference; return it."""
    info = read_reference_info(path)
    obj = mesh_data.import_mesh_file(info.mesh_path, "reference mesh")
    try:
        found, regions = vertex_indices(info, path, len(obj.data.vertices))
    except ValueError:
        mesh = obj.data
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
        raise
    units = info.units
    obj.name = Path(path).stem if Path(path).stem != "reference" else info.mesh_path.stem
    settings = context.scene.facemorph
    reference.mark_reference(obj, found, regions, units or settings.units)
    settings.reference = obj
    if units:
        settings.units = units
    prior = transferred_prior_path(path)
    if prior.is_file():
        settings.model_path = model_cache.stored_path(prior)
        reference.set_reference_prior(obj, settings.model_path)
    return obj


def save_reference_file(obj, path, units):
    """Write ``obj``'s mesh (``<stem>_mesh.obj`` beside ``path``), its reference file ``path``
    in ``obj``'s own units (else ``units``) and the prior transferred onto it, if any
    (``<stem>.prior.npz``): all of them or, on any failure, none (each is written to a
    temporary first, and the reference file, which names the others, is moved into place last).

    Without a prior, an older ``<stem>.prior.npz`` there belongs to whatever was saved there
    before, yet ``register`` and Load Reference would take it as this reference's model. It is
    renamed to ``<stem>.prior.npz.old`` (:func:`~facemorph_addon.files.move_aside`) once the
    temporaries are written: never deleted, as it may be the only copy of a transfer, and not
    refused either, as saving a reference without its prior is a normal thing to do; the
    caller reports the rename. Should the rename fail, nothing is written.

    Returns
    -------
    written : list of pathlib.Path
        The files written besides ``path``.
    moved_aside : pathlib.Path or None
        Where the older prior now is.
    """
    path = Path(path)
    stored = reference.reference_prior(obj)
    source = Path(bpy.path.abspath(stored)) if stored else None
    has_prior = source is not None and source.is_file()
    prior = transferred_prior_path(path)
    mesh_path = path.with_name(f"{path.stem}_mesh.obj")
    written = [mesh_path, prior] if has_prior else [mesh_path]
    check_file_targets([path, *written])
    regions = {group.name: np.flatnonzero(mesh_data.vertex_group_mask(obj, group.name)).tolist()
               for group in obj.vertex_groups}
    info = {"mesh": mesh_path.name, "units": str(obj.get(reference.UNITS_PROPERTY) or units),
            "landmarks": landmark_objects.reference_landmarks(obj), "regions": regions}
    with ExitStack() as moves:
        moves.enter_context(atomic_path(path)).write_text(json.dumps(info) + "\n", encoding="utf-8")
        if has_prior and prior.resolve() != source.resolve():
            shutil.copyfile(source, moves.enter_context(atomic_path(prior)))
        mesh_data.export_mesh_to_temporary(obj, moves.enter_context(atomic_path(mesh_path)), mesh_path)
        moved_aside = move_aside(prior) if not has_prior and os.path.lexists(prior) else None
    return written, moved_aside


class FACEMORPH_OT_load_reference(bpy.types.Operator, ImportHelper):
    """Read a reference file (reference.json: mesh, units, landmarks, regions) and make it the reference"""

    bl_idname = "facemorph.load_reference"
    bl_label = "Load Reference"
    bl_options = {"REGISTER", "UNDO"}
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={"HIDDEN"})

    def execute(self, context):
        try:
            obj = load_reference_file(self.filepath, context)
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        lacking = missing_required(landmark_objects.reference_landmarks(obj))
        groups = sorted(group.name for group in obj.vertex_groups)
        level = {"WARNING"} if lacking or "face" not in groups else {"INFO"}
        prior = reference.reference_prior(obj)
        self.report(level, f"'{obj.name}' is the reference: {len(obj.data.vertices)} vertices, "
                           f"regions {listed_names(groups) or 'none'}" + (f"; its prior {prior} is the model" if prior else "")
                    + (f"; it lacks the landmarks {listed_names(lacking)}" if lacking else "")
                    + ("" if "face" in groups else "; without a 'face' region the whole mesh is "
                       "registered (Regions from Prior takes the prior's face region)"))
        return {"FINISHED"}


class FACEMORPH_OT_save_reference(bpy.types.Operator, ExportHelper):
    """Write the scene's reference (mesh, units, landmarks, vertex groups as regions) as a reference file"""

    bl_idname = "facemorph.save_reference"
    bl_label = "Save Reference"
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return polls.scene_reference(cls, context) is not None

    def execute(self, context):
        settings = context.scene.facemorph
        path = bpy.path.ensure_ext(self.filepath, self.filename_ext)
        try:
            written, moved_aside = save_reference_file(settings.reference, path, settings.units)
        except (ValueError, OSError, RuntimeError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        message = f"wrote {path} and {', '.join(file.name for file in written)}"
        if moved_aside is None:
            self.report({"INFO"}, message)
        else:
            stale = transferred_prior_path(path).name
            self.report({"WARNING"}, f"{message}; the reference has no prior, so the {stale} "
                                     f"already there (not its prior) is now {moved_aside.name}")
        return {"FINISHED"}


CLASSES = (FACEMORPH_OT_load_reference, FACEMORPH_OT_save_reference)
