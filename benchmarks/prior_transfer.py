"""Prior transfer benchmark: the bundled ICT prior carried onto other topologies, and what it buys.

Run ``.venv/bin/python benchmarks/prior_transfer.py [--quick]``.

1. Transfer error: the ICT face remeshed by :func:`~facemorph_addon.synthetic.remesh.sqrt3_remesh`
   (a sqrt(3) split: 27k vertices whose exact barycentric coordinates on the ICT surface are
   known) receives the prior by registration (the coincident-surface shortcut is off, so the
   registration's drift is what is measured); RMS over vertices and all identity and
   expression modes at +3 sigma against the exactly interpolated modes (``transfer_rms_mm``).
2. The registration benchmark's ICT virtual scans (``benchmarks/registration.py``'s
   ``make_scans``: random ICT identities and its six expressions, 5 landmarks) registered
   with the remeshed reference and its transferred prior (``remeshed_mean_mm``, errors
   against the ground truth interpolated exactly at the remeshed vertices) and with the ICT
   reference and the original prior (``original_mean_mm``); mean over all face vertices.
3. The samples' procedural head (:func:`~facemorph_addon.synthetic.reference_head`) as
   reference and virtual scans of the samples' own parametric identities and expressions
   (foreign to ICT), registered with no model (``sample_none_*``) and with the ICT prior
   transferred onto the head (``sample_prior_*``); errors against the exact ground truth
   over the head's ``face`` region; ``*_expr_*`` over the expression scans only, and a row
   per expression; ``sample_prior_fallbacks``: scans whose expression the registration found
   outside the prior (registered with its identity part only; ``sample_detected_fallbacks``
   with detected landmarks). ``sample_detected_*``: the
   prior again, with the landmarks detected on each scan (the head and the transferred
   prior as the detection template, as Detect Landmarks and ``--auto-landmarks`` use them)
   instead of the simulated clicks: the raw-scan path, where the landmarks are no
   evidence for the expression fallback.
4. The other way round, issue 23 item 4's case (another face model's identities and
   expressions): the ICT face as reference with the bundled prior, the same sample scans,
   registered with the identity part only (``foreign_identity_mean_mm``), the whole prior
   without the fallback (``foreign_full_mean_mm``) and by default (``foreign_default_mean_mm``,
   the fallback deciding; ``foreign_fallbacks``); ``*_expr_*`` over the expression scans.
   Ground truth: each ICT face vertex's closest point on the samples' head (within 1 mm,
   in its ``face`` region) after the prior's mean is registered onto the head (the
   transfer's correspondence), carried by the generator's deformation; mean over those
   vertices. The correspondence's own error is in every row alike; the rows compare priors.
5. ``transfer_s``: seconds of the transfer onto the sample head; ``prior_mb``: the bundled file.
6. The README's walk-through in Blender (the extension built from this checkout, installed
   into the launcher's user folder, :mod:`facemorph_cli`): the bare ``head_closed.obj`` made
   the reference as the walk-through says (Make Reference, the landmark clicks, Regions from
   Prior; ``tests/blender/walkthrough.py``, the path ``tests/blender/test_walkthrough.py``
   walks), the sample scans registered with Register Scan (``walkthrough_mean_mm``) and with
   ``register --reference samples/reference/reference.json`` (``reference_file_mean_mm``);
   mean over the scans of each one's mean error over the file's ``face`` region where the
   scanner saw the truth. Target ratio at most 1.05.

What it cannot show: every scan here is virtual (no hair, no real skin); the sample head's
expressions are procedural; the remeshed face lies exactly on ICT's surface, so the
transfer onto a real artist's mesh (other proportions, a different face) is only measured
through part 3; the walk-through's landmark clicks land exactly on the reference file's
landmark vertices (a real artist's clicks do not). The last line printed is one JSON object.
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from facemorph_addon.models.ict import FACE_VERTEX_COUNT, load_ict_facekit  # noqa: E402
from facemorph_addon.geometry.closest_points import closest_points  # noqa: E402
from facemorph_addon.geometry.mesh import triangulate  # noqa: E402
from facemorph_addon.landmark_detection import (LandmarkDetectionError, detect_landmarks,  # noqa: E402
                                                template_from_reference)
from facemorph_addon.prior import (BUNDLED_PRIORS, TransferOptions, load_prior,  # noqa: E402
                                   prior_reference, transfer_prior)
from facemorph_addon.prior.transfer import prior_correspondence  # noqa: E402
from facemorph_addon.registration import Reference, RegistrationError, register  # noqa: E402
from facemorph_addon.registration.options import RegistrationOptions  # noqa: E402
from facemorph_addon.synthetic import (EXPRESSIONS, ScannerOptions, random_identity,  # noqa: E402
                                       reference_head, synthetic_head, virtual_scan)
from facemorph_addon.synthetic.remesh import sqrt3_remesh  # noqa: E402
from registration import make_scans, scan_plan  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
WALKTHROUGH_TESTS = ROOT / "tests" / "blender"
QUICK_WALKTHROUGH_SCANS = ("ben_neutral", "anna_smile")
MM_PER_CM = 10.0
THREE_SIGMA = 3.0
FOREIGN_PRIORS = {"identity": RegistrationOptions(expression_sigma=0.0),
                  "full": RegistrationOptions(expression_min_gain=0.0),
                  "default": RegistrationOptions()}
"""Part 4's ways of using the ICT prior on the samples' scans."""
SAMPLE_WAYS = ("none", "prior", "detected")
"""Part 3's registrations: no model, the transferred prior, the prior with detected landmarks."""
TRUTH_DISTANCE_MM = 1.0
"""Part 4: an ICT vertex has a truth when the registered prior mean lies this close to the head."""


