"""Registration benchmark: virtual scans of ICT-FaceKit heads with exact ground truth, real scans.

Run ``.venv/bin/python benchmarks/registration.py [--quick] [--peer-scans N]``.

Synthetic part: ICT-FaceKit heads of random identities (all 100 identity
modes) with neutral and the six basic expressions composed from ICT
blendshapes are scanned by the virtual range scanner
(:mod:`facemorph_addon.synthetic.scanner`: three views, occlusion holes,
noise, outlier blobs, cropping, random pose and units). It sees the surfaces
a range scanner measures (skin, mouth interior, eyeballs:
``IctFaceKit.scanned_faces``), not ICT's render helpers (the transparent
shells over the eyes and the eyelash cards). The template is the
ICT neutral face region (vertices 0..9408, cm). The prior model is the
first 20 ICT identity modes with an expression model bootstrapped (thesis
4.2, :func:`bootstrap_prior`) from the registered scans of
:data:`BOOTSTRAP_PERSONS` other virtual persons (neutral and their own
variants of the six expressions), so no test face is in the model and its
expressions are learnt from registrations, never from the ICT blendshapes. Errors are
against the scanner's exact ground truth, in mm, on the whole face region
(visible and occluded vertices); ``vis`` is the mean over the vertices the
scanner saw. ``floor`` is the mean error of the prior model's best fit to
the ground truth itself (known correspondence, :func:`model_floor`): the
part of the face the model cannot express, which only the scan data can
recover and which bounds the error of the vertices the scan does not see.

Rows, each a prior and a colour condition on a set of scans:

- **expressions outside the six** (``unseen_*``): :data:`UNSEEN_EXPRESSIONS`
  (jaw drop, asymmetric smirk and wink, puffed cheeks, pucker, jaw to one
  side; composed here from ICT blendshapes, never used by any bootstrap) on
  :func:`unseen_plan` scans of persons of their own, registered with the
  bootstrapped prior of the six (identity modes plus the six's expressions,
  what a user's model is), geometry only and with realistic colour, and with
  the identity-only prior (the 20 ICT identity modes, no expressions);
- **leave-one-expression-out** (``loeo_*``): every expression scan of the
  plan registered with the prior whose expression model was bootstrapped
  without any example of its expression (the other five only,
  :func:`leave_one_expression_out`). Approximation: the model is rebuilt from
  the bootstrap's registrations of the other five expressions, not by
  bootstrapping again; those registrations were themselves made with a
  model that knew the left-out expression from other persons (from the
  second person on, and throughout a second pass), so they can be slightly
  better than a bootstrap without it would make them;
- **identity-only prior** on the plan's scans;
- **expression in the model**: the plan's scans with the bootstrapped prior,
  whose expression model contains other persons' variants of the very
  expressions shown (the only rows before issue 24): geometry only
  (``geometry_*``) and with realistic colour (``realistic_colour_mean_mm``,
  also ``mean_mm`` / ``p95_mm``).

Colour is realistic (:mod:`skin_colour`): persons share colour only where
facial features are (brows, lash lines and eyelids, lips, nostrils, each
with the person's own shape, contrast and hue); everything else (tone,
flush, freckles, moles, pores, lighting) is the person's own. The texture
model is built from :data:`TEXTURE_MODEL_PERSONS` other persons' colours;
the bootstrap scans carry such colours too. Geometry-only rows use the
normals flow; colour rows normals and colour flow, as Register Scan does.

Fig. 4.9 of the thesis (``fig49_*``, :func:`mean_displacement_smoothness`):
the mean displacement smoothness of the registered neutral faces from their
average shape, beside the same measure of their ground truth and of a
BV99-style registration of the same faces (``fig49_smoothness_no_model``:
the pipeline with no model, so landmarks, optical flow and smoothing only;
not Blanz and Vetter's own code).

The peer, ``trimesh.registration.nricp_amberg``, gets the same template,
scans and landmarks, after the same landmark similarity (it cannot undo a
change of units or a large rotation by itself); its ``distance_threshold``
is chosen on the first scans from a grid and kept for all; it runs on
``--peer-scans`` scans spread over the list (neutral and expressions) and
"ours on the peer's scans" compares the coloured registrations of the same scans.

Real part: MeshMonk ``DemoFace_10K.obj`` (5 landmarks) and menpo3d
``james.obj`` (68 landmarks; aligned with the thesis's 5, the other 63 are
compared with the registered ICT landmark vertices). Every scan, virtual or real, is
registered by the core's batch driver
(:func:`facemorph_addon.registration.batch.register_batch`), the one the ``register``
command and Register Scan call. PNG renders of input, result and distance heatmap go to
``out/benchmarks/``.

The last line printed is one JSON object with the summary.
"""

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np
import skimage.io
import trimesh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from facemorph_addon.geometry.alignment import align_landmarks, fit_similarity  # noqa: E402
from facemorph_addon.geometry.closest_points import closest_points  # noqa: E402
from facemorph_addon.registration.batch import BatchScan, register_batch  # noqa: E402
from facemorph_addon.registration.bootstrapping import bootstrapped_model  # noqa: E402
from facemorph_addon.models.ict import FACE_VERTEX_COUNT, load_ict_facekit  # noqa: E402
from facemorph_addon.geometry.mesh import triangulate, unique_edges, vertex_normals  # noqa: E402
from facemorph_addon.registration.model_fit import fit_coefficients  # noqa: E402
from facemorph_addon.geometry.raster import interpolate, rasterize  # noqa: E402
from facemorph_addon.registration.pipeline import Reference, RegistrationError, prepare  # noqa: E402
from facemorph_addon.registration.quality import (displacement_smoothness,  # noqa: E402
                                                  surface_distances)
