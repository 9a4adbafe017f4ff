"""The bundled samples: a generated reference head and virtual scans of sample heads.

``blender -c facemorph make-samples -o samples`` writes them deterministically from
a seed (the same seed gives the same files, but for the Blender version the mesh
exporter names in the header and the last bits of float arrays, which differ between CPUs
and BLAS builds: the ``*.truth.npy`` files are equal within float tolerance, not byte for
byte). Layout of a sample folder::

    reference/head_closed.obj, reference/head_open.obj   reference heads, same topology
    reference/reference.json    units, landmarks (name -> vertex index), regions
    scans/scans.json            every scan: person, expression, units, pose
    scans/NAME.ply              the scan (its own topology, holes, noise, outliers)
    scans/NAME.landmarks.json   name -> xyz on the scan, with placement noise
    scans/NAME.truth.npy        (n_reference, 3) true position of every reference vertex
    scans/NAME.visible.npy      (n_reference,) bool: that position was seen by the scanner

All files use Blender's frame (Z up, the face looking along -Y) with no axis conversion.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...facemorph_addon.files.atomic import atomic_path, write_text_atomic
from ...facemorph_addon.registration.landmarks import read_landmarks, write_landmarks
from ...facemorph_addon.synthetic import ScannerOptions, random_identity, reference_head, synthetic_head, virtual_scan
from ..data.mesh_files import write_mesh_file
from ..ui.progress import progress
from .arguments import output_folder

BUNDLED_SAMPLES = Path(__file__).resolve().parents[2] / "samples"
DEFAULT_SEED = 2006

CORE_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""The synthetic heads are Y up facing +Z; Blender is Z up with the front view along +Y."""

SAMPLE_SCANS = (
    ("anna", "neutral", 1.0), ("anna", "smile", 1.0), ("anna", "surprise", 1.0),
    ("ben", "neutral", 1.0), ("ben", "anger", 1.0),
    ("chen", "neutral", 1.0),
)
"""(person, expression, intensity) of each sample scan."""


@dataclass
class SampleReference:
    """A reference head read from a sample folder (Blender frame, ``units``)."""

    closed_path: Path
    open_path: Path
    units: str
    landmarks: dict
    regions: dict


@dataclass
class SampleScan:
    """One sample scan's files and metadata."""

    name: str
    person: str
    expression: str
    units: str
    mesh_path: Path
    landmarks_path: Path
    truth_path: Path
    visible_path: Path

    def landmarks(self):
        return read_landmarks(self.landmarks_path)

    def truth(self):
        return np.load(self.truth_path)

    def visible(self):
        return np.load(self.visible_path)


def to_blender_frame(vertices):
    """Rotate (n, 3) synthetic-head coordinates into Blender's frame."""
    return np.asarray(vertices) @ CORE_TO_BLENDER.T


def read_reference(folder=BUNDLED_SAMPLES):
    """The reference head described by ``folder/reference/reference.json``."""
    folder = Path(folder) / "reference"
    info = json.loads((folder / "reference.json").read_text(encoding="utf-8"))
    regions = {name: np.array(indices, dtype=np.int64) for name, indices in info["regions"].items()}
    return SampleReference(folder / "head_closed.obj", folder / "head_open.obj", info["units"],
                     dict(info["landmarks"]), regions)


def read_scans(folder=BUNDLED_SAMPLES):
    """Every sample scan listed in ``folder/scans/scans.json``, in order."""
    folder = Path(folder) / "scans"
    listing = json.loads((folder / "scans.json").read_text(encoding="utf-8"))
    return [SampleScan(entry["name"], entry["person"], entry["expression"], entry["units"],
                       folder / f"{entry['name']}.ply", folder / f"{entry['name']}.landmarks.json",
                       folder / f"{entry['name']}.truth.npy", folder / f"{entry['name']}.visible.npy")
            for entry in listing["scans"]]


