"""Priors on the command line and in Blender: ``make-prior``, ``transfer-model``, Transfer Prior.

``blender -b -c facemorph make-prior --ict DIR -o PRIOR.npz`` builds the generic prior from
ICT-FaceKit (:func:`facemorph_addon.prior.make_ict_prior`). ``transfer-model --prior
ict|MODEL.npz --reference REF.json -o MODEL.npz`` transfers a prior onto a reference file's
mesh (:func:`facemorph_addon.prior.transfer_prior`) and writes the model with a report
``<MODEL>.transfer.json``; the *Transfer Prior* operator does the same for the scene's
reference, shows the result as a model head with sliders, and gives the reference the
prior's regions it lacks (``face``, ``eyes`` ...) as vertex groups. *Regions from Prior*
gives the reference only those regions (what Make Reference on a bare mesh offers).
"""

import argparse
import json
import re
from functools import partial
from pathlib import Path

import bpy
import numpy as np

from ...facemorph_addon.files import write_text_atomic
from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.models.model_file import save_model
from ...facemorph_addon.prior import (BUNDLED_PRIORS, TransferOptions, load_prior, make_ict_prior,
                                      transfer_prior, transfer_regions)
from ...facemorph_addon.registration.reference_file import (FACE_REGION, ReferenceLandmarksError,
                                                            read_reference_file,
                                                            read_reference_info, region_mask)
from ...facemorph_addon.words import listed_names
from ..cli.arguments import existing_path, output_file
from ..data import mesh_data, model_cache, reference
from ..data.mesh_files import read_mesh_arrays
from ..ui import polls, preferences
from ..ui.progress import progress
from . import build_model
from .prior_reference import model_folder, transferred_prior_path
from .registration import BLENDER_UP, core_reference

REPORTED_MODES = 5
"""Modes listed by name in the transfer's summary line (those extrapolated most)."""
NAMED_PREFIX = "named:"
"""How the transfer's per-mode shares name a named expression (slider)."""


def transfer_report(transfer):
    """The transfer's figures as a JSON-ready dict."""
    return {"matched_vertices": int(transfer.matched.sum()),
            "vertices": int(len(transfer.matched)),
            "seconds": transfer.seconds,
            "registered": transfer.registration is not None,
            "unmatched_parts": transfer.unmatched_parts,
            "ignored_landmarks": transfer.ignored_landmarks,
            "extrapolated_share": transfer.extrapolated_share}


def save_transfer(path, transfer):
    """Write the transferred model to ``path`` and its report (:func:`transfer_report`, every
    mode's extrapolated share) beside it as ``<path>.transfer.json``; returns the report's path."""
    save_model(path, transfer.model, compress=True)
    report_path = Path(path).with_suffix(".transfer.json")
    write_text_atomic(report_path, json.dumps(transfer_report(transfer), indent=1) + "\n")
    return report_path


def _blendshape_twin(name, shares):
    """Whether ``name`` is a named expression whose blendshape ``shares`` lists as well."""
    return name.startswith(NAMED_PREFIX) and name[len(NAMED_PREFIX):] in shares


def transfer_summary(transfer):
    """One line: matched share, the most extrapolated modes (a named expression that is one of
    the blendshapes counted once), loose parts left out."""
    shares = transfer.extrapolated_share
    worst = sorted(((name, share) for name, share in shares.items() if not _blendshape_twin(name, shares)),
                   key=lambda item: -item[1])[:REPORTED_MODES]
    line = (f"{100 * transfer.matched.mean():.0f}% of the vertices on the prior's surface, "
            f"the rest extended smoothly; most extrapolated modes: "
            + ", ".join(f"{name} {100 * share:.0f}%" for name, share in worst))
    if transfer.unmatched_parts:
        line += (f"; {len(transfer.unmatched_parts)} loose parts not matched (vertex counts "
                 f"{transfer.unmatched_parts}) keep no displacement")
    if transfer.ignored_landmarks:
        line += f"; landmarks the prior lacks: {transfer.ignored_landmarks}"
    return line


def reference_regions(path, n_vertices):
    """The regions (name -> (n,) mask) of a reference JSON file."""
    return {name: region_mask(indices, n_vertices, f"reference file '{path}': region '{name}'")
            for name, indices in read_reference_info(path).regions.items()}


def landmark_mapping(pairs, what="--landmark-map"):
    """``{"ours": "prior's"}`` from ``OURS=PRIOR`` strings; ``what`` names them in messages."""
    mapping = {}
    for pair in pairs or ():
        ours, _, theirs = (part.strip() for part in pair.partition("="))
        if not ours or not theirs:
            raise ValueError(f"{what} expects NAME=PRIOR_NAME, got {pair!r}")
        mapping[ours] = theirs
    return mapping


