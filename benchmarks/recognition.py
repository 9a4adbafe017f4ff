"""Face recognition across expressions on virtual scans of ICT-FaceKit heads (thesis 5.1).

Reproduces tables 5.1 and 5.2 and figures 5.1 / 5.2 (identification rate
against ``k_id``) with data sets shaped like the thesis's, generated from
ICT-FaceKit (identity modes, ARKit blendshapes, millimetres):

- D1-like: ``--training`` (200) persons, neutral: the identity model;
- D2-like: 2 persons x 34 expressions (the six basic expressions at two
  intensities and random blendshape mixes): the expression model;
- D3-like: ``--test`` (31) other persons, a neutral (gallery) and six basic
  expressions (probes): joy, surprise (open mouth), anger, sadness, disgust,
  fear composed from blendshapes;
- a larger gallery: D3 plus more persons up to ``--large`` (100) neutrals;
- validation persons: as many as D3, other persons of the same population,
  ground truth only. ``k_id`` of the identity-only and the combined rows
  and of the leave-one-out is the one best on them, never on the test.

Persons are made alike on purpose (coefficients drawn closer to the mean,
families sharing part of their coefficients) and carry smooth per-person
detail outside ICT's identity modes. Each person has an expression style:
an intensity, a left/right asymmetry, random changes of every recipe weight
and a few extra blendshapes of their own per expression.

D3 (and the extra gallery neutrals) are scanned with the virtual range
scanner (:mod:`facemorph_addon.synthetic.scanner`: full head, three views,
noise, holes, crop, outliers, random pose and units) and registered with
:func:`facemorph_addon.registration.pipeline.register`, template the ICT neutral face
region and a model built from the D1 and D2 ground truth (it contains no test
person); registered faces are rigidly aligned to the template on the vertices
expressions hardly move. D1 and D2 come from ground truth unless
``--register-training``. Every experiment also runs on the ground-truth
meshes. Registrations are cached under ``out/benchmarks/cache/``.

Printed: registration error, the table 5.1 / 5.2 rows per condition, the
``k_id`` sweep, the leave-one-out linear vs bilinear comparison (at the
validated ``k_id`` and at the thesis's 150), expression removal errors, and
the thesis's table 5.1 beside ours with a line on each row where they differ;
CMC curves go to ``out/benchmarks/recognition_cmc_*.png``.
Run ``python benchmarks/recognition.py [--quick]`` from the repository root.
The last line is one JSON object (rates as fractions).
"""

import argparse
import hashlib
import json
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from facemorph_addon.geometry.alignment import fit_rigid  # noqa: E402
from facemorph_addon.models.bilinear import select_identity_modes  # noqa: E402
from facemorph_addon.models.expression import fit_expression_model  # noqa: E402
from facemorph_addon.models.ict import (CENTIMETRES_TO_MILLIMETRES, FACE_VERTEX_COUNT,  # noqa: E402
                                 load_ict_facekit)
from facemorph_addon.geometry.mesh import vertex_normals  # noqa: E402
from facemorph_addon.models.model_file import FaceModel  # noqa: E402
from facemorph_addon.models.ppca import fit_ppca, reconstruct  # noqa: E402
from facemorph_addon.recognition.identification import (evaluate, identity_features, leave_one_out,  # noqa: E402
                                         neutralize, sweep_identity_components,
                                         training_spectra)

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "out" / "benchmarks"
CACHE = OUT / "cache"
ICT_PATH = REPO.parent / "shared" / "data" / "ict-facekit"

BASIC_EXPRESSIONS = {
    "joy": {"mouthSmile": 1.0, "cheekSquint": 0.6, "cheekRaiser": 0.5, "eyeSquint": 0.4,
            "mouthUpperUp": 0.2, "jawOpen": 0.1},
    "surprise": {"jawOpen": 0.75, "browInnerUp": 1.0, "browOuterUp": 0.9, "eyeWide": 0.8,
                 "mouthFunnel": 0.2},
    "anger": {"browDown": 1.0, "eyeSquint": 0.5, "noseSneer": 0.5, "mouthPress": 0.6,
              "mouthRollLower": 0.3, "jawForward": 0.2},
    "sadness": {"browInnerUp": 0.9, "browDown": 0.3, "mouthFrown": 1.0, "mouthShrugLower": 0.5,
                "mouthLowerDown": 0.2, "eyeBlink": 0.2},
    "disgust": {"noseSneer": 1.0, "mouthUpperUp": 0.8, "browDown": 0.5, "cheekSquint": 0.5,
                "mouthShrugUpper": 0.5, "mouthFrown": 0.3},
    "fear": {"browInnerUp": 1.0, "browOuterUp": 0.4, "eyeWide": 1.0, "mouthStretch": 0.9,
             "jawOpen": 0.25, "mouthLowerDown": 0.3},
}
"""Blendshape recipes (ARKit names without the _L/_R side) of the six basic expressions."""

EXCLUDED_BLENDSHAPES = ("PupilDilate_L", "PupilDilate_R")
REGISTRATION_PACKAGES = ("geometry", "models", "registration", "synthetic")
"""Core subpackages of the scanner and the registration: the cache key includes their sources."""
INNER_LIPS = range(60, 68)
"""Multi-PIE inner-lip landmarks: often hidden inside the mouth, so not placed on scans."""
STABLE_DISPLACEMENT_MM = 0.5
"""Vertices moved less than this by every blendshape anchor the rigid alignment."""
THESIS_K_LOO = 150
"""The thesis's k_id of its leave-one-out linear / bilinear comparison."""
THESIS_TABLE = (("shape", None, "l2", 0.855),
                ("identity", 199, "l2", 0.903), ("identity", 199, "angle", 0.914),
                ("identity", 175, "l2", 0.941), ("identity", 175, "angle", 0.941),
                ("identity+expression", 199, "l2", 0.978),
                ("identity+expression", 199, "angle", 0.989),
                ("identity+expression", 150, "l2", 0.989),
                ("identity+expression", 150, "angle", 0.995),
                ("linear leave-one-out", 150, "angle", 0.995),
                ("bilinear leave-one-out", 150, "angle", 0.979))