def write_samples(out_dir, seed=DEFAULT_SEED, report=print):
    """Generate the reference heads and the sample scans into ``out_dir``."""
    out_dir = Path(out_dir)
    write_text_atomic(out_dir / "README.md", samples_readme(seed))
    rng = np.random.default_rng(seed)
    closed = reference_head(mouth="closed")
    write_reference(out_dir / "reference", closed, reference_head(mouth="open"))
    report(f"reference head: {len(closed.vertices)} vertices, {len(closed.faces)} faces")
    settings = ScannerOptions()
    identities = {}
    entries = []
    for index, (person, expression, intensity) in enumerate(SAMPLE_SCANS):
        if person not in identities:
            identities[person] = random_identity(rng)
        weights = None if expression == "neutral" else {expression: intensity}
        head = synthetic_head(identities[person], weights)
        virtual = virtual_scan(head, closed.faces, landmarks=closed.landmarks, settings=settings,
                               seed=seed + index)
        name = f"{person}_{expression}"
        write_scan(out_dir / "scans", name, virtual)
        entries.append(scan_entry(name, person, expression, intensity, identities[person], virtual, settings))
        report(f"scan {name}: {len(virtual.vertices)} vertices in {virtual.units}, "
               f"{int(virtual.visible.sum())} of {len(head)} reference vertices seen")
    write_text_atomic(out_dir / "scans" / "scans.json",
                      json.dumps({"seed": seed, "scans": entries}, indent=1) + "\n")


def scan_entry(name, person, expression, intensity, identity, virtual, settings):
    """The ``scans.json`` record of one scan; the pose maps Blender-frame mm onto the scan."""
    rotation = CORE_TO_BLENDER @ virtual.rotation @ CORE_TO_BLENDER.T
    return {"name": name, "person": person, "expression": expression, "intensity": intensity,
            "identity": [round(float(v), 6) for v in identity], "units": virtual.units,
            "scale": float(virtual.scale), "rotation": np.round(rotation, 9).tolist(),
            "translation": np.round(to_blender_frame(virtual.translation), 9).tolist(),
            "noise_sigma": settings.noise_sigma * virtual.scale}


def samples_readme(seed):
    """The README of a generated sample folder: its layout and how to regenerate it."""
    return (f"# facemorph samples\n\nGenerated by facemorph with seed {seed}; regenerate with\n"
            "`bash dev cli make-samples -o samples`. Do not edit by hand.\n\n"
            f"{__doc__.split(chr(10), 2)[2]}")


def write_reference(folder, closed, opened):
    """Write both reference variants as OBJ and their landmarks and regions as JSON."""
    for head, filename in ((closed, "head_closed.obj"), (opened, "head_open.obj")):
        write_mesh_file(folder / filename, to_blender_frame(head.vertices), head.faces, head.uv, head.uv_faces)
    info = {"mesh": "head_closed.obj", "units": closed.units,
            "landmarks": {name: int(index) for name, index in closed.landmarks.items()},
            "regions": {name: np.flatnonzero(mask).tolist() for name, mask in closed.regions.items()}}
    write_text_atomic(folder / "reference.json", json.dumps(info) + "\n")


def write_scan(folder, name, virtual):
    """Write one virtual scan (rotated into Blender's frame): mesh, landmarks, ground truth."""
    write_mesh_file(folder / f"{name}.ply", to_blender_frame(virtual.vertices), virtual.faces)
    write_landmarks(folder / f"{name}.landmarks.json",
                    {key: to_blender_frame(xyz) for key, xyz in virtual.landmarks.items()})
    write_array(folder / f"{name}.truth.npy", to_blender_frame(virtual.truth).astype(np.float64))
    write_array(folder / f"{name}.visible.npy", virtual.visible.astype(bool))


def write_array(path, array):
    """Save one array as ``.npy`` atomically (deterministic bytes)."""
    with atomic_path(path) as temporary:
        np.save(temporary, array)


def run(args):
    write_samples(args.output, seed=args.seed, report=progress)
    progress(f"samples written to {args.output}")
    return 0


def add_command(subparsers):
    parser = subparsers.add_parser(
        "make-samples", help="generate the reference head and virtual sample scans",
        description="Generate the bundled samples (reference heads, virtual scans, landmarks, "
                    "ground truth) deterministically from a seed.")
    parser.add_argument("-o", "--output", type=output_folder, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help="random seed (default %(default)s)")
    parser.set_defaults(run=run)
