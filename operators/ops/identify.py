"""Identify (operator, panel and command): face recognition across expressions (thesis 5.1).

A gallery holds one mesh per person (their neutral face); each probe is ranked against
it by the distance between features: the identity coefficients of the combined identity
+ expression model (expression coefficients discarded) when the model has an expression
part, else of the identity-only model, else the shape vectors themselves. Distances and
ranks come from :mod:`facemorph_addon.recognition.identification`.

Command: ``identify --model M --gallery DIR --probes DIR [-o OUT.csv] [--norm angle|l2]``.
"""

import csv
import io
import json
from dataclasses import asdict, dataclass

import bpy
import numpy as np

from ...facemorph_addon.files.atomic import write_text_atomic
from ...facemorph_addon.files.meshes import mesh_paths
from ...facemorph_addon.files.reads import error_text
from ...facemorph_addon.models.example_sets import label_from_name
from ...facemorph_addon.models.model_file import check_topology
from ...facemorph_addon.recognition.identification import (NORMS, identification_from_distances, model_features,
                                                           pairwise_distances)
from ...facemorph_addon.words import listed_names
from ..cli.arguments import existing_path, output_file
from ..data import mesh_data, model_cache
from ..data.mesh_files import read_mesh_arrays
from ..data.object_labels import object_label
from ..ui.panels import FacemorphPanel
from ..ui.progress import progress

NORM_ITEMS = [
    ("angle", "Angle", "Angle between the feature vectors, radians"),
    ("l2", "L2", "Euclidean distance between the feature vectors"),
]
PANEL_MATCHES = 5
"""Gallery persons the panel lists per probe."""
RESULT_PROPERTY = "facemorph_identification"
"""Scene property holding the last ranking as JSON, for the panel."""
CSV_COLUMNS = ("probe", "person", "match", "distance", "rank")


@dataclass
class ProbeRanking:
    """The gallery persons ranked for one probe.

    Attributes
    ----------
    probe : str
        Object or file name of the probe.
    person : str or None
        The probe's true person when its label names a gallery person.
    matches : list of (str, float)
        Gallery persons and their distances, nearest first.
    rank : int or None
        1-based rank of the true person (ties count against the probe), None if unknown.
    """

    probe: str
    person: object
    matches: list
    rank: object


@dataclass
class Ranking:
    """Probes identified against a gallery: features, norm, distance unit, rank-1 rate."""

    features: str
    norm: str
    unit: str
    probes: list
    rank1: object = None

    def lines(self):
        """One line per probe: its nearest gallery person and distance."""
        return [f"'{p.probe}' -> {p.matches[0][0]} ({p.matches[0][1]:.4g} {self.unit})" for p in self.probes]

    def rate_text(self):
        """The rank-1 rate of the labelled probes as text, or '' when none is labelled."""
        labelled = [p for p in self.probes if p.rank is not None]
        if not labelled:
            return ""
        hits = sum(p.rank == 1 for p in labelled)
        return f"rank-1 rate {hits}/{len(labelled)} = {100.0 * self.rank1:.1f} %"


def feature_models(model):
    """``(kind, identity, expression)``: the features the model gives and the models that make them."""
    if model.identity.n_components == 0:
        return "shape", None, None
    if model.expression is None:
        return "identity", model.identity, None
    return "identity+expression", model.identity, model.expression


def distance_unit(kind, norm, model):
    """Unit of the distances: radians, the model's length unit or standard deviations."""
    if norm == "angle":
        return "rad"
    return model.units if kind == "shape" else "sd"


def checked_shapes(model, meshes):
    """Vertices (m, n, 3) of ``(name, vertices, faces)`` meshes, each in the model's topology."""
    shapes = []
    for name, vertices, faces in meshes:
        check_topology(model, len(vertices), faces, name=name)
        shapes.append(vertices)
    return np.stack(shapes)


def check_unique(persons, names):
    """Raise ValueError naming the meshes when a person appears twice in the gallery."""
    first = {}
    for person, name in zip(persons, names):
        if person in first:
            raise ValueError(f"gallery: person '{person}' has two meshes, {first[person]} and {name} "
                             f"(one neutral mesh per person)")
        first[person] = name