"""Thesis table 5.1 and the leave-one-out rates of section 5.1: (features, k_id, norm, rate)."""
INTERFERENCE_BLOCKS = ((0, 10), (10, 50), (50, 100), (100, 199))
"""Identity components (0-based ranges) whose interference ratio is printed."""


@dataclass(frozen=True)
class Settings:
    """Data-set sizes, population difficulty and experiment options.

    Lengths in millimetres; coefficient scales in ICT standard deviations.
    """

    n_training: int = 200
    n_expression_persons: int = 2
    n_expression_examples: int = 34
    n_test: int = 31
    n_large: int = 100
    identity_scale: float = 0.7
    family_size: int = 3
    family_share: float = 0.6
    detail_mm: float = 0.4
    detail_count: int = 30
    expression_strength: float = 1.3
    intensity_range: tuple = (0.7, 1.3)
    asymmetry: float = 0.3
    jitter: float = 0.3
    style_blendshapes: int = 4
    style_weight: float = 0.35
    k_sweep: tuple = (10, 25, 50, 75, 100, 125, 150, 175, 199)
    k_bilinear: int = None
    bilinear_modes: int = None
    bilinear_iterations: int = 10
    registration_identity: int = 40
    registration_expression: int = 20
    register: bool = True
    register_training: bool = False
    registered_persons: int = None
    registered_labels: tuple = None
    register_extra: bool = False
    jobs: int = 2
    seed: int = 0


QUICK = dict(n_training=40, n_expression_examples=14, n_test=8, n_large=12,
             k_sweep=(5, 10, 20, 39), registration_identity=20,
             registration_expression=10, registered_persons=4,
             registered_labels=("neutral", "surprise"), register_extra=False)


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small version (under a minute)")
    parser.add_argument("--ground-truth-only", action="store_true",
                        help="skip scanning and registration")
    parser.add_argument("--register-training", action="store_true",
                        help="also scan and register D1 and D2 (slow)")
    parser.add_argument("--register-extra", action="store_true",
                        help="also register the extra gallery neutrals of the larger variant")
    parser.add_argument("--registered-persons", type=int, default=None,
                        help="register only this many D3 persons (default all)")
    parser.add_argument("--identity-scale", type=float, default=Settings.identity_scale)
    parser.add_argument("--family-share", type=float, default=Settings.family_share)
    parser.add_argument("--expression-strength", type=float,
                        default=Settings.expression_strength)
    parser.add_argument("--jobs", type=int, default=Settings.jobs)
    parser.add_argument("--seed", type=int, default=Settings.seed)
    return parser.parse_args(argv)


def settings_from(args):
    """Settings from the command line."""
    values = dict(identity_scale=args.identity_scale, family_share=args.family_share,
                  expression_strength=args.expression_strength, jobs=args.jobs, seed=args.seed,
                  register=not args.ground_truth_only, register_training=args.register_training,
                  register_extra=args.register_extra)
    if args.quick:
        values.update(QUICK)
    if args.registered_persons is not None:
        values["registered_persons"] = args.registered_persons
    return Settings(**values)


# ---------------------------------------------------------------- population


@dataclass(frozen=True)
class Person:
    """A synthetic person: ICT identity weights, smooth detail and an expression style.

    Attributes
    ----------
    name : str
    identity : ndarray, shape (100,)
    detail : ndarray, shape (n_head, 3)
        Offsets of every head vertex, mm.
    intensity, asymmetry : float
    jitter : ndarray, shape (6, 57)
        Multiplicative change of each recipe weight per basic expression.
    extra : ndarray, shape (6, 57)
        Own additional blendshape weights per basic expression.
    """

    name: str
    identity: np.ndarray
    detail: np.ndarray
    intensity: float
    asymmetry: float
    jitter: np.ndarray
    extra: np.ndarray


