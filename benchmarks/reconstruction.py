"""Hole-filling cross-validation on ICT-FaceKit faces (thesis section 3.5, figure 3.3).

Faces are generated from the ICT-FaceKit face region (vertices 0 .. 9408):
random identity weights on all identity modes plus, per face, random smooth
detail (Gaussian bumps along the normals) that no training set spans. In a
k-fold cross-validation a PPCA model (``facemorph_addon.models.ppca``) and the
edge-length variances are learnt from the training faces; a region (nose as in
the thesis, eyes, chin, a random cheek patch) is removed from each test face
and rebuilt by

- ``statistical``: known vertices kept, missing ones from the model (3.2);
- ``poisson_variance``: Poisson with statistical guide, edge-variance weights (3.4, 3.4.1);
- ``poisson_umbrella``: Poisson with statistical guide, umbrella weights;
- ``poisson_mean``: Poisson with the training mean as guide, edge-variance weights;
- ``laplace``: Laplace (membrane) fill, umbrella weights (3.3).

Per method it prints the mean, median and 95th percentile of the vertex error
in the hole (mm), of the vertex-normal angle error in the hole (degrees) and
of the border jump (mm): for each edge from a known to a missing vertex, the
length of the difference between the reconstructed and the true edge vector.
Histograms go to PNG files (needs Pillow, which scikit-image's imageio brings).
It then times Laplace and Poisson filling of 2,000 vertices of the full ICT
head. The last line is one JSON object (nose hole, and the timing).

Run ``python benchmarks/reconstruction.py [--quick]`` from the repository root.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from facemorph_addon.holes.reconstruction import (HoleFiller, hole_border_edges,  # noqa: E402
                                          statistical_guide)
from facemorph_addon.models.ict import (CENTIMETRES_TO_MILLIMETRES, FACE_VERTEX_COUNT,  # noqa: E402
                                 load_ict_facekit)
from facemorph_addon.geometry.laplacian import mesh_laplacian  # noqa: E402
from facemorph_addon.geometry.mesh import vertex_normals  # noqa: E402
from facemorph_addon.models.ppca import fit_ppca  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
METHODS = ("statistical", "poisson_variance", "poisson_umbrella", "poisson_mean", "laplace")
METRICS = (("position", "vertex error", "mm"), ("normal", "normal error", "deg"),
           ("border", "border jump", "mm"))

# Holes as polylines through Multi-PIE landmarks (0-based) and a radius in cm.
FIXED_HOLES = {
    "nose": ([[27, 28, 29, 30], [31, 32, 33, 34, 35], [30, 33]], 1.0),
    "eyes": ([[36, 37, 38, 39, 40, 41, 36], [42, 43, 44, 45, 46, 47, 42]], 0.6),
    "chin": ([[7, 8, 9], [57, 8]], 1.5),
}
CHEEK_RADIUS_CM = 2.5
CHEEK_ENDS = ((2, 31), (14, 35))
"""A cheek patch is centred on the vertex nearest to a random point between a jaw
landmark and the nostril on its side (the straight line runs inside the head)."""


def parse_args(argv=None):
    """Command-line options."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller run, under a minute")
    parser.add_argument("--faces", type=int, help="generated faces (default 200, quick 50)")
    parser.add_argument("--folds", type=int, help="cross-validation folds (default 10, quick 5)")
    parser.add_argument("--components-fraction", type=float, default=0.95,
                        help="PPCA components k as a fraction of the training rank m - 1")
    parser.add_argument("--detail-mm", type=float, default=1.0,
                        help="standard deviation of each detail bump's height, mm")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ict", type=Path, default=REPO.parent / "shared" / "data" / "ict-facekit")
    parser.add_argument("--out", type=Path, default=REPO / "out" / "benchmarks")
    args = parser.parse_args(argv)
    args.faces = args.faces or (50 if args.quick else 200)
    args.folds = args.folds or (5 if args.quick else 10)
    return args


def smooth_detail(vertices, normals, rng, count=40, height_cm=0.1, widths_cm=(0.8, 2.5)):
    """Sum of ``count`` Gaussian bumps along the normals, shape (n, 3), in cm."""
    centres = vertices[rng.integers(0, len(vertices), count)]
    widths = rng.uniform(*widths_cm, count)
    heights = rng.normal(0.0, height_cm, count)
    squared = ((vertices[:, None, :] - centres[None]) ** 2).sum(axis=-1)
    return (np.exp(-squared / (2 * widths ** 2)) @ heights)[:, None] * normals