from facemorph_addon.models.shape_import import model_from_ict  # noqa: E402
from facemorph_addon.synthetic.scanner import ScannerOptions, virtual_scan  # noqa: E402
from facemorph_addon.texture.model import fit_texture_model  # noqa: E402
from skin_colour import FaceFeatures, realistic_skin_colours  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
OUT = ROOT / "out" / "benchmarks"

THESIS_LANDMARKS = {"eye_inner_right": 39, "eye_inner_left": 42, "nose_tip": 30,
                    "mouth_corner_right": 48, "mouth_corner_left": 54}
"""The five landmarks (Multi-PIE 68 indices): inner eye corners, nose tip, mouth corners."""

EXPRESSIONS = {
    "neutral": {},
    "joy": {"mouthSmile_L": 0.9, "mouthSmile_R": 0.9, "cheekSquint_L": 0.5,
            "cheekSquint_R": 0.5, "eyeSquint_L": 0.3, "eyeSquint_R": 0.3},
    "surprise": {"jawOpen": 0.6, "browInnerUp_L": 0.8, "browInnerUp_R": 0.8,
                 "browOuterUp_L": 0.8, "browOuterUp_R": 0.8, "eyeWide_L": 0.6,
                 "eyeWide_R": 0.6},
    "anger": {"browDown_L": 0.9, "browDown_R": 0.9, "eyeSquint_L": 0.4, "eyeSquint_R": 0.4,
              "noseSneer_L": 0.4, "noseSneer_R": 0.4, "mouthPress_L": 0.5,
              "mouthPress_R": 0.5},
    "sadness": {"browInnerUp_L": 0.7, "browInnerUp_R": 0.7, "mouthFrown_L": 0.7,
                "mouthFrown_R": 0.7, "mouthShrugLower": 0.3},
    "disgust": {"noseSneer_L": 0.8, "noseSneer_R": 0.8, "mouthUpperUp_L": 0.6,
                "mouthUpperUp_R": 0.6, "browDown_L": 0.4, "browDown_R": 0.4,
                "cheekSquint_L": 0.3, "cheekSquint_R": 0.3},
    "fear": {"browInnerUp_L": 0.8, "browInnerUp_R": 0.8, "eyeWide_L": 0.7, "eyeWide_R": 0.7,
             "mouthStretch_L": 0.6, "mouthStretch_R": 0.6, "jawOpen": 0.2},
}

UNSEEN_EXPRESSIONS = {
    "jaw_drop": {"jawOpen": 1.0, "mouthLowerDown_L": 0.5, "mouthLowerDown_R": 0.5,
                 "mouthStretch_L": 0.3, "mouthStretch_R": 0.3},
    "smirk_wink": {"mouthSmile_L": 0.9, "mouthLeft": 0.5, "mouthDimple_L": 0.5,
                   "eyeBlink_R": 1.0, "cheekSquint_R": 0.6, "browOuterUp_L": 0.7},
    "puffed_cheeks": {"cheekPuff_L": 1.0, "cheekPuff_R": 1.0, "mouthClose": 0.3,
                      "mouthRollLower": 0.3, "mouthRollUpper": 0.3},
    "pucker": {"mouthPucker": 1.0, "mouthFunnel": 0.5, "browInnerUp_L": 0.3,
               "browInnerUp_R": 0.3},
    "jaw_sideways": {"jawLeft": 0.9, "jawOpen": 0.25, "mouthRight": 0.5, "eyeSquint_L": 0.4},
}
"""Expressions outside the six, composed from ICT blendshapes, never used by any bootstrap:
the wide-open mouth (jawOpen 1.0; surprise opens it 0.6), an asymmetric smirk with a wink,
puffed cheeks, a pucker and the jaw to one side; all but the first mostly of blendshapes none
of the six uses (cheekPuff, mouthPucker, mouthFunnel, jawLeft, mouthLeft, mouthRight,
eyeBlink, mouthDimple, mouthRoll, mouthClose). What a user's scans show and no model here
has seen."""

RECIPES = {**EXPRESSIONS, **UNSEEN_EXPRESSIONS}

JAMES_TO_IBUG = (list(range(17)) + list(range(29, 34)) + list(range(43, 48)) + list(range(34, 43))
                 + list(range(17, 23)) + list(range(23, 29)) + list(range(48, 68)))
"""james.ljson lists jaw, left eye, right eye, left brow, nose, right brow, mouth: row i of
``points[JAMES_TO_IBUG]`` is the standard (Multi-PIE / iBUG) landmark i."""

PEER_THRESHOLDS = (0.005, 0.01, 0.02, 0.05, 0.1)
"""Candidate ``distance_threshold`` values of the peer. nricp_amberg first scales the source
into [-1, 1]^3 (divides by its bounding-box diagonal, 41 cm for the ICT face), so these are
fractions of that diagonal: 2 mm to 4 cm; 0.1 is trimesh's default."""

TUNED_THRESHOLD = 0.01
"""The grid's best threshold in the full run (used without tuning by --quick --peer-scans N)."""

MM_PER_CM = 10.0

TEXTURE_MODEL_PERSONS = 8
"""Virtual persons (not among the scans) whose skin colours make the texture model."""