def landmark_pair(text):
    """An argparse type: one ``NAME=PRIOR_NAME`` of ``--landmark-map`` (:func:`landmark_mapping`)."""
    try:
        landmark_mapping([text])
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("--landmark-map ")) from None
    return text


def with_map_hint(error, how):
    """``error``'s message and how to map the reference's own landmark names (``how``)."""
    return f"{error}; or map the reference's own landmark names onto the prior's with {how}"


def run_make_prior(args):
    model, explained = make_ict_prior(args.ict, args.output)
    progress(f"wrote {args.output}: {model.n_vertices} vertices, {model.identity.n_components} "
             f"identity modes ({100 * explained:.2f}% of ICT's identity variance on the face), "
             f"{model.expression.n_components} blendshapes, {len(model.landmarks)} landmarks, "
             f"regions {listed_names(sorted(model.region_masks))}; {Path(args.output).stat().st_size / 1e6:.1f} MB")
    return 0


def run_transfer(args):
    mapping = landmark_mapping(args.landmark_map)
    prior = load_prior(args.prior)
    try:
        reference_file = read_reference_file(args.reference, read_mesh_arrays, up=BLENDER_UP,
                                             landmark_map=mapping)
    except ReferenceLandmarksError as error:
        raise ReferenceLandmarksError(with_map_hint(error, "--landmark-map NAME=PRIOR_NAME")) from None
    reference, units = reference_file.reference, reference_file.units
    regions = reference_regions(args.reference, len(reference.vertices))
    options = TransferOptions(landmark_map=mapping)
    transfer = transfer_prior(prior, reference, units=units, regions=regions, options=options)
    report_path = save_transfer(args.output, transfer)
    progress(f"wrote {args.output} and {report_path.name} in {transfer.seconds:.1f} s: "
             f"{transfer_summary(transfer)}")
    return 0


def add_command(subparsers):
    maker = subparsers.add_parser(
        "make-prior", help="build the generic face prior from ICT-FaceKit",
        description="Build the bundled face prior from ICT-FaceKit: its face region, the identity "
                    "modes for 98% of its identity variance there, its 57 blendshapes, 68 "
                    "landmarks and the face, eyes, lips and mouth interior regions.")
    maker.add_argument("--ict", type=existing_path("ICT-FaceKit folder"), required=True, metavar="DIR",
                       help="ICT-FaceKit folder (with ict_facekit_light_float32.npz)")
    maker.add_argument("-o", "--output", type=output_file, required=True, metavar="MODEL",
                       help="model file (.npz) to write")
    maker.set_defaults(run=run_make_prior)
    transfer = subparsers.add_parser(
        "transfer-model", help="transfer a face prior onto a reference mesh of any topology",
        description="Register the prior's mean face onto the reference's mesh and carry its identity "
                    "modes and expressions over; the rest of the mesh gets smooth displacements that "
                    "fade to zero. Writes the model and a report <OUTPUT>.transfer.json.")
    transfer.add_argument("--prior", default="ict", type=existing_path("prior", tuple(BUNDLED_PRIORS)),
                          metavar="PRIOR",
                          help=f"a bundled prior ({', '.join(BUNDLED_PRIORS)}) or a model file (.npz) "
                               "(default %(default)s)")
    transfer.add_argument("--reference", type=existing_path("reference file"), required=True, metavar="REFERENCE",
                          help="reference JSON (mesh, landmarks, regions)")
    transfer.add_argument("--landmark-map", action="append", metavar="NAME=PRIOR_NAME", type=landmark_pair,
                          help="use the reference landmark NAME as the prior's PRIOR_NAME (repeatable; "
                               "default: the names as they are)")
    transfer.add_argument("-o", "--output", type=output_file, metavar="MODEL",
                          help="model file to write (default <reference>.prior.npz beside the "
                               "reference, which register and detect-landmarks then use by default)")
    transfer.set_defaults(run=run_transfer, check=partial(check_transfer, transfer))


def check_transfer(parser, args):
    """Before any work: the default output (beside the reference) checked as ``-o`` is."""
    if args.output is None:
        try:
            args.output = output_file(transferred_prior_path(args.reference))
        except argparse.ArgumentTypeError as error:
            parser.error(f"the default output (no -o): {error}")


def vertex_group_regions(obj):
    """The regions (name -> (n,) mask) an object's vertex groups define."""
    return {group.name: mesh_data.vertex_group_mask(obj, group.name) for group in obj.vertex_groups}