def generate_faces(ict, count, rng, height_cm):
    """``count`` face-region shapes (count, 9409, 3) in cm: identity modes plus detail."""
    neutral = ict.neutral[:FACE_VERTEX_COUNT]
    modes = ict.identity_deltas[:, :FACE_VERTEX_COUNT].astype(np.float64)
    normals = vertex_normals(neutral, ict.face_faces())
    weights = rng.standard_normal((count, len(modes)))
    faces = neutral + np.tensordot(weights, modes, axes=1)
    for face in faces:
        face += smooth_detail(neutral, normals, rng, height_cm=height_cm)
    return faces


def polyline_hole(vertices, tree, points, radius, step=0.1):
    """Vertices within ``radius`` of the polylines through ``points`` (list of (p, 3) arrays)."""
    samples = []
    for line in points:
        for start, end in zip(line[:-1], line[1:]):
            count = max(2, int(np.ceil(np.linalg.norm(end - start) / step)) + 1)
            samples.append(start + np.linspace(0.0, 1.0, count)[:, None] * (end - start))
        samples.append(line[-1:])
    missing = np.zeros(len(vertices), dtype=bool)
    for near in tree.query_ball_point(np.concatenate(samples), radius):
        missing[near] = True
    return missing


def fold_holes(ict, n_folds, rng):
    """Hole masks per fold: ``{name: [mask per fold]}``; the cheek patch changes per fold."""
    neutral = ict.neutral[:FACE_VERTEX_COUNT]
    landmarks = neutral[ict.landmarks_multipie68]
    tree = cKDTree(neutral)
    holes = {}
    for name, (chains, radius) in FIXED_HOLES.items():
        mask = polyline_hole(neutral, tree, [landmarks[chain] for chain in chains], radius)
        holes[name] = [mask] * n_folds
    cheeks = []
    for _ in range(n_folds):
        jaw, nostril = CHEEK_ENDS[rng.integers(2)]
        inside = landmarks[jaw] + rng.uniform(0.3, 0.6) * (landmarks[nostril] - landmarks[jaw])
        centre = neutral[tree.query(inside)[1]]
        cheeks.append(polyline_hole(neutral, tree, [centre[None]], CHEEK_RADIUS_CM))
    holes["cheek"] = cheeks
    return holes


def reconstruct_all(test, missing, model, fillers):
    """Every method's reconstruction of the test faces (t, n, 3) for one mask."""
    guides = statistical_guide(model, test, missing)
    mean = model.mean.reshape(-1, 3)
    statistical = test.copy()
    statistical[:, missing] = guides[:, missing]
    variance, umbrella = fillers
    return {
        "statistical": statistical,
        "poisson_variance": np.stack([variance.poisson(f, g) for f, g in zip(test, guides)]),
        "poisson_umbrella": np.stack([umbrella.poisson(f, g) for f, g in zip(test, guides)]),
        "poisson_mean": np.stack([variance.poisson(f, mean) for f in test]),
        "laplace": np.stack([umbrella.laplace(f) for f in test]),
    }


def errors(result, truth, missing, faces, border):
    """Errors of one reconstruction: hole vertex error (mm), normal error (deg), border jump (mm).

    The border jump of an edge from known vertex i to missing vertex j is
    ``|(r_j - r_i) - (t_j - t_i)|`` for reconstruction r and truth t.
    """
    position = np.linalg.norm(result[missing] - truth[missing], axis=1) * CENTIMETRES_TO_MILLIMETRES
    normals = vertex_normals(result, faces)[missing], vertex_normals(truth, faces)[missing]
    cosine = np.sum(normals[0] * normals[1], axis=1)
    normal = np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))
    known, hole = border[:, 0], border[:, 1]
    steps = (result[hole] - result[known]) - (truth[hole] - truth[known])
    jump = np.linalg.norm(steps, axis=1) * CENTIMETRES_TO_MILLIMETRES
    return {"position": position, "normal": normal, "border": jump}