BOOTSTRAP_PERSONS = 8
"""Virtual persons, none of them among the test scans, whose registered neutral and expression
scans bootstrap the prior (thesis 4.2); ``--bootstrap-persons`` changes it (0 with ``--quick``)."""

BOOTSTRAP_JITTER = 0.4
"""The bootstrap persons perform their own variants of the expressions (every blendshape weight
scaled by a random factor in 1 +- this), not the test scans' exact recipes."""

BOOTSTRAP_PASSES = 2
"""How often the bootstrap scans are registered (``register_batch(passes=...)``): the second
pass registers each of them with the expressions of the other persons (10 scans: mean 1.025 ->
1.005 mm, p95 2.98 -> 2.90); a third gained less than 0.01 mm."""

BOOTSTRAP_SEED_OFFSET = 7000
"""Added to ``--seed`` for the bootstrap persons' identities and scans."""

UNSEEN_SEED_OFFSET = 9000
"""Added to ``--seed`` for the persons of the expressions outside the six."""

UNSEEN_SCANS = 15
"""Scans of expressions outside the six (``--unseen-scans``; 1 with ``--quick``)."""


def scan_plan(count, identities):
    """(identity, expression) pairs: every identity neutral once, then expressions cycled
    so that no (identity, expression) pair repeats before all combinations are used."""
    names = [name for name in EXPRESSIONS if name != "neutral"]
    plan, index = [], 0
    for identity in range(identities):
        plan.append((identity, "neutral"))
    while len(plan) < count:
        plan.append((index % identities, names[(index + index // identities) % len(names)]))
        index += 1
    return plan[:count]


def unseen_plan(count):
    """(identity, expression) pairs of the expressions outside the six: one person each,
    the expressions cycled."""
    names = list(UNSEEN_EXPRESSIONS)
    return [(number, names[number % len(names)]) for number in range(count)]


def summary(values):
    """Mean, median and 95th percentile of finite values."""
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    return {"mean": float(values.mean()), "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95))}


def scan_colours(scan, colours, faces):
    """Colours (m, 3) of the scan vertices: the skin colour at their closest ground-truth point."""
    triangles = triangulate(faces)
    triangle, barycentric, _ = closest_points(scan.vertices, scan.truth[:FACE_VERTEX_COUNT],
                                              triangles)
    located = triangle >= 0
    result = np.full((len(scan.vertices), 3), 0.5)
    result[located] = np.einsum("mk,mkc->mc", barycentric[located],
                                colours[triangles[triangle[located]]])
    return result


def texture_model(ict, seed):
    """Per-vertex texture model of :data:`TEXTURE_MODEL_PERSONS` persons who are not scanned."""
    rng, features = np.random.default_rng(seed + 1), FaceFeatures(ict)
    return fit_texture_model(np.stack([realistic_skin_colours(features, rng)
                                       for _ in range(TEXTURE_MODEL_PERSONS)]))


def make_scans(ict, plan, seed, expression_jitter=0.0):
    """Coloured virtual scans of ICT heads; a list of (label, expression, VirtualScan, colours).

    ``plan`` lists (identity, expression) pairs, the expressions named in
    :data:`RECIPES`; colours are :func:`~skin_colour.realistic_skin_colours`.

    With ``expression_jitter`` every blendshape weight of an expression is
    scaled by its own random factor in ``1 +- expression_jitter`` (capped at
    1): each scan performs its own variant of the expression.
    """
    rng = np.random.default_rng(seed)
    identities = max(identity for identity, _ in plan) + 1
    weights = rng.standard_normal((identities, 100))
    features = FaceFeatures(ict)
    skins = [realistic_skin_colours(features, rng) for _ in range(identities)]
    landmarks = {name: int(ict.landmarks_multipie68[i]) for name, i in THESIS_LANDMARKS.items()}
    face_faces = ict.face_faces()
    scans = []
    for number, (identity, expression) in enumerate(plan):
        recipe = {name: min(1.0, weight * rng.uniform(1 - expression_jitter, 1 + expression_jitter))
                  for name, weight in RECIPES[expression].items()}
        head = ict.head(weights[identity], recipe)
        scan = virtual_scan(head, ict.scanned_faces(), landmarks, ScannerOptions(),
                            seed=seed + number, source_units="cm")
        scans.append((f"id{identity:02d}-{expression}", expression, scan,
                      scan_colours(scan, skins[identity], face_faces)))
    return scans


def bootstrap_prior(ict, reference, model, texture, persons, seed, passes=BOOTSTRAP_PASSES):
    """The prior with an expression model bootstrapped from other persons' coloured scans (4.2).

    Every person's neutral face and six expressions (each its own variant,
    :data:`BOOTSTRAP_JITTER`) are registered in turn with
    :func:`~facemorph_addon.registration.batch.register_batch` (``bootstrap=True``), which adds each
    expression's displacement from its person's registered neutral face to
    the expression model before the next scan, and then registers them all
    again (``passes``, :data:`BOOTSTRAP_PASSES` by default). The identity model stays the
    given one (``grow_identity=False``: the registered neutrals' unseen parts
    are the model's own fill, and adding them made the benchmark's errors
    larger). Returns the model and the bootstrap's registrations: the
    ``(person, expression)`` labels and registered shapes (None: refused) of
    the last pass, from which :func:`leave_one_expression_out` rebuilds models.
    """
    plan = [(person, expression) for person in range(persons) for expression in EXPRESSIONS]
    sequence = [BatchScan.from_arrays(scan.vertices, scan.faces, scan.landmarks, colors=colours,
                                      name=label, person=label.split("-")[0], expression=expression)
                for label, expression, scan, colours in make_scans(ict, plan, seed,
                                                                   BOOTSTRAP_JITTER)]
    start = time.perf_counter()
    batch = register_batch(sequence, reference, model, bootstrap=True, grow_identity=False,
                           texture_model=texture, passes=passes)
    prior, refused = batch.model, [outcome.message for outcome in batch.failed]
    print(f"bootstrap: {len(sequence) - len(refused)} of {len(sequence)} scans of {persons} other "
          f"persons registered ({passes} passes) in {time.perf_counter() - start:.0f} s; "
          f"identity components "
          f"{prior.identity.n_components}, expression components "
          f"{prior.expression.n_components if prior.expression else 0}"
          + "".join(f"\n  refused: {reason}" for reason in refused), flush=True)
    return prior, ([scan.label for scan in sequence], [outcome.shape for outcome in batch.outcomes])


def leave_one_expression_out(model, reference, registrations, expression):
    """The prior whose expression model is bootstrapped without any example of ``expression``.

    The initial ``model`` grown (as the bootstrap grows it, expressions only)
    by the bootstrap's registered shapes of every other expression; the
    registrations themselves are re-used (see the module docstring for what
    that approximates).

    Parameters
    ----------
    model : FaceModel
        The initial prior (identity modes, no expressions).
    reference : Reference
    registrations : (list of (str, str), list of ndarray or None)
        Labels and shapes as returned by :func:`bootstrap_prior`.
    expression : str

    Returns
    -------
    FaceModel
    """
    labels, shapes = registrations
    kept = [None if label[1] == expression else shape for label, shape in zip(labels, shapes)]
    return bootstrapped_model(model, reference, labels, kept, grow_identity=False)


def mean_displacement_smoothness(shapes, reference):
    """Fig. 4.9 of the thesis: mean per-vertex smoothness of shapes' displacements from their
    average.

    Each shape is mapped onto the reference by its best similarity; ``a`` is
    their average; for each shape ``d = shape - a`` and (thesis 4.5.2, the
    measure fig. 4.9 applies to "the displacement field between the
    registered results and their average shape")
    ``s_i = sum_{j in N_i} |d_j - d_i|^2 / |a_j - a_i|^2`` over the mesh
    neighbours (edges of the polygons). ``s_i`` is averaged over the shapes,
    then its mean and standard deviation over the vertices are returned, as
    fig. 4.9 reports them; ``mean_per_neighbour`` divides ``s_i`` by the
    vertex valence first (what ``RegistrationResult.smoothness`` computes).

    Parameters
    ----------
    shapes : sequence of ndarray, shape (n, 3)
    reference : Reference

    Returns
    -------
    dict
        ``mean``, ``std``, ``mean_per_neighbour``, ``shapes``; dimensionless.
    """
    aligned = np.stack([fit_similarity(shape, reference.vertices).transform.apply(shape)
                        for shape in shapes])
    average = aligned.mean(axis=0)
    valence = np.bincount(unique_edges(reference.faces).ravel(), minlength=len(average))
    per_neighbour = np.nanmean([displacement_smoothness(shape - average, average, reference.faces)
                                for shape in aligned], axis=0)
    summed = per_neighbour * valence
    return {"mean": float(np.nanmean(summed)), "std": float(np.nanstd(summed)),
            "mean_per_neighbour": float(np.nanmean(per_neighbour)), "shapes": len(shapes)}


def scan_errors(vertices, scan, ict):
    """Correspondence and landmark errors (mm) of registered vertices in scan coordinates."""
    to_mm = MM_PER_CM / scan.scale
    truth = scan.truth[:FACE_VERTEX_COUNT]
    error = np.linalg.norm(vertices - truth, axis=1) * to_mm
    landmarks = ict.landmarks_multipie68[ict.landmarks_multipie68 < FACE_VERTEX_COUNT]
    return error, float(error[landmarks].mean())


def model_floor(reference, setup, scan, iterations=3):
    """Mean error (mm) of the prior model's best fit to the ground truth with known correspondence.

    Coefficients and anisotropic scale fitted point-to-point to the true
    vertices (:func:`~facemorph_addon.registration.model_fit.fit_coefficients`), alternating
    with the best similarity: what the model alone explains of the face, a
    floor for the vertices the scan does not see.
    """
    truth = fit_similarity(scan.truth[:FACE_VERTEX_COUNT], reference.vertices).transform.apply(
        scan.truth[:FACE_VERTEX_COUNT])
    start = np.zeros(setup.basis.n_components)
    for _ in range(iterations):
        _, _, fitted = fit_coefficients(setup.basis, setup.frame, start, np.ones(2), truth,
                                        np.ones(len(truth), dtype=bool), 0.01 * setup.spacing,
                                        0.05)
        truth = fit_similarity(truth, fitted).transform.apply(truth)
    return float(np.linalg.norm(fitted - truth, axis=1).mean() * MM_PER_CM)


def scan_metrics(reference, setup, scan, ict, outcome):
    """The metrics dict of one virtual scan registered by :func:`register_all` (its outcome),
    with the registered ``shape`` (n, 3) in the reference frame and the ground-truth
    ``truth`` (n, 3) in the scan's."""
    result, seconds, cpu = outcome.result, outcome.seconds, outcome.cpu_seconds
    error, landmark_error = scan_errors(result.vertices, scan, ict)
    to_mm = MM_PER_CM / scan.scale
    finite_lower = result.caricature_lower[np.isfinite(result.caricature_lower)]
    finite_upper = result.caricature_upper[np.isfinite(result.caricature_upper)]
    return {"error": summary(error), "visible_error": summary(error[scan.visible[:FACE_VERTEX_COUNT]]),
            "surface_mm": float(np.nanmean(result.distance) * to_mm),
            "landmark_mm": landmark_error, "no_data": float(result.no_data.mean()),
            "smoothness": float(np.nanmean(result.smoothness)),
            "caricature_lower_median": float(np.median(finite_lower)) if len(finite_lower) else None,
            "caricature_upper_median": float(np.median(finite_upper)) if len(finite_upper) else None,
            "seconds": seconds, "cpu_seconds": cpu, "scan_vertices": int(len(scan.vertices)),
            "floor_mm": model_floor(reference, setup, scan) if setup.model else None,
            "shape": result.model_vertices,
            "truth": scan.truth[:FACE_VERTEX_COUNT]}


def run_peer(reference, scan, ict, threshold):
    """nricp_amberg on the same inputs after the same landmark similarity; metrics dict."""
    start, cpu = time.perf_counter(), time.process_time()
    names = sorted(scan.landmarks)
    fit = align_landmarks(scan.landmarks, {name: reference.vertices[reference.landmarks[name]]
                                           for name in names})
    target = trimesh.Trimesh(fit.transform.apply(scan.vertices), scan.faces, process=False)
    source = trimesh.Trimesh(reference.vertices, triangulate(reference.faces), process=False)
    indices = np.array([reference.landmarks[name] for name in fit.names])
    positions = fit.transform.apply(np.stack([scan.landmarks[name] for name in fit.names]))
    registered = trimesh.registration.nricp_amberg(source, target, source_landmarks=indices,
                                                   target_positions=positions,
                                                   distance_threshold=threshold)
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    vertices = fit.transform.inverse().apply(registered)
    error, landmark_error = scan_errors(vertices, scan, ict)
    return {"error": summary(error), "landmark_mm": landmark_error, "seconds": seconds,
            "cpu_seconds": cpu, "surface_mm": float(np.nanmean(surface_distances(vertices, scan.vertices, scan.faces))
                                * MM_PER_CM / scan.scale)}


def render(vertices, faces, values=None, size=400, value_max=None):
    """Orthographic z-buffer render (RGB uint8) looking along -z, shaded or a heatmap.

    ``values`` (n,) are coloured blue (0) to red (``value_max``); NaN values grey.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = triangulate(faces)
    low, high = vertices[:, :2].min(axis=0), vertices[:, :2].max(axis=0)
    scale = (size - 8) / (high - low).max()
    xy = np.stack([(vertices[:, 0] - low[0]) * scale + 4,
                   (high[1] - vertices[:, 1]) * scale + 4], axis=1)
    raster = rasterize(xy[triangles], -vertices[triangles, 2], (size, size), keep="nearest")
    shade = interpolate(raster, vertex_normals(vertices, triangles) @ np.array([0.3, 0.3, 0.9]),
                        triangles, fill=0.0)
    shade = np.clip(shade, 0.1, 1.0)[..., None]
    if values is None:
        colour = np.ones(3) * shade
    else:
        values = np.asarray(values, dtype=np.float64)
        level = np.clip(interpolate(raster, np.nan_to_num(values, nan=0.0), triangles,
                                    fill=0.0) / value_max, 0, 1)[..., None]
        missing = interpolate(raster, np.isnan(values).astype(np.float64), triangles,
                              fill=0.0)[..., None] > 0.5
        colour = (level * np.array([1.0, 0.1, 0.0]) + (1 - level) * np.array([0.1, 0.4, 1.0]))
        colour = np.where(missing, 0.6, colour) * (0.4 + 0.6 * shade)
    colour[~raster.covered] = 0.0
    return (np.clip(colour, 0, 1) * 255).astype(np.uint8)


def save_renders(label, scan_vertices, scan_faces, result, reference, to_mm):
    """Input, result and distance-heatmap PNGs in the template's front view."""
    view = result.alignment.transform.apply
    OUT.mkdir(parents=True, exist_ok=True)
    skimage.io.imsave(OUT / f"{label}_input.png", render(view(scan_vertices), scan_faces),
                      check_contrast=False)
    skimage.io.imsave(OUT / f"{label}_result.png", render(view(result.vertices), reference.faces),
                      check_contrast=False)
    skimage.io.imsave(OUT / f"{label}_distance.png",
                      render(view(result.vertices), reference.faces, result.distance * to_mm,
                             value_max=2.0), check_contrast=False)


def real_scans(reference, setup, ict, demoface=True):
    """MeshMonk DemoFace and menpo3d james: surface distance and, for james, 63 landmarks."""
    report = {"demoface": demoface_scan(reference, setup)} if demoface else {}
    report["james"] = james_scan(reference, setup, ict)
    return report


def register_real_scan(vertices, faces, landmarks, reference, setup, name):
    """A real scan's registration through the command line's batch driver (one scan).

    Raises
    ------
    RegistrationError
        When the driver refuses the scan (its message).
    """
    batch = register_batch([BatchScan.from_arrays(vertices, faces, landmarks, name=name)], reference,
                           setup.model, setup=setup, keep_results=True)
    outcome = batch.outcomes[0]
    if outcome.status != "ok":
        raise RegistrationError(outcome.message)
    return outcome.result


def demoface_scan(reference, setup):
    """MeshMonk DemoFace_10K (mm, 5 landmarks): surface distance of the result."""
    demo = trimesh.load(DATA / "meshmonk" / "DemoFace_10K.obj", process=False, force="mesh")
    points = np.loadtxt(DATA / "meshmonk" / "DemoFaceLandmarks.csv", delimiter=",")
    landmarks = dict(zip(THESIS_LANDMARKS, points))
    start = time.perf_counter()
    result = register_real_scan(demo.vertices, demo.faces, landmarks, reference, setup, "DemoFace_10K")
    save_renders("demoface", demo.vertices, demo.faces, result, reference, 1.0)
    return {"surface_mm": summary(result.distance), "no_data": float(result.no_data.mean()),
            "seconds": time.perf_counter() - start}


def james_scan(reference, setup, ict):
    """menpo3d james: surface distance and the error of the 63 landmarks not used to align."""
    james = trimesh.load(DATA / "menpo3d-james" / "james.obj", process=False, force="mesh")
    ljson = json.loads((DATA / "menpo3d-james" / "james.ljson").read_text())
    points = np.asarray(ljson["groups"]["LJSON"]["landmarks"]["points"],
                        dtype=np.float64)[JAMES_TO_IBUG]
    landmarks = {name: points[i] for name, i in THESIS_LANDMARKS.items()}
    start = time.perf_counter()
    result = register_real_scan(james.vertices, james.faces, landmarks, reference, setup, "james")
    to_mm = result.alignment.transform.scale * MM_PER_CM
    others = [i for i in range(68) if i not in THESIS_LANDMARKS.values()
              and ict.landmarks_multipie68[i] < FACE_VERTEX_COUNT]
    registered = result.vertices[ict.landmarks_multipie68[others]]
    landmark_error = np.linalg.norm(registered - points[others], axis=1) * to_mm
    save_renders("james", james.vertices, james.faces, result, reference, to_mm)
    return {"surface_mm": summary(result.distance * to_mm),
            "landmarks_63_mm": summary(landmark_error), "no_data": float(result.no_data.mean()),
            "seconds": time.perf_counter() - start,
            "note": "mm assume the head has ICT-FaceKit's size (scan units unknown)"}


def tune_peer(reference, scans, ict):
    """The peer's distance_threshold with the lowest mean error on the given scans."""
    scores = {}
    for threshold in PEER_THRESHOLDS:
        runs = [run_peer(reference, scan, ict, threshold) for _, _, scan, _ in scans]
        scores[threshold] = float(np.mean([run["error"]["mean"] for run in runs]))
        print(f"peer tuning: distance_threshold {threshold} -> mean {scores[threshold]:.3f} mm",
              flush=True)
    return min(scores, key=scores.get), scores


def register_all(reference, setup, scans, ict, texture=None, header=True):
    """Register every scan (with its colours and ``texture`` when given), printing a row each
    (after a header line if ``header``); returns (label, expression, metrics) of those
    registered."""
    if header:
        print(f"{'scan':<18} {'verts':>6} {'mean':>6} {'med':>6} {'p95':>6} {'vis':>6} "
              f"{'surf':>6} {'lmk':>6} {'nodata':>6} {'smooth':>6} {'floor':>6} {'s':>5} "
              f"{'cpu':>5}", flush=True)
    rows = []

    def row(outcome, index, count):
        label, expression, scan, _ = scans[index]
        if outcome.status != "ok":
            print(f"{label:<18} refused: {outcome.message}", flush=True)
            return
        metrics = scan_metrics(reference, setup, scan, ict, outcome)
        rows.append((label, expression, metrics))
        e = metrics["error"]
        print(f"{label:<18} {metrics['scan_vertices']:>6} {e['mean']:6.2f} {e['median']:6.2f} "
              f"{e['p95']:6.2f} {metrics['visible_error']['mean']:6.2f} "
              f"{metrics['surface_mm']:6.3f} {metrics['landmark_mm']:6.2f} "
              f"{metrics['no_data']:6.2f} {metrics['smoothness']:6.3f} "
              f"{metrics['floor_mm'] if metrics['floor_mm'] is not None else float('nan'):6.2f} "
              f"{metrics['seconds']:5.1f} {metrics['cpu_seconds']:5.1f}", flush=True)

    batch = [BatchScan.from_arrays(scan.vertices, scan.faces, scan.landmarks,
                                   colors=colours if texture else None, name=label)
             for label, _, scan, colours in scans]
    register_batch(batch, reference, setup.model, setup=setup, texture_model=texture, progress=row)
    return rows


def register_leaving_out(reference, initial, registrations, scans, ict):
    """Register each expression scan with the prior that has no example of its expression
    (:func:`leave_one_expression_out`); rows as :func:`register_all`."""
    rows = []
    for expression in EXPRESSIONS:
        selected = [entry for entry in scans if entry[1] == expression]
        if expression == "neutral" or not selected:
            continue
        model = leave_one_expression_out(initial, reference, registrations, expression)
        print(f"  without {expression}: {model.expression.n_components} expression components",
              flush=True)
        rows += register_all(reference, prepare(reference, model), selected, ict, header=not rows)
    return rows


def overall(rows, key):
    """Mean over the rows' scans of one error statistic (``mean``, ``median``, ``p95``)."""
    return float(np.mean([metrics["error"][key] for _, _, metrics in rows])) if rows else None


def table(named_rows):
    """Print the summary table: one line per named list of rows."""
    print(f"{'rows':<58} {'scans':>5} {'mean':>6} {'p95':>6} {'neutral':>7} {'expr':>6} "
          f"{'s/scan':>6}")
    for name, rows in named_rows:
        neutral = [row for row in rows if row[1] == "neutral"]
        expressive = [row for row in rows if row[1] != "neutral"]

        def cell(selected, key="mean", width=6):
            value = overall(selected, key)
            return f"{value:{width}.2f}" if value is not None else " " * width

        seconds = np.mean([metrics["seconds"] for _, _, metrics in rows])
        print(f"{name:<58} {len(rows):>5} {cell(rows)} {cell(rows, 'p95')} "
              f"{cell(neutral, width=7)} {cell(expressive)} {seconds:6.2f}", flush=True)


def fig49(rows, reference):
    """Fig. 4.9 measure of the neutral rows' registrations and of their ground truth."""
    neutral = [metrics for _, expression, metrics in rows if expression == "neutral"]
    if len(neutral) < 2:
        return None, None
    return (mean_displacement_smoothness([m["shape"] for m in neutral], reference),
            mean_displacement_smoothness([m["truth"] for m in neutral], reference))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="3 scans and 1 unseen-expression scan, no bootstrap, no peer "
                             "(unless --peer-scans), james only")
    parser.add_argument("--scans", type=int, default=35)
    parser.add_argument("--identities", type=int, default=12)
    parser.add_argument("--unseen-scans", type=int, default=None,
                        help=f"scans of expressions outside the six (default {UNSEEN_SCANS}; "
                             f"1 with --quick)")
    parser.add_argument("--peer-scans", type=int, default=None,
                        help="scans the peer runs on (default 10; 0 with --quick)")
    parser.add_argument("--peer-threshold", type=float, default=None,
                        help=f"the peer's distance_threshold without tuning (--quick: "
                             f"{TUNED_THRESHOLD})")
    parser.add_argument("--seed", type=int, default=2006)
    parser.add_argument("--bootstrap-persons", type=int, default=None,
                        help=f"other persons bootstrapping the prior (default {BOOTSTRAP_PERSONS}; "
                             f"0 with --quick)")
    parser.add_argument("--bootstrap-passes", type=int, default=BOOTSTRAP_PASSES)
    args = parser.parse_args()
    count, identities = (3, 2) if args.quick else (args.scans, args.identities)
    unseen_count = (args.unseen_scans if args.unseen_scans is not None
                    else 1 if args.quick else UNSEEN_SCANS)
    peer_count = args.peer_scans if args.peer_scans is not None else (0 if args.quick else 10)
    ict = load_ict_facekit(DATA / "ict-facekit")
    landmarks = {name: int(ict.landmarks_multipie68[i]) for name, i in THESIS_LANDMARKS.items()}
    reference = Reference.from_mesh(ict.neutral[:FACE_VERTEX_COUNT], ict.face_faces(), landmarks,
                                    name="ICT neutral face")
    identity_only = model_from_ict(ict, n_identity=20, units="cm")
    identity_only.expression = None
    texture = texture_model(ict, args.seed)
    persons = (args.bootstrap_persons if args.bootstrap_persons is not None
               else 0 if args.quick else BOOTSTRAP_PERSONS)
    model, registrations = (bootstrap_prior(ict, reference, identity_only, texture, persons,
                                            args.seed + BOOTSTRAP_SEED_OFFSET,
                                            args.bootstrap_passes)
                            if persons else (identity_only, None))
    setup = prepare(reference, model)
    identity_setup = prepare(reference, identity_only) if persons else setup
    scans = make_scans(ict, scan_plan(count, identities), args.seed)
    unseen = make_scans(ict, unseen_plan(unseen_count), args.seed + UNSEEN_SEED_OFFSET)
    print("expressions outside the six, bootstrapped prior, geometry only:", flush=True)
    unseen_rows = register_all(reference, setup, unseen, ict)
    print("expressions outside the six, bootstrapped prior, realistic colour:", flush=True)
    unseen_colour_rows = register_all(reference, setup, unseen, ict, texture)
    if persons:
        print("expressions outside the six, identity-only prior, geometry only:", flush=True)
        unseen_identity_rows = register_all(reference, identity_setup, unseen, ict)
        print("leave-one-expression-out, geometry only:", flush=True)
        loeo_rows = register_leaving_out(reference, identity_only, registrations, scans, ict)
    else:
        print("no bootstrap: the prior is identity-only, so the identity-only and "
              "leave-one-expression-out rows are the geometry rows below", flush=True)
    print("expression in the model, geometry only (normals flow, no colour):", flush=True)
    geometry_rows = register_all(reference, setup, scans, ict)
    if persons:
        print("identity-only prior, geometry only:", flush=True)
        identity_rows = register_all(reference, identity_setup, scans, ict)
    else:
        unseen_identity_rows, identity_rows = unseen_rows, geometry_rows
        loeo_rows = [row for row in geometry_rows if row[1] != "neutral"]
    print("expression in the model, realistic colour (normals and colour flow, texture model "
          "of other persons):", flush=True)
    rows = register_all(reference, setup, scans, ict, texture)
    print("no model (BV99-style: landmarks, optical flow and smoothing, no model fit), neutral "
          "faces, geometry only:", flush=True)
    no_model_rows = register_all(reference, prepare(reference),
                                 [entry for entry in scans if entry[1] == "neutral"], ict)
    peer_scans = scans[::max(1, len(scans) // peer_count)][:peer_count] if peer_count else []
    if args.peer_threshold is not None or args.quick or not peer_count:
        threshold, tuning = (args.peer_threshold or TUNED_THRESHOLD), {}
    else:
        threshold, tuning = tune_peer(reference, scans[:2], ict)
    peer = []
    for label, _, scan, _ in peer_scans:
        run = run_peer(reference, scan, ict, threshold)
        peer.append(run)
        print(f"peer {label:<13} mean {run['error']['mean']:6.2f} p95 {run['error']['p95']:6.2f} "
              f"surf {run['surface_mm']:6.3f} lmk {run['landmark_mm']:6.2f} "
              f"{run['seconds']:6.1f} s ({run['cpu_seconds']:.1f} cpu)", flush=True)
    peer_labels = {entry[0] for entry in peer_scans}
    ours_on_peer = [metrics for label, _, metrics in rows if label in peer_labels]
    real = real_scans(reference, setup, ict, demoface=not args.quick)
    for name, values in real.items():
        print(name, json.dumps(values), flush=True)
    table([("outside the six, bootstrapped prior, geometry only", unseen_rows),
           ("outside the six, bootstrapped prior, realistic colour", unseen_colour_rows),
           ("outside the six, identity-only prior, geometry only", unseen_identity_rows),
           ("leave-one-expression-out, geometry only", loeo_rows),
           ("identity-only prior, geometry only", identity_rows),
           ("expression in the model, realistic colour", rows),
           ("expression in the model, geometry only", geometry_rows),
           ("no model (BV99-style), neutral faces, geometry only", no_model_rows)])
    smoothness, truth_smoothness = fig49(rows, reference)
    geometry_smoothness, _ = fig49(geometry_rows, reference)
    no_model_smoothness, _ = fig49(no_model_rows, reference)
    if smoothness:
        print(f"fig. 4.9 mean displacement smoothness of the {smoothness['shapes']} registered "
              f"neutral faces from their average (sum over neighbours, thesis 4.5.2): colour "
              f"{smoothness['mean']:.3f} (std {smoothness['std']:.3f}), geometry only "
              f"{geometry_smoothness['mean']:.3f}, no model (BV99-style) "
              f"{no_model_smoothness['mean']:.3f}; their ground truth "
              f"{truth_smoothness['mean']:.3f} (std {truth_smoothness['std']:.3f}); thesis "
              f"0.138 (std 0.086), BV99 0.204 (std 0.182)", flush=True)
    if peer:
        print(f"ours on the peer's scans: mean "
              f"{np.mean([m['error']['mean'] for m in ours_on_peer]):.3f} mm, "
              f"{np.mean([m['seconds'] for m in ours_on_peer]):.2f} s; peer (threshold "
              f"{threshold}, tuning {tuning}): mean "
              f"{np.mean([p['error']['mean'] for p in peer]):.3f} mm, "
              f"{np.mean([p['seconds'] for p in peer]):.2f} s", flush=True)

    def peer_mean(key):
        return float(np.mean([p[key] for p in peer])) if peer else None

    expressive = [row for row in rows if row[1] != "neutral"]
    result = {
        "unseen_mean_mm": overall(unseen_rows, "mean"),
        "unseen_p95_mm": overall(unseen_rows, "p95"),
        "unseen_colour_mean_mm": overall(unseen_colour_rows, "mean"),
        "unseen_colour_p95_mm": overall(unseen_colour_rows, "p95"),
        "unseen_identity_only_mean_mm": overall(unseen_identity_rows, "mean"),
        "loeo_mean_mm": overall(loeo_rows, "mean"),
        "loeo_p95_mm": overall(loeo_rows, "p95"),
        "identity_only_mean_mm": overall(identity_rows, "mean"),
        "identity_only_p95_mm": overall(identity_rows, "p95"),
        "realistic_colour_mean_mm": overall(rows, "mean"),
        "mean_mm": overall(rows, "mean"),
        "p95_mm": overall(rows, "p95"),
        "expr_mean_mm": overall(expressive, "mean"),
        "surface_mm": float(np.mean([m["surface_mm"] for _, _, m in rows])),
        "visible_mean_mm": float(np.mean([m["visible_error"]["mean"] for _, _, m in rows])),
        "model_floor_mm": float(np.mean([m["floor_mm"] for _, _, m in rows])),
        "geometry_mean_mm": overall(geometry_rows, "mean"),
        "geometry_p95_mm": overall(geometry_rows, "p95"),
        "fig49_smoothness": smoothness["mean"] if smoothness else None,
        "fig49_smoothness_truth": truth_smoothness["mean"] if smoothness else None,
        "fig49_smoothness_no_model": no_model_smoothness["mean"] if no_model_smoothness else None,
        "no_model_neutral_mean_mm": overall(no_model_rows, "mean"),
        "bootstrap_persons": persons,
        "bootstrap_passes": args.bootstrap_passes if persons else 0,
        "seconds_per_scan": float(np.mean([m["seconds"] for _, _, m in rows])),
        "cpu_seconds_per_scan": float(np.mean([m["cpu_seconds"] for _, _, m in rows])),
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "peer_mean_mm": float(np.mean([p["error"]["mean"] for p in peer])) if peer else None,
        "peer_seconds_per_scan": peer_mean("seconds"),
        "peer_cpu_seconds_per_scan": peer_mean("cpu_seconds"),
        "james_lmk_mm": real["james"]["landmarks_63_mm"]["mean"],
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