def add_region_groups(obj, landmarks, regions, units):
    """Make the ``regions`` (name -> (n,) mask) ``obj`` has no vertex group for into groups;
    return their names."""
    added = {name: np.flatnonzero(mask) for name, mask in regions.items()
             if obj.vertex_groups.get(name) is None}
    reference.mark_reference(obj, landmarks, added, units)
    return sorted(added)


def lacks_face_region(obj):
    """Whether a reference object registers its whole mesh (no ``face`` vertex group)."""
    return obj.vertex_groups.get(FACE_REGION) is None


def safe_file_name(name):
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "reference"


class PriorOntoReference:
    """What the prior operators share: the prior to use, on the scene's reference."""

    bl_options = {"REGISTER", "UNDO"}

    prior: bpy.props.StringProperty(
        name="Prior", default="ict",
        description="A bundled prior (ict) or a model file (.npz); unset: the preferences' Default Prior")

    @classmethod
    def poll(cls, context):
        return polls.scene_reference(cls, context) is not None

    def chosen_prior(self, context):
        """The prior model: the operator's ``prior`` when set, else the preferences' Default Prior."""
        return load_prior(self.prior if self.properties.is_property_set("prior")
                          else preferences.default_prior(context))

    @staticmethod
    def reference_and_map(context):
        """The scene's reference as a core reference and the scene's Landmark Map (own name ->
        the prior's), both checked.

        Raises
        ------
        ValueError
            A malformed map, or (:class:`ReferenceLandmarksError`) a reference lacking required
        landmarks even under the map.
        """
        text = context.scene.facemorph.prior_landmark_map
        mapping = landmark_mapping([pair for pair in text.split(",") if pair.strip()], "Landmark Map")
        try:
            return core_reference(context.scene.facemorph.reference, mapping), mapping
        except ReferenceLandmarksError as error:
            raise ReferenceLandmarksError(with_map_hint(error, "Landmark Map (NAME=PRIOR_NAME, ...)")) from None


class FACEMORPH_OT_transfer_prior(PriorOntoReference, bpy.types.Operator):
    """Transfer the bundled face prior onto the reference: identity modes and expression sliders in its topology"""

    bl_idname = "facemorph.transfer_prior"
    bl_label = "Transfer Prior"

    def execute(self, context):
        settings = context.scene.facemorph
        obj = settings.reference
        try:
            core, mapping = self.reference_and_map(context)
            transfer = transfer_prior(self.chosen_prior(context), core, units=settings.units,
                                      regions=vertex_group_regions(obj),
                                      options=TransferOptions(landmark_map=mapping))
            path = model_folder() / f"{safe_file_name(obj.name)}_prior.npz"
            report_path = save_transfer(path, transfer)
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        settings.model_path = str(path)
        reference.set_reference_prior(obj, model_cache.stored_path(path))
        added = add_region_groups(obj, core.landmarks, transfer.model.region_masks, settings.units)
        build_model.show_model_head(transfer.model, path)
        self.report({"INFO"}, f"prior transferred onto '{obj.name}' in {transfer.seconds:.1f} s "
                              f"(model {path}, every mode's extrapolation in {report_path.name}): "
                              f"{transfer_summary(transfer)}"
                    + (f"; the prior's regions {added} became vertex groups" if added else ""))
        return {"FINISHED"}


class FACEMORPH_OT_regions_from_prior(PriorOntoReference, bpy.types.Operator):
    """Give the reference the bundled prior's face, eyes, lips and mouth-interior regions it lacks, as vertex groups (the prior's face is registered onto it)"""

    bl_idname = "facemorph.regions_from_prior"
    bl_label = "Regions from Prior"

    def execute(self, context):
        settings = context.scene.facemorph
        obj = settings.reference
        try:
            core, mapping = self.reference_and_map(context)
            taken = transfer_regions(self.chosen_prior(context), core, units=settings.units,
                                     regions=vertex_group_regions(obj),
                                     options=TransferOptions(landmark_map=mapping))
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        added = add_region_groups(obj, core.landmarks, taken.regions, settings.units)
        counts = ", ".join(f"{name} {int(taken.regions[name].sum())}" for name in added)
        self.report({"INFO"}, f"'{obj.name}' took the prior's regions in {taken.seconds:.1f} s "
                              f"({counts or 'none it lacked'} vertices); "
                              f"{100 * taken.matched.mean():.0f}% of its vertices lie on the prior's face")
        return {"FINISHED"}


CLASSES = (FACEMORPH_OT_transfer_prior, FACEMORPH_OT_regions_from_prior)