def rank_probes(model, gallery, gallery_persons, probes, probe_names, probe_persons, norm):
    """Rank the gallery persons for every probe.

    Parameters
    ----------
    model : FaceModel
    gallery : ndarray, shape (g, n, 3)
        One face per person, persons ``gallery_persons`` (unique).
    probes : ndarray, shape (b, n, 3)
    probe_names : list of str
    probe_persons : list of str
        The label of each probe; a probe is labelled when it names a gallery person.
    norm : {"l2", "angle"}

    Returns
    -------
    Ranking
    """
    kind, identity, expression = feature_models(model)
    distances = pairwise_distances(model_features(probes, identity, expression),
                                   model_features(gallery, identity, expression), norm)
    labelled = [i for i, person in enumerate(probe_persons) if person in gallery_persons]
    ranks, rank1 = {}, None
    if labelled:
        identification = identification_from_distances(distances[labelled], [probe_persons[i] for i in labelled],
                                                       gallery_persons)
        ranks, rank1 = dict(zip(labelled, identification.ranks.tolist())), identification.rank1
    order = np.argsort(distances, axis=1, kind="stable")
    rankings = [ProbeRanking(name, probe_persons[i] if i in ranks else None,
                             [(gallery_persons[j], float(distances[i, j])) for j in order[i]], ranks.get(i))
                for i, name in enumerate(probe_names)]
    return Ranking(kind, norm, distance_unit(kind, norm, model), rankings, rank1)


def object_meshes(objects):
    """``(name, vertices, faces)`` of Blender mesh objects, read one at a time."""
    for obj in objects:
        yield f"'{obj.name}'", mesh_data.mesh_vertices(obj.data), mesh_data.mesh_faces(obj.data)


def gallery_objects(context):
    """The mesh objects of the scene's gallery collection (none when it is unset)."""
    gallery = context.scene.facemorph.identify_gallery
    return [] if gallery is None else [obj for obj in gallery.all_objects if obj.type == "MESH"]


def probe_objects(context, gallery):
    """The selected meshes that are not in the gallery (a list of objects)."""
    members = set(gallery)
    return [obj for obj in context.selected_objects if obj.type == "MESH" and obj not in members]


def identify_objects(model, gallery, probes, norm):
    """:class:`Ranking` of probe objects against gallery objects."""
    persons = [object_label(obj)[0] for obj in gallery]
    check_unique(persons, [f"'{obj.name}'" for obj in gallery])
    return rank_probes(model, checked_shapes(model, object_meshes(gallery)), persons,
                       checked_shapes(model, object_meshes(probes)), [obj.name for obj in probes],
                       [object_label(obj)[0] for obj in probes], norm)


class FACEMORPH_OT_identify(bpy.types.Operator):
    """Rank the gallery's persons for each selected mesh outside it, by their identity coefficients' distance"""

    bl_idname = "facemorph.identify"
    bl_label = "Identify"
    bl_options = {"REGISTER", "UNDO"}

    norm: bpy.props.EnumProperty(name="Norm", items=NORM_ITEMS, default="angle",
                                 description="Distance between feature vectors")

    @classmethod
    def poll(cls, context):
        settings = context.scene.facemorph
        if not settings.model_path:
            cls.poll_message_set("Choose the face model file (Model)")
            return False
        gallery = gallery_objects(context)
        if not gallery:
            cls.poll_message_set("Choose a gallery collection with one neutral mesh per person (Gallery)")
            return False
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode first")
            return False
        if not probe_objects(context, gallery):
            cls.poll_message_set("Select the probe meshes to identify (meshes not in the gallery)")
            return False
        return True

    def execute(self, context):
        gallery = gallery_objects(context)
        try:
            ranking = identify_objects(model_cache.scene_model(context), gallery,
                                       probe_objects(context, gallery), self.norm)
        except (ValueError, OSError) as error:
            self.report({"ERROR"}, error_text(error))
            return {"CANCELLED"}
        setattr(context.scene, RESULT_PROPERTY, json.dumps(asdict(ranking)))
        self.report({"INFO"}, "; ".join(filter(None, [*ranking.lines(), ranking.rate_text()])))
        return {"FINISHED"}


def draw_ranking(layout, result):
    """Draw a stored ranking (the dict of a :class:`Ranking`) into ``layout``."""
    unit = result["unit"]
    layout.label(text=f"Features: {result['features']}, norm {result['norm']}")
    for probe in result["probes"]:
        box = layout.box()
        known = f" (person {probe['person']}, rank {probe['rank']})" if probe["rank"] is not None else ""
        box.label(text=f"{probe['probe']}{known}", icon="USER")
        column = box.column(align=True)
        for person, distance in probe["matches"][:PANEL_MATCHES]:
            row = column.row()
            row.label(text=person)
            row.label(text=f"{distance:.4g} {unit}")
    if result["rank1"] is not None:
        layout.label(text=f"Rank-1 rate: {100.0 * result['rank1']:.1f} %")