class Population:
    """Generates persons and their heads from ICT-FaceKit."""

    def __init__(self, ict, settings):
        self.ict, self.settings = ict, settings
        self.neutral_mm = ict.neutral * CENTIMETRES_TO_MILLIMETRES
        self.normals = vertex_normals(self.neutral_mm, ict.faces)
        names = ict.expression_names
        self.recipes = np.stack([_recipe_weights(recipe, names)
                                 for recipe in BASIC_EXPRESSIONS.values()])
        self.left = np.array([name.endswith("_L") for name in names])
        self.right = np.array([name.endswith("_R") for name in names])
        self.usable = np.array([name not in EXCLUDED_BLENDSHAPES for name in names])

    def persons(self, prefix, count, rng):
        """``count`` persons in families of ``settings.family_size``."""
        s = self.settings
        n_modes = len(self.ict.identity_deltas)
        families = rng.standard_normal((-(-count // s.family_size), n_modes))
        shared = families[np.arange(count) // s.family_size]
        own = rng.standard_normal((count, n_modes))
        identities = s.identity_scale * (np.sqrt(s.family_share) * shared
                                         + np.sqrt(1 - s.family_share) * own)
        return [self._person(f"{prefix}{i:03d}", identity, rng)
                for i, identity in enumerate(identities)]

    def _person(self, name, identity, rng):
        s = self.settings
        n_expr, n_shapes = self.recipes.shape
        extra = np.zeros((n_expr, n_shapes))
        candidates = np.flatnonzero(self.usable)
        for row in extra:
            picked = rng.choice(candidates, s.style_blendshapes, replace=False)
            row[picked] = rng.uniform(0, s.style_weight, s.style_blendshapes)
        return Person(name, identity, self._detail(rng), rng.uniform(*s.intensity_range),
                      rng.uniform(-s.asymmetry, s.asymmetry),
                      rng.uniform(1 - s.jitter, 1 + s.jitter, (n_expr, n_shapes)), extra)

    def _detail(self, rng):
        """Sum of Gaussian bumps (widths 5 .. 15 mm) along the normals, offsets (n_head, 3)."""
        s = self.settings
        centres = self.neutral_mm[rng.integers(0, FACE_VERTEX_COUNT, s.detail_count)]
        widths = rng.uniform(5.0, 15.0, s.detail_count)
        heights = rng.normal(0.0, s.detail_mm, s.detail_count)
        squared = np.sum((self.neutral_mm[:, None, :] - centres[None]) ** 2, axis=2)
        height = np.exp(-squared / (2 * widths ** 2)) @ heights
        return height[:, None] * self.normals

    def basic_weights(self, person, index, intensity=1.0):
        """Blendshape weights (57,) of basic expression ``index`` in the person's style."""
        weights = self.recipes[index] * person.jitter[index]
        weights = weights * np.where(self.left, 1 + person.asymmetry,
                                     np.where(self.right, 1 - person.asymmetry, 1.0))
        weights = (self.settings.expression_strength * person.intensity * weights
                   + person.extra[index])
        return np.clip(intensity * weights, 0.0, 1.5)

    def random_weights(self, rng, low=0.3, high=1.0):
        """A random mix of 3 .. 6 blendshapes, weights (57,)."""
        weights = np.zeros(len(self.usable))
        picked = rng.choice(np.flatnonzero(self.usable), rng.integers(3, 7), replace=False)
        weights[picked] = rng.uniform(low, high, len(picked))
        return weights

    def head(self, person, weights=None):
        """Whole head (n_head, 3) in mm."""
        return self.ict.head(person.identity, weights) * CENTIMETRES_TO_MILLIMETRES \
            + person.detail


def _recipe_weights(recipe, names):
    """(57,) weights of a recipe; sided names get both _L and _R."""
    weights = np.zeros(len(names))
    for key, value in recipe.items():
        sides = [key] if key in names else [key + "_L", key + "_R"]
        for name in sides:
            weights[names.index(name)] = value
    return weights


@dataclass(frozen=True)
class Sample:
    """One face to use: its person, label and whole-head ground truth (mm)."""

    person: str
    label: str
    head: np.ndarray


def evaluation_samples(population, persons, neutral_only=False):
    """Neutral plus the six basic expressions of each person (gallery first within a person)."""
    samples = []
    for person in persons:
        samples.append(Sample(person.name, "neutral", population.head(person)))
        if not neutral_only:
            samples += [Sample(person.name, label,
                               population.head(person, population.basic_weights(person, i)))
                        for i, label in enumerate(BASIC_EXPRESSIONS)]
    return samples


def expression_training(population, persons, count, rng):
    """D2: each person's neutral and ``count`` expressions (basic at 1 and 0.5, random mixes)."""
    samples = []
    for person in persons:
        samples.append(Sample(person.name, "neutral", population.head(person)))
        weights = [population.basic_weights(person, i, scale)
                   for scale in (1.0, 0.5) for i in range(len(BASIC_EXPRESSIONS))]
        weights += [population.random_weights(rng) for _ in range(count - len(weights))]
        samples += [Sample(person.name, f"xp{j:02d}", population.head(person, w))
                    for j, w in enumerate(weights[:count])]
    return samples


# -------------------------------------------------------------- registration


class Registrar:
    """Scans heads and registers them (cached), returning face vertices in mm, scan frame."""

    def __init__(self, ict, model, model_key, reference_vertices, jobs):
        from facemorph_addon.registration.pipeline import Reference, RegistrationOptions
        from facemorph_addon.synthetic.scanner import ScannerOptions

        landmarks = face_landmarks(ict)
        self.faces, self.jobs = ict.faces, jobs
        self.landmarks = {name: index for name, index in landmarks.items()
                          if int(name.split("_")[1]) not in INNER_LIPS}
        self.reference = Reference.from_mesh(reference_vertices, ict.face_faces(), landmarks)
        self.model, self.options = model, RegistrationOptions()
        digest = hashlib.sha1(model_key.encode())
        digest.update(repr((self.options, ScannerOptions(), sorted(self.landmarks.items()),
                            self.reference.vertices.sum())).encode())
        core = REPO / "facemorph_addon"
        for source in sorted(path for package in REGISTRATION_PACKAGES
                             for path in (core / package).rglob("*.py")):
            digest.update(source.read_bytes())
        self.fingerprint = digest.hexdigest()

    def key(self, sample):
        """Cache key: the fingerprint and the head rounded to 1 um (robust to float noise)."""
        digest = hashlib.sha1(self.fingerprint.encode())
        digest.update(np.round(sample.head, 3).astype(np.float32).tobytes())
        return digest.hexdigest()[:24]

    def register_all(self, samples):
        """Registered face vertices (count, n_face, 3) or None per sample, and their stats."""
        from facemorph_addon.registration.pipeline import prepare

        CACHE.mkdir(parents=True, exist_ok=True)
        keys = [self.key(sample) for sample in samples]
        todo = [i for i, key in enumerate(keys) if not (CACHE / f"{key}.npz").is_file()]
        if todo:
            _WORKER.update(registrar=self, setup=prepare(self.reference, self.model, self.options))
            jobs = [(keys[i], f"{samples[i].person}/{samples[i].label}", samples[i].head,
                     int(keys[i][:8], 16)) for i in todo]
            started = time.perf_counter()
            with multiprocessing.get_context("fork").Pool(self.jobs) as pool:
                for done, _ in enumerate(pool.imap_unordered(_register_job, jobs), 1):
                    if done % 20 == 0 or done == len(jobs):
                        rate = (time.perf_counter() - started) / done
                        print(f"  registered {done}/{len(jobs)} ({rate:.1f} s per scan)",
                              file=sys.stderr, flush=True)
        return [_load(CACHE / f"{key}.npz") for key in keys]


_WORKER = {}


def _register_job(job):
    """Scan and register one head; writes the result to the cache."""
    from facemorph_addon.registration.pipeline import RegistrationError, register
    from facemorph_addon.synthetic.scanner import MILLIMETRES_PER_UNIT, virtual_scan

    key, name, head, seed = job
    registrar, setup = _WORKER["registrar"], _WORKER["setup"]
    scan = virtual_scan(head, registrar.faces, registrar.landmarks, seed=seed)
    try:
        result = register(scan.vertices, scan.faces, scan.landmarks, registrar.reference,
                          registrar.model, options=registrar.options, name=name, setup=setup)
    except RegistrationError as error:
        _save(key, sample=name, failure=str(error))
        return key
    to_mm = MILLIMETRES_PER_UNIT[scan.units]
    vertices = result.vertices * to_mm
    error = np.linalg.norm(vertices - scan.truth[:FACE_VERTEX_COUNT] * to_mm, axis=1)
    _save(key, sample=name, vertices=vertices.astype(np.float32), error=error.astype(np.float32),
          no_data=result.no_data)
    return key


def _save(key, **arrays):
    """Write a cache entry atomically (an interrupted run leaves no partial file)."""
    partial = CACHE / f"{key}.partial.npz"
    np.savez(partial, **arrays)
    os.replace(partial, CACHE / f"{key}.npz")


def _load(path):
    with np.load(path) as data:
        if "failure" in data:
            return None, str(data["failure"])
        return data["vertices"].astype(np.float64), {"error": data["error"],
                                                     "no_data": data["no_data"]}


# ------------------------------------------------------------------ datasets


class Aligner:
    """Rigid alignment of face vertices to the template on expression-stable vertices."""

    def __init__(self, ict, template):
        moved = np.linalg.norm(ict.expression_deltas[:, :FACE_VERTEX_COUNT], axis=2).max(axis=0)
        self.stable = moved * CENTIMETRES_TO_MILLIMETRES < STABLE_DISPLACEMENT_MM
        self.template = template

    def __call__(self, vertices):
        """Face vertices (n_face, 3) moved rigidly onto the template, flattened (3 n_face,)."""
        fit = fit_rigid(vertices[self.stable], self.template[self.stable])
        return fit.transform.apply(vertices).reshape(-1)


@dataclass
class TestSet:
    """Gallery and probes as shape vectors (mm), with the true neutral of every probe."""

    gallery: np.ndarray
    gallery_names: list
    probes: np.ndarray
    probe_names: list
    probe_labels: list
    true_neutrals: np.ndarray


def build_test_set(samples, shapes, truth_of):
    """Split samples (neutral = gallery, others = probes); drops persons whose gallery failed."""
    gallery = {s.person: shape for s, shape in zip(samples, shapes)
               if s.label == "neutral" and shape is not None}
    probes = [(s, shape) for s, shape in zip(samples, shapes)
              if s.label != "neutral" and shape is not None and s.person in gallery]
    names = list(gallery)
    return TestSet(np.stack([gallery[n] for n in names]), names,
                   np.stack([shape for _, shape in probes]) if probes else np.zeros((0, 0)),
                   [s.person for s, _ in probes], [s.label for s, _ in probes],
                   np.stack([truth_of[s.person] for s, _ in probes]) if probes else None)


def registered_subset(samples, settings):
    """The D3 samples to register: ``registered_persons`` first persons, ``registered_labels``."""
    persons = list(dict.fromkeys(s.person for s in samples))[:settings.registered_persons]
    return [s for s in samples if s.person in persons
            and (settings.registered_labels is None or s.label in settings.registered_labels)]


def face(head):
    return head[:FACE_VERTEX_COUNT]


# ---------------------------------------------------------------- experiments


def sweeps_of(spectra, test, ks):
    """Identity-only and combined k_id sweeps ``{combined: rows}`` (fig. 5.2 / 5.1)."""
    ks = sorted(set(ks))
    return {combined: sweep_identity_components(spectra, ks, test.gallery, test.gallery_names,
                                                test.probes, test.probe_names, combined)
            for combined in (False, True)}


def best_k(sweeps):
    """``{combined: k_id}`` with the highest rank-1 (either norm) of each sweep; ties: smaller."""
    chosen = {}
    for combined, sweep in sweeps.items():
        by_k = {}
        for row in sweep:
            by_k.setdefault(row.n_identity, []).append(row.rank1)
        chosen[combined] = max(by_k, key=lambda k: (max(by_k[k]), -k))
    return chosen


def table_rows(spectra, test, ks, chosen):
    """Rows of table 5.1 / 5.2 (shape vectors, the largest and the chosen k_id) and the sweeps.

    ``chosen`` is ``{combined: k_id}``, picked on the validation persons.
    """
    shape_rows = evaluate(test.gallery, test.gallery_names, test.probes, test.probe_names)
    sweeps = sweeps_of(spectra, test, list(ks) + list(chosen.values()))
    rows = list(shape_rows)
    for combined, sweep in sweeps.items():
        rows += [row for k in dict.fromkeys([max(ks), chosen[combined]])
                 for row in sweep if row.n_identity == k]
    return rows, sweeps


def print_table(title, rows):
    print(f"\n{title}")
    print(f"  {'vectors':<20} {'k_id':>5} {'k_xp':>5} {'sigma mm':>9} {'norm':>6} "
          f"{'rank-1':>7} {'<own>':>9} {'<other>':>9}")
    for row in rows:
        k_id = "-" if row.n_identity is None else row.n_identity
        k_xp = "-" if row.n_expression is None else row.n_expression
        sigma = "-" if row.sigma is None else f"{row.sigma:.3g}"
        print(f"  {row.features:<20} {k_id:>5} {k_xp:>5} {sigma:>9} {row.norm:>6} "
              f"{row.rank1:>7.1%} {row.mean_same:>9.4g} {row.mean_other:>9.4g}")


def print_sweep(title, sweeps):
    print(f"\n{title}: rank-1 against k_id (fig. 5.2 identity-only, fig. 5.1 combined)")
    print(f"  {'k_id':>5} {'sigma mm':>9} {'k_xp':>5} {'ID L2':>7} {'ID ang':>7} "
          f"{'IDXP L2':>8} {'IDXP ang':>9}")
    only, combined = sweeps[False], sweeps[True]
    for i in range(0, len(only), 2):
        print(f"  {only[i].n_identity:>5} {only[i].sigma:>9.3g} {combined[i].n_expression:>5} "
              f"{only[i].rank1:>7.1%} {only[i + 1].rank1:>7.1%} {combined[i].rank1:>8.1%} "
              f"{combined[i + 1].rank1:>9.1%}")


def interference_ratios(spectra, test):
    """Expression energy over identity variance per block of identity components.

    For each component ``i`` of the full identity model: the mean square of
    the probes' expression displacement (probe minus its person's gallery
    face) along the component's direction, over the component's variance.
    Above 1, that identity coefficient carries more expression than identity.

    Returns
    -------
    dict
        ``(first, last)`` 1-based component range to the block's mean ratio.
    """
    identity, _ = spectra.models(spectra.max_identity_components, with_expression=False)
    own = np.stack([test.gallery[test.gallery_names.index(n)] for n in test.probe_names])
    variances = np.sum(identity.components ** 2, axis=0)
    along = (test.probes - own) @ (identity.components / np.sqrt(variances))
    ratios = np.mean(along ** 2, axis=0) / variances
    return {(low + 1, min(high, len(ratios))): float(ratios[low:high].mean())
            for low, high in INTERFERENCE_BLOCKS if low < len(ratios)}


def thesis_row_rate(features, k, norm, shape_row, sweeps, loo):
    """Our rate for a thesis row, or None when this run has no such k_id."""
    if features == "shape":
        return shape_row.rank1
    if features.endswith("leave-one-out"):
        result = loo.get((features.split()[0], k))
        return None if result is None else result.rank1
    return next((row.rank1 for row in sweeps[features == "identity+expression"]
                 if row.n_identity == k and row.norm == norm), None)


def thesis_difference(features, ours, thesis, settings, ratios, n_persons):
    """One line on why our rate differs from the thesis's, or '' within 2 points."""
    if ours is None:
        return "k_id beyond this run's identity model"
    if abs(ours - thesis) < 0.02:
        return ""
    if features == "shape":
        return (f"our population is calibrated to this rate on ground truth (identity scale "
                f"{settings.identity_scale}, family share {settings.family_share}, expression "
                f"strength {settings.expression_strength}); registration moves it")
    if features == "identity":
        blocks = " / ".join(f"{ratio:.3g}" for ratio in ratios.values())
        ranges = " / ".join(f"{a}-{b}" for a, b in ratios)
        return (f"ID coefficients weigh every identity component alike; ours vary only in ICT's "
                f"100 modes and {settings.detail_mm} mm of detail, so the probes' expression "
                f"displacement is {blocks} times the identity variance in components {ranges}; "
                f"the thesis's rate is flat from k_id 50 to 199: its identities vary in all")
    if features == "bilinear leave-one-out" and ours < thesis:
        return (f"the tensor has one expression direction per D3 expression and learns "
                f"identity dependence from {n_persons - 1} persons; each person's own "
                f"variation of the expressions (intensity, asymmetry, extra blendshapes) is "
                f"left to the identity coefficients")
    return ("our probes are mixes of the ICT blendshapes that D2's expressions are mixes of, "
            "so the expression model spans them almost exactly; the thesis's are real faces")


def print_thesis_comparison(label, settings, spectra, test, shape_row, sweeps, loo):
    """Thesis table 5.1 and its leave-one-out rates beside ours, a reason where they differ."""
    ratios = interference_ratios(spectra, test)
    print(f"\n[{label}] thesis table 5.1 beside ours (same k_id and norm; our k_xp is coupled "
          f"to sigma as in the thesis)")
    print(f"  {'vectors':<24} {'k_id':>5} {'norm':>6} {'thesis':>7} {'ours':>7}  why they differ")
    for features, k, norm, thesis in THESIS_TABLE:
        ours = thesis_row_rate(features, k, norm, shape_row, sweeps, loo)
        reason = thesis_difference(features, ours, thesis, settings, ratios,
                                   len(test.gallery_names))
        shown = "-" if ours is None else f"{ours:.1%}"
        print(f"  {features:<24} {'-' if k is None else k:>5} {norm:>6} {thesis:>7.1%} "
              f"{shown:>7}  {reason}")


def removal_errors(spectra, k_id, test):
    """Mean vertex distance (mm) to the true neutral: probe, ID-only and combined reconstruction."""
    identity, expression = spectra.models(k_id)
    only, _ = spectra.models(k_id, with_expression=False)
    candidates = {"probe as is": test.probes,
                  "identity-only reconstruction": reconstruct(only,
                                                              identity_features(only, test.probes)),
                  "expression removed (combined)": neutralize(identity, expression, test.probes)}
    return {label: _mean_vertex_distance(shapes, test.true_neutrals)
            for label, shapes in candidates.items()}


def _mean_vertex_distance(shapes, truth):
    difference = (shapes - truth).reshape(len(shapes), -1, 3)
    return float(np.mean(np.linalg.norm(difference, axis=2)))


def grid(test):
    """Neutrals (p, d) and the (p, e, d) expression grid of the persons with every probe label."""
    labels = [label for label in BASIC_EXPRESSIONS if label in test.probe_labels]
    index = {(n, l): i for i, (n, l) in enumerate(zip(test.probe_names, test.probe_labels))}
    names = [n for n in test.gallery_names if all((n, l) in index for l in labels)]
    neutrals = np.stack([test.gallery[test.gallery_names.index(n)] for n in names])
    expressions = np.stack([[test.probes[index[(n, l)]] for l in labels] for n in names])
    return neutrals, expressions, names


# ------------------------------------------------------------------- drawing


COLOURS = ((200, 30, 30), (30, 110, 200), (20, 150, 60), (150, 60, 180), (230, 140, 20))


def save_cmc(path, curves, title):
    """Plot CMC curves ``{label: (g,) array}`` as a PNG (PIL drawing)."""
    from PIL import Image, ImageDraw

    width, height, margin = 640, 420, 50
    image = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(image)
    left, top, right, bottom = margin, 30, width - 20, height - margin
    draw.rectangle([left, top, right, bottom], outline="black")
    size = max(len(curve) for curve in curves.values())
    low = min(float(curve[0]) for curve in curves.values())
    low = np.floor(low * 10) / 10
    for fraction in np.arange(low, 1.0001, 0.1):
        y = bottom - (fraction - low) / max(1 - low, 1e-9) * (bottom - top)
        draw.line([left, y, right, y], fill=(225, 225, 225))
        draw.text((5, y - 6), f"{fraction:.0%}", fill="black")
    draw.text((left, 8), title, fill="black")
    draw.text((right - 120, bottom + 20), f"rank (1 .. {size})", fill="black")
    for (label, curve), colour, row in zip(curves.items(), COLOURS, range(len(curves))):
        ranks = np.arange(1, len(curve) + 1)
        xs = left + (ranks - 1) / max(size - 1, 1) * (right - left)
        ys = bottom - (np.asarray(curve) - low) / max(1 - low, 1e-9) * (bottom - top)
        draw.line(list(zip(xs.tolist(), ys.tolist())), fill=colour, width=2)
        draw.text((left + 200, bottom - 20 - 14 * row), label, fill=colour)
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path)


# ---------------------------------------------------------------------- main


def registered_shapes(registrar, aligner, samples, label):
    """Aligned registered shape vectors (or None) for samples, printing the registration error."""
    if not samples:
        return []
    results = registrar.register_all(samples)
    shapes, errors, data_errors, failures = [], [], [], []
    for sample, (vertices, stats) in zip(samples, results):
        if vertices is None:
            failures.append(f"{sample.person}/{sample.label}: {stats}")
            shapes.append(None)
            continue
        shapes.append(aligner(vertices))
        errors.append(stats["error"].mean())
        data_errors.append(stats["error"][~stats["no_data"]].mean())
    print(f"registration {label}: {len(samples)} scans, {len(failures)} failed; "
          f"vertex error mean {np.mean(errors):.2f} mm (on vertices with data "
          f"{np.mean(data_errors):.2f} mm), worst scan {np.max(errors):.2f} mm")
    for failure in failures:
        print(f"  failed: {failure}")
    return shapes


@dataclass
class Data:
    """Every generated sample (whole heads, mm) and the tools to turn them into shape vectors."""

    population: Population
    d1: list
    d2: list
    d3: list
    extra: list
    validation: list
    aligner: Aligner

    def ground_truth(self, samples):
        """Aligned ground-truth face shape vectors (3 n_face,) of samples."""
        return [self.aligner(face(s.head)) for s in samples]

    def true_neutrals(self):
        """Person name to the aligned ground-truth neutral shape vector."""
        neutrals = [s for s in self.d3 + self.extra if s.label == "neutral"]
        return dict(zip([s.person for s in neutrals], self.ground_truth(neutrals)))


def generate(ict, settings):
    """The D1, D2, D3 and extra-gallery samples of the settings (deterministic in the seed)."""
    population = Population(ict, settings)
    rng = np.random.default_rng(settings.seed)
    d1 = population.persons("train", settings.n_training, rng)
    d2_persons = population.persons("expr", settings.n_expression_persons, rng)
    large = population.persons("test", settings.n_large, rng)
    d2 = expression_training(population, d2_persons, settings.n_expression_examples, rng)
    validation = population.persons("valid", settings.n_test, rng)
    return Data(population, [Sample(p.name, "neutral", population.head(p)) for p in d1], d2,
                evaluation_samples(population, large[:settings.n_test]),
                evaluation_samples(population, large[settings.n_test:], neutral_only=True),
                evaluation_samples(population, validation),
                Aligner(ict, population.neutral_mm[:FACE_VERTEX_COUNT]))


def print_calibration(ict, settings):
    """Shape-vector rank-1 on ground truth of an easy population (independent N(0, 1) persons)."""
    easy = Settings(n_training=2, n_expression_examples=12, n_test=settings.n_test,
                    n_large=settings.n_test, identity_scale=1.0, family_share=0.0, detail_mm=0.0,
                    expression_strength=1.0, intensity_range=(1.0, 1.0), asymmetry=0.0,
                    jitter=0.0, style_blendshapes=0, seed=settings.seed + 1)
    data = generate(ict, easy)
    test = build_test_set(data.d3, data.ground_truth(data.d3), data.true_neutrals())
    (row,) = evaluate(test.gallery, test.gallery_names, test.probes, test.probe_names,
                      norms=("l2",))
    print(f"calibration: shape vectors (L2) on ground truth of {len(test.gallery_names)} "
          f"independent N(0, 1) persons with plain recipe expressions: rank-1 {row.rank1:.1%}; "
          f"the settings above make persons alike and expressions stronger (see the tables)")


def registered_conditions(ict, data, settings, training):
    """Register D3 (and optionally the extra neutrals, D1, D2); adds to ``training``.

    Returns
    -------
    condition : tuple
        (D3 samples, shapes, extra samples, shapes) of the registered data.
    description : str
    """
    model = registration_model(ict, training["ground truth"], data.d2, settings)
    registrar = Registrar(ict, model, model_key(settings),
                          data.population.neutral_mm[:FACE_VERTEX_COUNT], settings.jobs)
    d3 = registered_subset(data.d3, settings)
    extra = data.extra if settings.register_extra else []
    condition = (d3, registered_shapes(registrar, data.aligner, d3, "D3 (gallery + probes)"),
                 extra, registered_shapes(registrar, data.aligner, extra,
                                          "extra gallery neutrals"))
    if settings.register_training:
        training["registered"] = (registered_shapes(registrar, data.aligner, data.d1, "D1"),
                                  registered_shapes(registrar, data.aligner, data.d2, "D2"))
    return condition, (f"ICT neutral face region template, model from D1+D2 ground truth "
                       f"(k_id={settings.registration_identity}, "
                       f"k_xp={settings.registration_expression})")


def validated_choice(settings, spectra, data):
    """``{combined: (k_id, norm)}`` best on the validation persons (ground truth), printed."""
    ks = [k for k in settings.k_sweep if k <= spectra.max_identity_components]
    neutrals = [s for s in data.validation if s.label == "neutral"]
    truth = dict(zip([s.person for s in neutrals], data.ground_truth(neutrals)))
    validation = build_test_set(data.validation, data.ground_truth(data.validation), truth)
    sweeps = sweeps_of(spectra, validation, ks)
    chosen = {}
    for combined, sweep in sweeps.items():
        best = max(sweep, key=lambda row: (row.rank1, -row.n_identity))
        chosen[combined] = (best.n_identity, best.norm)
        print(f"validation ({len(validation.gallery_names)} other persons, ground truth): "
              f"{'combined' if combined else 'identity-only'} model best at k_id="
              f"{best.n_identity} {best.norm} ({best.rank1:.1%}); used for the test")
    return chosen


def main(argv=None):
    args = parse_args(argv)
    settings = settings_from(args)
    started = time.perf_counter()
    ict = load_ict_facekit(ICT_PATH)
    print(f"settings: {settings}")
    print_calibration(ict, settings)
    data = generate(ict, settings)
    training = {"ground truth": (data.ground_truth(data.d1), data.ground_truth(data.d2))}
    conditions = {"ground truth": (data.d3, data.ground_truth(data.d3), data.extra,
                                   data.ground_truth(data.extra))}
    registration = "not run (--ground-truth-only): ground truth used"
    if settings.register:
        conditions["registered"], registration = registered_conditions(ict, data, settings,
                                                                       training)
    print(f"registration: {registration}")
    train_label = "registered" if "registered" in training else "ground truth"
    d1_shapes, d2_shapes = training[train_label]
    neutrals, expressions, persons = _expression_sets(data.d2, d2_shapes)
    spectra = training_spectra(np.stack(d1_shapes), expressions, neutrals, persons)
    print(f"training sets (D1 {len(d1_shapes)} neutrals, D2 {len(expressions)} expressions of "
          f"{len(neutrals)} persons): {train_label}")
    chosen = validated_choice(settings, spectra, data)
    summary = run_experiments(settings, spectra, conditions, data.true_neutrals(), chosen)
    print(f"\ntotal time {time.perf_counter() - started:.0f} s")
    print(json.dumps(summary))


MODEL_FIELDS = ("n_training", "n_expression_persons", "n_expression_examples", "identity_scale",
                "family_size", "family_share", "detail_mm", "detail_count",
                "expression_strength", "intensity_range", "asymmetry", "jitter",
                "style_blendshapes", "style_weight", "registration_identity",
                "registration_expression", "seed")
"""Settings that define D1, D2 and so the registration model (and every generated head)."""


def model_key(settings):
    """The registration model's identity for the cache: the settings that define it."""
    return repr([(name, getattr(settings, name)) for name in MODEL_FIELDS])


def registration_model(ict, training_shapes, d2_samples, settings):
    """FaceModel (mm) from D1 and D2 ground truth for the registration."""
    d1_shapes, d2_shapes = training_shapes
    identity = fit_ppca(np.stack(d1_shapes), settings.registration_identity)
    neutrals, expressions, persons = _expression_sets(d2_samples, d2_shapes)
    expression = fit_expression_model(expressions, neutrals, persons,
                                      n_components=settings.registration_expression)
    return FaceModel(identity=identity, expression=expression, faces=ict.face_faces(),
                     landmarks=face_landmarks(ict), units="mm")


def face_landmarks(ict):
    """Multi-PIE landmark name to vertex index, for the landmarks on the face region."""
    return {f"multipie_{i:02d}": int(v)
            for i, v in enumerate(ict.landmarks_multipie68) if v < FACE_VERTEX_COUNT}


def _expression_sets(samples, shapes):
    """Neutrals (p, d), expressions (q, d), person index (q,) of D2 samples (None dropped)."""
    names = list(dict.fromkeys(s.person for s in samples))
    neutral_of = {s.person: shape for s, shape in zip(samples, shapes)
                  if s.label == "neutral" and shape is not None}
    kept = [(s, shape) for s, shape in zip(samples, shapes)
            if s.label != "neutral" and shape is not None and s.person in neutral_of]
    names = [n for n in names if n in neutral_of]
    return (np.stack([neutral_of[n] for n in names]), np.stack([shape for _, shape in kept]),
            np.array([names.index(s.person) for s, _ in kept]))


def run_experiments(settings, spectra, conditions, truth, chosen):
    """Every table for every condition; returns the JSON summary.

    ``conditions`` maps a label to (D3 samples, their shapes, extra gallery
    samples, their shapes); ``chosen`` is ``{combined: (k_id, norm)}`` from
    the validation persons. The bilinear leave-one-out runs on the main
    condition only (registered when available).
    """
    main_label = "registered" if "registered" in conditions else "ground truth"
    results = {label: run_condition(settings, spectra, label, *data, truth, chosen,
                                    with_bilinear=label == main_label)
               for label, data in conditions.items()}
    main, gt = results[main_label], results["ground truth"]
    return {"condition": main_label, "rank1_shape": main["shape"], "rank1_id": main["id"],
            "rank1_idxp": main["idxp"], "rank1_idxp_gt": gt["idxp"],
            "k_id_identity": chosen[False][0], "k_id_combined": chosen[True][0],
            "rank1_bilinear": main["bilinear"], "rank1_linear_loo": main["linear"],
            "rank1_bilinear_k150": main["bilinear_k150"],
            "rank1_linear_loo_k150": main["linear_k150"],
            "rank1_idxp_large_gt": gt["idxp_large"], "neutralize_mm": main["neutralize_mm"]}


def run_condition(settings, spectra, label, d3_samples, d3_shapes, extra_samples, extra_shapes,
                  truth, chosen, with_bilinear):
    """Tables 5.1 / 5.2, sweep, leave-one-out, removal and CMC plots for one condition."""
    ks = [k for k in settings.k_sweep if k <= spectra.max_identity_components]
    k_chosen = {combined: k for combined, (k, _) in chosen.items()}
    test = build_test_set(d3_samples, d3_shapes, truth)
    thesis_ks = [k for _, k, _, _ in THESIS_TABLE
                 if k is not None and k <= spectra.max_identity_components]
    rows, sweeps = table_rows(spectra, test, ks + thesis_ks, k_chosen)
    print_table(f"[{label}] D3-like: {len(test.gallery_names)} persons in the gallery, "
                f"{len(test.probe_names)} probes (tables 5.1 and 5.2)", rows)
    print_sweep(f"[{label}] D3-like", sweeps)
    large_rank1 = None
    if extra_samples:
        large = build_test_set(d3_samples + extra_samples, d3_shapes + extra_shapes, truth)
        large_rows, large_sweeps = table_rows(spectra, large, [ks[-1]], k_chosen)
        print_table(f"[{label}] larger gallery: {len(large.gallery_names)} persons (D3 plus "
                    f"{len(extra_samples)} neutrals), the {len(large.probe_names)} D3 probes",
                    large_rows)
        large_rank1 = chosen_rate(large_sweeps, chosen, True)
    loo = leave_one_out_rates(settings, spectra, test, k_chosen[True], with_bilinear, label)
    print(f"\n[{label}] expression removal: mean vertex distance to the true neutral, mm")
    removals = {k: removal_errors(spectra, k, test)
                for k in dict.fromkeys([k_chosen[True], max(ks)])}
    for k, removal in removals.items():
        print(f"  k_id={k}: " + ", ".join(f"{name} {value:.2f}" for name, value in removal.items()))
    removal = removals[k_chosen[True]]
    print_thesis_comparison(label, settings, spectra, test, rows[0], sweeps, loo)
    curves = {"shape vectors L2": rows[0].cmc}
    curves.update({f"{row.features} k_id={row.n_identity} {row.norm}": row.cmc
                   for row in (chosen_row(sweeps, chosen, c) for c in (False, True))})
    curves.update({f"{kind} LOO angle": result.cmc()
                   for (kind, k), result in loo.items() if k == k_chosen[True]})
    path = OUT / f"recognition_cmc_{label.replace(' ', '_')}.png"
    save_cmc(path, curves, f"CMC, D3-like, {label}")
    print(f"\nCMC curves: {path.relative_to(REPO)}")

    def loo_rate(kind, k):
        return loo[(kind, k)].rank1 if (kind, k) in loo else None

    return {"shape": rows[0].rank1, "id": chosen_rate(sweeps, chosen, False),
            "idxp": chosen_rate(sweeps, chosen, True),
            "bilinear": loo_rate("bilinear", k_chosen[True]),
            "linear": loo_rate("linear", k_chosen[True]),
            "bilinear_k150": loo_rate("bilinear", THESIS_K_LOO),
            "linear_k150": loo_rate("linear", THESIS_K_LOO), "idxp_large": large_rank1,
            "neutralize_mm": removal["expression removed (combined)"]}


def chosen_row(sweeps, chosen, combined):
    """The sweep row at the validated ``(k_id, norm)`` of the combined or identity-only model."""
    k, norm = chosen[combined]
    return next(row for row in sweeps[combined] if row.n_identity == k and row.norm == norm)


def chosen_rate(sweeps, chosen, combined):
    return chosen_row(sweeps, chosen, combined).rank1


def leave_one_out_rates(settings, spectra, test, k_validated, with_bilinear, label):
    """Leave-one-out ``{(kind, k_id): Identification}`` at the validated and the thesis's k_id."""
    neutrals, expressions, names = grid(test)
    kinds = ("linear", "bilinear") if with_bilinear else ("linear",)
    ks = [k for k in dict.fromkeys([k_validated, THESIS_K_LOO])
          if k <= spectra.max_identity_components]
    loo = {}
    for k in ks:
        identity, _ = spectra.models(k, with_expression=False)
        for kind in kinds:
            loo[(kind, k)] = leave_one_out(identity, neutrals, expressions, names, kind=kind,
                                           n_identity_modes=settings.bilinear_modes,
                                           max_iterations=settings.bilinear_iterations)
        modes = select_identity_modes(identity, neutrals, expressions) if with_bilinear else None
        print(f"\n[{label}] leave-one-out on D3 ({len(names)} persons x {expressions.shape[1]} "
              f"expressions, expression model from the other {len(names) - 1} persons, "
              f"k_id={k}, angle, bilinear ALS <= {settings.bilinear_iterations} sweeps"
              + ("" if modes is None else f", bilinear identity modes by leave-one-person-out "
                 f"prediction within each fold, {modes} on all {len(names)} persons")
              + "): " + ", ".join(f"{kind} {loo[(kind, k)].rank1:.1%}" for kind in kinds))
    return loo


if __name__ == "__main__":
    main()