def cross_validate(ict, faces, holes, n_folds, components_fraction, rng):
    """Run the k-fold experiment; return per hole and method the pooled errors, and timings."""
    mesh_faces = ict.face_faces()
    n = faces.shape[1]
    umbrella = mesh_laplacian(mesh_faces, n)
    order = rng.permutation(len(faces))
    pooled = {hole: {method: {metric: [] for metric, _, _ in METRICS} for method in METHODS}
              for hole in holes}
    infer_seconds = []
    for fold, test_index in enumerate(np.array_split(order, n_folds)):
        train = faces[np.setdiff1d(order, test_index)]
        k = max(1, int(round(components_fraction * (len(train) - 1))))
        model = fit_ppca(train.reshape(len(train), -1), n_components=k)
        variance = mesh_laplacian(mesh_faces, n, "inverse_variance", examples=train)
        test = faces[test_index]
        for hole, masks in holes.items():
            missing = masks[fold]
            fillers = (HoleFiller(variance, missing), HoleFiller(umbrella, missing))
            start = time.perf_counter()
            results = reconstruct_all(test, missing, model, fillers)
            infer_seconds.append((time.perf_counter() - start) / len(test))
            border = hole_border_edges(mesh_faces, missing)
            for method, shapes in results.items():
                for result, truth in zip(shapes, test):
                    found = errors(result, truth, missing, mesh_faces, border)
                    for metric, values in found.items():
                        pooled[hole][method][metric].append(values)
        print(f"fold {fold + 1}/{n_folds}: {len(train)} training faces, k = {k}, "
              f"sigma2 = {model.sigma2:.3g} cm^2", flush=True)
    summary = {hole: {method: {metric: np.concatenate(values) for metric, values in metrics.items()}
                      for method, metrics in methods.items()} for hole, methods in pooled.items()}
    return summary, float(np.mean(infer_seconds))


def statistics(values):
    """Mean, median and 95th percentile."""
    return float(np.mean(values)), float(np.median(values)), float(np.percentile(values, 95))


def print_table(hole, methods, n_missing):
    """One table per hole: mean / median / p95 of every metric for every method."""
    print(f"\n{hole}: {n_missing} missing vertices")
    header = "".join(f" | {label + ' (' + unit + ')':^26}" for _, label, unit in METRICS)
    print(f"{'method':<18}{header}")
    print(f"{'':<18}" + " | mean     median   p95     " * len(METRICS))
    for method, metrics in methods.items():
        cells = "".join(" | " + " ".join(f"{value:<8.3f}" for value in statistics(metrics[metric]))
                        for metric, _, _ in METRICS)
        print(f"{method:<18}{cells}")


def check_findings(methods):
    """Compare the nose results with the thesis's conclusions (section 3.5)."""
    mean = {method: {metric: float(np.mean(values)) for metric, values in metrics.items()}
            for method, metrics in methods.items()}
    claims = [
        ("Poisson (statistical guide) beats statistical on position error",
         "poisson_variance", "statistical", "position", "mm"),
        ("Poisson (statistical guide) beats statistical on normal error",
         "poisson_variance", "statistical", "normal", "deg"),
        ("Poisson has a smaller border jump than statistical",
         "poisson_variance", "statistical", "border", "mm"),
        ("the guide matters (statistical guide beats the mean)",
         "poisson_variance", "poisson_mean", "position", "mm"),
        ("edge-variance weights beat umbrella weights",
         "poisson_variance", "poisson_umbrella", "position", "mm"),
    ]
    print("\nthesis findings on the nose (3.5):")
    for claim, better, worse, metric, unit in claims:
        ours, theirs = mean[better][metric], mean[worse][metric]
        print(f"  [{'yes' if ours < theirs else 'NO '}] {claim}: "
              f"{ours:.3f} vs {theirs:.3f} {unit}")


def histogram_panel(draw, box, values, edges, colour, label):
    """Draw one labelled histogram into ``box`` = (left, top, right, bottom) with PIL."""
    left, top, right, bottom = box
    counts, _ = np.histogram(np.clip(values, edges[0], edges[-1]), edges)
    fractions = counts / max(counts.sum(), 1)
    width = (right - left) / len(counts)
    scale = (bottom - top - 14) / max(fractions.max(), 1e-12)
    for index, fraction in enumerate(fractions):
        x = left + index * width
        draw.rectangle([x, bottom - fraction * scale, x + width - 1, bottom], fill=colour)
    draw.line([left, bottom, right, bottom], fill=(0, 0, 0))
    draw.text((left + 4, top), label, fill=(0, 0, 0))