def mode_fields(model):
    """Identity and expression components as (m, n, 3) displacements."""
    parts = [model.identity.components.T, model.expression.components.T]
    return np.concatenate(parts).astype(np.float64).reshape(-1, model.n_vertices, 3)


def remeshed_transfer(prior):
    """The sqrt(3)-remeshed prior face, its transferred prior, the exact map and the RMS (mm)."""
    vertices, faces, triangle, barycentric = sqrt3_remesh(prior.identity.mean.reshape(-1, 3),
                                                          prior.faces)
    corners = triangulate(prior.faces)[triangle]
    reference = Reference.from_mesh(vertices, faces, dict(prior.landmarks),
                                    name="remeshed ICT face")
    transfer = transfer_prior(prior, reference, units="mm",
                              options=TransferOptions(detect_coincident=False))
    expected = np.einsum("vk,mvkc->mvc", barycentric, mode_fields(prior)[:, corners])
    error = (mode_fields(transfer.model) - expected) * THREE_SIGMA
    rms = float(np.sqrt(np.mean(np.sum(error ** 2, axis=2))))
    print(f"transfer onto the remeshed ICT face ({len(vertices)} vertices): RMS {rms:.4f} mm at "
          f"+3 sigma over {len(expected)} modes, {transfer.seconds:.1f} s", flush=True)
    return reference, transfer.model, (corners, barycentric), rms


def registration_error(result, truth, to_mm, vertices=slice(None)):
    """Mean distance (mm) of the registered ``vertices`` (scan coordinates; all by default)
    to their ``truth``."""
    return float(np.linalg.norm(result.vertices[vertices] - truth, axis=1).mean() * to_mm)


def carried_truth(truth, corners, barycentric):
    """Truth positions (v, 3) at points given by triangle ``corners`` (v, 3) and
    ``barycentric`` coordinates (v, 3) on a mesh whose vertices' truth is ``truth`` (n, 3)."""
    return np.einsum("vk,vkc->vc", barycentric, truth[corners])