class FACEMORPH_PT_identify(FacemorphPanel, bpy.types.Panel):
    bl_label = "Identify"
    bl_parent_id = "FACEMORPH_PT_main"

    def draw(self, context):
        layout = self.layout
        layout.prop(context.scene.facemorph, "identify_gallery")
        layout.operator("facemorph.identify")
        stored = getattr(context.scene, RESULT_PROPERTY)
        if stored:
            draw_ranking(layout, json.loads(stored))


CLASSES = (FACEMORPH_OT_identify, FACEMORPH_PT_identify)


def register_properties():
    setattr(bpy.types.Scene, RESULT_PROPERTY, bpy.props.StringProperty(
        name="Identification", description="The last ranking of Identify, as JSON"))


def unregister_properties():
    delattr(bpy.types.Scene, RESULT_PROPERTY)


def file_meshes(paths):
    """``(name, vertices, faces)`` of mesh files, read one at a time."""
    for path in paths:
        vertices, faces, _, _ = read_mesh_arrays(path)
        yield f"'{path}'", vertices, faces


def read_folder(model, inputs, what):
    """Paths, person labels and checked vertices (m, n, 3) of the mesh files of ``inputs``."""
    paths = mesh_paths(inputs, registered=True)
    if not paths:
        raise ValueError(f"no .ply or .obj meshes in the {what} {listed_names(repr(str(item)) for item in inputs)}")
    progress(f"reading {len(paths)} {what} meshes")
    return paths, [label_from_name(path.stem)[0] for path in paths], checked_shapes(model, file_meshes(paths))


def ranking_rows(ranking):
    """CSV / table rows: probe, true person, rank-1 match, its distance, rank of the true person."""
    return [(p.probe, p.person or "", p.matches[0][0], f"{p.matches[0][1]:.6g}",
             "" if p.rank is None else str(p.rank)) for p in ranking.probes]


def ranking_table(ranking):
    """The ranking as a text table, with the rank-1 rate when labels are known."""
    rows = [f"{'probe':<32} {'person':<16} {'match':<16} {f'distance ({ranking.unit})':>16} {'rank':>5}"]
    rows += [f"{probe:<32} {person or '-':<16} {match:<16} {distance:>16} {rank or '-':>5}"
             for probe, person, match, distance, rank in ranking_rows(ranking)]
    rate = ranking.rate_text()
    rows.append(f"{len(ranking.probes)} probes, features {ranking.features}, norm {ranking.norm}"
                + (f"; {rate}" if rate else ""))
    return "\n".join(rows)


def write_csv(path, ranking):
    """Write the ranking rows to a CSV file atomically."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    writer.writerows(ranking_rows(ranking))
    write_text_atomic(path, text.getvalue())


def run(args):
    model = model_cache.load_cached(args.model)
    gallery_paths, gallery_persons, gallery = read_folder(model, args.gallery, "gallery")
    check_unique(gallery_persons, [f"'{path}'" for path in gallery_paths])
    probe_paths, probe_persons, probes = read_folder(model, args.probes, "probe")
    ranking = rank_probes(model, gallery, gallery_persons, probes, [path.stem for path in probe_paths],
                          probe_persons, args.norm)
    print(ranking_table(ranking), flush=True)
    if args.output:
        write_csv(args.output, ranking)
        progress(f"wrote {args.output}")
    return 0


def add_command(subparsers):
    parser = subparsers.add_parser(
        "identify", help="identify faces across expressions against a gallery (thesis 5.1)",
        description="Rank the gallery persons (one neutral mesh per person, named <person>[_...]) for "
                    "each probe mesh by the distance of their identity coefficients under the model; "
                    "meshes must be in the model's topology.")
    parser.add_argument("--model", type=existing_path("model file"), required=True, metavar="MODEL",
                        help="face model (.npz)")
    parser.add_argument("--gallery", type=existing_path("gallery mesh"), nargs="+", required=True,
                        metavar="MESH", help="folder(s) or files of gallery meshes (.ply / .obj; "
                                             "register's *_registered outputs included)")
    parser.add_argument("--probes", type=existing_path("probe mesh"), nargs="+", required=True,
                        metavar="MESH", help="folder(s) or files of probe meshes (.ply / .obj)")
    parser.add_argument("-o", "--output", type=output_file, metavar="CSV",
                        help="CSV file of the ranking (default: printed only)")
    parser.add_argument("--norm", choices=NORMS, default="angle", help="distance (default %(default)s)")
    parser.set_defaults(run=run)