def save_histograms(out, hole, methods):
    """One PNG per hole and metric, a histogram panel per method on shared bins."""
    try:
        from PIL import Image, ImageDraw
    except ImportError:
        print("Pillow is not available: histograms skipped")
        return
    colours = [(31, 119, 180), (214, 39, 40), (255, 127, 14), (44, 160, 44), (148, 103, 189)]
    for metric, label, unit in METRICS:
        upper = max(np.percentile(m[metric], 99) for m in methods.values())
        edges = np.linspace(0.0, upper, 41)
        image = Image.new("RGB", (640, 40 + 110 * len(methods)), "white")
        draw = ImageDraw.Draw(image)
        title = f"{hole}: {label} ({unit}), 0 .. {upper:.2f}, values beyond in the last bin"
        draw.text((10, 8), title, fill=(0, 0, 0))
        for row, (method, metrics) in enumerate(methods.items()):
            mean, median, p95 = statistics(metrics[metric])
            box = (20, 40 + 110 * row, 620, 140 + 110 * row)
            histogram_panel(draw, box, metrics[metric], edges, colours[row % len(colours)],
                            f"{method}: mean {mean:.3f}, median {median:.3f}, p95 {p95:.3f}")
        image.save(out / f"{hole}_{metric}.png")
    print(f"histograms written to {out}/{hole}_*.png")


def time_full_head(ict, n_missing=2000, repeats=5):
    """Seconds to fill ``n_missing`` vertices near the nose tip of the full head (26,719)."""
    vertices = ict.head(np.full(10, 0.5))
    nose_tip = vertices[ict.landmarks_multipie68[30]]
    distances = np.linalg.norm(vertices[:FACE_VERTEX_COUNT] - nose_tip, axis=1)
    nearest = np.argsort(distances)[:n_missing]
    missing = np.zeros(len(vertices), dtype=bool)
    missing[nearest] = True
    start = time.perf_counter()
    laplacian = mesh_laplacian(ict.faces, len(vertices))
    build = time.perf_counter() - start
    factor, fill, laplace = [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        filler = HoleFiller(laplacian, missing)
        factor.append(time.perf_counter() - start)
        start = time.perf_counter()
        filler.poisson(vertices, ict.neutral)
        fill.append(time.perf_counter() - start)
        start = time.perf_counter()
        filler.laplace(vertices)
        laplace.append(time.perf_counter() - start)
    timing = {"build": build, "factor": float(np.median(factor)), "fill": float(np.median(fill)),
              "laplace": float(np.median(laplace))}
    print(f"\nfull head, {len(vertices)} vertices, {n_missing} missing (median of {repeats}):")
    print(f"  Laplacian K (umbrella)      {timing['build']:.4f} s (once per mesh)")
    print(f"  HoleFiller (elimination+LU) {timing['factor']:.4f} s (once per mask)")
    print(f"  Poisson fill (x, y, z)      {timing['fill']:.4f} s")
    print(f"  Laplace fill (x, y, z)      {timing['laplace']:.4f} s")
    print(f"  fill with factorization     {timing['factor'] + timing['fill']:.4f} s")
    return timing


def main(argv=None):
    """Run the benchmark and print the tables, the findings, the timing and the JSON line."""
    args = parse_args(argv)
    rng = np.random.default_rng(args.seed)
    ict = load_ict_facekit(args.ict)
    start = time.perf_counter()
    faces = generate_faces(ict, args.faces, rng, args.detail_mm / CENTIMETRES_TO_MILLIMETRES)
    print(f"{args.faces} faces generated in {time.perf_counter() - start:.1f} s "
          f"({len(ict.identity_deltas)} identity modes, detail bumps of {args.detail_mm} mm); "
          f"{args.folds}-fold cross-validation; errors in mm (ICT cm x 10)")
    holes = fold_holes(ict, args.folds, rng)
    summary, infer_seconds = cross_validate(ict, faces, holes, args.folds,
                                            args.components_fraction, rng)
    args.out.mkdir(parents=True, exist_ok=True)
    for hole, methods in summary.items():
        sizes = sorted({int(mask.sum()) for mask in holes[hole]})
        print_table(hole, methods, sizes[0] if len(sizes) == 1 else f"{sizes[0]}..{sizes[-1]}")
        save_histograms(args.out, hole, methods)
    check_findings(summary["nose"])
    print(f"\nall five reconstructions of one face: {infer_seconds:.3f} s on average")
    timing = time_full_head(ict)
    nose = {method: {metric: float(np.mean(values)) for metric, values in metrics.items()}
            for method, metrics in summary["nose"].items()}
    print(json.dumps({
        "poisson_stat_mean_mm": nose["poisson_variance"]["position"],
        "statistical_mean_mm": nose["statistical"]["position"],
        "poisson_mean_guide_mean_mm": nose["poisson_mean"]["position"],
        "laplace_mean_mm": nose["laplace"]["position"],
        "poisson_border_jump_mm": nose["poisson_variance"]["border"],
        "statistical_border_jump_mm": nose["statistical"]["border"],
        "fill_s": timing["fill"],
        "fill_with_factor_s": timing["factor"] + timing["fill"],
    }))


if __name__ == "__main__":
    main()