def ict_scans(prior, remeshed, remeshed_model, exact, count, seed):
    """Mean errors (mm) of the ICT scans: original reference and prior vs the remeshed ones."""
    ict = load_ict_facekit(DATA / "ict-facekit")
    corners, barycentric = exact
    original = prior_reference(prior)
    rows = {"original": [], "remeshed": []}
    print(f"{'ICT scan':<18} {'original':>9} {'remeshed':>9}", flush=True)
    for label, _, scan, _ in make_scans(ict, scan_plan(count, max(1, count // 2)), seed):
        to_mm = MM_PER_CM / scan.scale
        truth = scan.truth[:FACE_VERTEX_COUNT]
        remeshed_truth = carried_truth(truth, corners, barycentric)
        try:
            first = register(scan.vertices, scan.faces, scan.landmarks, original, prior)
            second = register(scan.vertices, scan.faces, scan.landmarks, remeshed, remeshed_model)
        except RegistrationError as error:
            print(f"{label:<18} refused: {error}", flush=True)
            continue
        rows["original"].append(registration_error(first, truth, to_mm))
        rows["remeshed"].append(registration_error(second, remeshed_truth, to_mm))
        print(f"{label:<18} {rows['original'][-1]:9.3f} {rows['remeshed'][-1]:9.3f}", flush=True)
    return {key: float(np.mean(values)) for key, values in rows.items()}


def sample_scans(persons, expressions, seed):
    """Virtual scans of the samples' head: a list of (expression, VirtualScan)."""
    head = reference_head("closed")
    rng = np.random.default_rng(seed)
    scans = []
    for person in range(persons):
        identity = random_identity(rng)
        for number, expression in enumerate(("neutral", *expressions)):
            shape = synthetic_head(identity, None if expression == "neutral" else {expression: 1.0})
            scans.append((expression, virtual_scan(shape, head.faces, landmarks=head.landmarks,
                                                   settings=ScannerOptions(),
                                                   seed=seed + 100 * person + number)))
    return head, scans


def sample_head_rows(prior, head, scans):
    """Errors (mm) on the samples' head with no model, with the transferred ICT prior and
    with the prior and detected landmarks: rows (expression, error per way of
    :data:`SAMPLE_WAYS`, {way: PriorUse} of the registrations with the prior)."""
    reference = samples_head_reference(head)
    transfer = transfer_prior(prior, reference, units="mm", regions=head.regions)
    print(f"transfer onto the samples' head ({len(head.vertices)} vertices): "
          f"{100 * transfer.matched.mean():.0f}% matched, {transfer.seconds:.1f} s", flush=True)
    template = template_from_reference(reference, transfer.model, units="mm")
    face = head.regions["face"]
    rows = []
    print(f"{'sample scan':<18} {'none':>7} {'prior':>7} {'detected':>8}  prior used (clicks; detected)",
          flush=True)
    for expression, scan in scans:
        ways = {"none": (None, scan.landmarks, ()), "prior": (transfer.model, scan.landmarks, ())}
        try:
            detected = detect_landmarks(scan.vertices, scan.faces, template).positions
            ways["detected"] = (transfer.model, detected, tuple(detected))
        except LandmarkDetectionError as error:
            print(f"{expression:<18} detection refused: {error}", flush=True)
        errors, used = {}, {}
        for way, (model, landmarks, detected_names) in ways.items():
            try:
                result = register(scan.vertices, scan.faces, landmarks, reference, model,
                                  detected_landmarks=detected_names)
            except RegistrationError as error:
                print(f"{expression:<18} {way} refused: {error}", flush=True)
                continue
            errors[way] = registration_error(result, scan.truth[face], 1.0 / scan.scale, face)
            if model is not None:
                used[way] = result.prior
        errors = [errors.get(way, float("nan")) for way in SAMPLE_WAYS]
        rows.append((expression, *errors, used))
        notes = [used[way].kind + (" (fallback)" if used[way].fallback else "") if way in used
                 else "refused" for way in SAMPLE_WAYS[1:]]
        print(f"{expression:<18} {errors[0]:7.3f} {errors[1]:7.3f} {errors[2]:8.3f}  {'; '.join(notes)}",
              flush=True)
    return rows, transfer.seconds


def samples_head_reference(head):
    """The samples' head as a :class:`Reference` with its landmarks and ``face`` region."""
    return Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"],
                               uv=head.uv, uv_faces=head.uv_faces, name="samples' head")


def ict_vertices_on_head(prior, head):
    """Where the ICT face's vertices lie on the samples' head (the transfer's correspondence):
    the vertices with a truth (n_prior,) bool, and their head triangles (v, 3) and
    barycentric coordinates (v, 3)."""
    correspondence = prior_correspondence(prior, samples_head_reference(head), units="mm")
    triangles = triangulate(head.faces)
    triangle, barycentric, _ = closest_points(correspondence.registration.vertices, head.vertices,
                                              triangles, max_distance=TRUTH_DISTANCE_MM)
    on_face = head.regions["face"][triangles[np.maximum(triangle, 0)]].all(axis=1)
    known = (triangle >= 0) & on_face & prior.region_masks["face"]
    return known, triangles[triangle[known]], barycentric[known]


def foreign_scan_rows(prior, head, scans):
    """Errors (mm) of the sample scans registered with the ICT reference and prior
    (:data:`FOREIGN_PRIORS`): rows (expression, error per way, fell back)."""
    known, corners, barycentric = ict_vertices_on_head(prior, head)
    reference = prior_reference(prior)
    print(f"ICT reference on the sample scans ({known.sum()} face vertices with a truth)", flush=True)
    print(f"{'sample scan':<18} " + " ".join(f"{name:>8}" for name in FOREIGN_PRIORS), flush=True)
    rows = []
    for expression, scan in scans:
        truth = carried_truth(scan.truth, corners, barycentric)
        errors, fell_back = [], False
        for name, options in FOREIGN_PRIORS.items():
            try:
                result = register(scan.vertices, scan.faces, scan.landmarks, reference, prior,
                                  options=options)
            except RegistrationError as error:
                print(f"{expression:<18} refused: {error}", flush=True)
                errors.append(float("nan"))
                continue
            errors.append(registration_error(result, truth, 1.0 / scan.scale, known))
            fell_back |= name == "default" and result.prior.fallback
        rows.append((expression, *errors, fell_back))
        print(f"{expression:<18} " + " ".join(f"{error:8.3f}" for error in errors)
              + ("  (fallback)" if fell_back else ""), flush=True)
    return rows


def installed_extension():
    """The extension built from this checkout, installed and enabled in the launcher's Blender
    user folder (as ``python -m facemorph_cli`` does); its module."""
    import facemorph_cli

    folder = facemorph_cli.user_folder()
    folder.mkdir(parents=True, exist_ok=True)
    os.environ["BLENDER_USER_RESOURCES"] = str(folder)
    import bpy  # noqa: F401  (reads BLENDER_USER_RESOURCES when imported)

    return facemorph_cli.ensure_extension()


def walkthrough_errors(quick):
    """Mean errors (mm) of the sample scans: the walk-through's reference in Blender, the reference file."""
    ops = installed_extension().operators
    sys.path.insert(0, str(WALKTHROUGH_TESTS))
    import walkthrough

    ops.data.scene.empty_scene()
    info = ops.cli.samples.read_reference()
    samples = [sample for sample in ops.cli.samples.read_scans()
               if not quick or sample.name in QUICK_WALKTHROUGH_SCANS]
    started = time.perf_counter()
    walkthrough.make_reference(ops, info)
    print(f"walk-through reference made in {time.perf_counter() - started:.1f} s", flush=True)
    walked = {sample.name: walkthrough.walked_errors_mm(ops, *walkthrough.register_scan(sample), sample)
              for sample in samples}
    with tempfile.TemporaryDirectory(prefix="prior-transfer-") as folder:
        from_file = walkthrough.command_line_errors_mm(
            lambda *args: ops.cli.main.main([str(arg) for arg in args]), info, samples, Path(folder))
    rows = {"walkthrough": [], "reference_file": []}
    print(f"{'sample scan':<18} {'walk-through':>12} {'reference file':>14}", flush=True)
    for sample in samples:
        measured = walkthrough.measured_vertices(info, sample)
        rows["walkthrough"].append(float(walked[sample.name][measured].mean()))
        rows["reference_file"].append(float(from_file[sample.name][measured].mean()))
        print(f"{sample.name:<18} {rows['walkthrough'][-1]:12.3f} {rows['reference_file'][-1]:14.3f}",
              flush=True)
    return {key: float(np.mean(values)) for key, values in rows.items()}, len(samples)


def print_per_expression(rows, names):
    """A table of the mean error per expression of ``rows`` (expression, error per name, ...)
    and each column's change against the first."""
    print(f"{'expression':<12} " + " ".join(f"{name:>8}" for name in names)
          + "".join(f" {name + ' %':>10}" for name in names[1:]))
    for expression in dict.fromkeys(row[0] for row in rows):
        means = [np.nanmean([row[i] for row in rows if row[0] == expression])
                 for i in range(1, len(names) + 1)]
        print(f"{expression:<12} " + " ".join(f"{mean:8.3f}" for mean in means)
              + "".join(f" {mean / means[0] - 1:+10.1%}" for mean in means[1:]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="2 ICT scans, one sample person with 2 expressions, 2 walk-through scans")
    parser.add_argument("--seed", type=int, default=2006)
    args = parser.parse_args()
    ict_count, persons = (2, 1) if args.quick else (8, 3)
    expressions = ("smile", "surprise") if args.quick else tuple(EXPRESSIONS)
    walked, walked_scans = walkthrough_errors(args.quick)
    prior = load_prior("ict")
    remeshed, remeshed_model, exact, rms = remeshed_transfer(prior)
    ict = ict_scans(prior, remeshed, remeshed_model, exact, ict_count, args.seed)
    head, scans = sample_scans(persons, expressions, args.seed)
    rows, transfer_seconds = sample_head_rows(prior, head, scans)
    print_per_expression(rows, SAMPLE_WAYS)
    foreign = foreign_scan_rows(prior, head, scans)
    print_per_expression(foreign, tuple(FOREIGN_PRIORS))
    expressive = [row for row in rows if row[0] != "neutral"]
    foreign_expressive = [row for row in foreign if row[0] != "neutral"]
    result = {
        "transfer_rms_mm": rms,
        "remeshed_mean_mm": ict["remeshed"],
        "original_mean_mm": ict["original"],
        "sample_none_mean_mm": float(np.nanmean([row[1] for row in rows])),
        "sample_prior_mean_mm": float(np.nanmean([row[2] for row in rows])),
        "sample_none_expr_mean_mm": float(np.nanmean([row[1] for row in expressive])),
        "sample_prior_expr_mean_mm": float(np.nanmean([row[2] for row in expressive])),
        "sample_detected_mean_mm": float(np.nanmean([row[3] for row in rows])),
        "sample_detected_expr_mean_mm": float(np.nanmean([row[3] for row in expressive])),
        **{f"sample_{way}_fallbacks": sum(way in row[-1] and row[-1][way].fallback for row in rows)
           for way in SAMPLE_WAYS[1:]},
        **{f"foreign_{name}_mean_mm": float(np.nanmean([row[i] for row in foreign]))
           for i, name in enumerate(FOREIGN_PRIORS, 1)},
        **{f"foreign_{name}_expr_mean_mm": float(np.nanmean([row[i] for row in foreign_expressive]))
           for i, name in enumerate(FOREIGN_PRIORS, 1)},
        "foreign_fallbacks": sum(row[-1] for row in foreign),
        "transfer_s": transfer_seconds,
        "prior_mb": BUNDLED_PRIORS["ict"].stat().st_size / 1e6,
        "walkthrough_mean_mm": walked["walkthrough"],
        "reference_file_mean_mm": walked["reference_file"], "walkthrough_scans": walked_scans,
        "ict_scans": ict_count, "sample_scans": len(rows), "quick": args.quick,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
