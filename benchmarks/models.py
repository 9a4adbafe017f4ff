"""Morphable-model benchmark: PPCA fit speed and memory, and model quality on ICT faces.

Part 1 fits :func:`facemorph_addon.models.ppca.fit_ppca` (all ``m - 1`` components,
the most memory-hungry case) to ``m`` = 100, 500, 2000 examples of ``n`` =
9,409 (ICT face region) and 26,719 (whole ICT head) vertices, and in the same
run times a plain ``numpy.linalg.svd(X, full_matrices=False)`` of the same
(m, 3n) float64 matrix. The examples are ICT-FaceKit heads in mm (random
identity weights, sparse random blendshape weights, 0.01 mm noise), or
random low-rank data plus noise when ``../shared/data`` is absent. Columns:
fit seconds, SVD seconds, their ratio, and the fit's peak memory measured with
``tracemalloc`` (numpy registers its array buffers with it, so this counts
every array the fit allocates, including scipy's LAPACK work arrays; not
OpenBLAS's internal buffers) beside the size of the data matrix. The fit is
timed without tracemalloc and measured in a second run. One more row fits the
500 x 26,719 matrix given as float32.

Part 2 (skipped with a message when ``../shared/data`` is absent) builds 100
ICT face-region identities (mm) and reports compactness (components for 90,
95, 99 % of the variance), 10-fold generalization (mean per-vertex error of
held-out faces, thesis fig. 4.13) and specificity (mean per-vertex distance of
100 random model faces to the nearest training face), for the model keeping
95 % of the variance.

Run ``.venv/bin/python benchmarks/models.py [--quick]`` from the repository
root; ``--quick`` leaves out m = 2000. The last line is one JSON object.
"""

import argparse
import json
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from facemorph_addon.models.ict import (CENTIMETRES_TO_MILLIMETRES, FACE_VERTEX_COUNT,  # noqa: E402
                                 load_ict_facekit)
from facemorph_addon.models.quality import compactness, generalization, specificity  # noqa: E402
from facemorph_addon.models.ppca import fit_ppca  # noqa: E402

ICT_FOLDER = ROOT.parent / "shared" / "data" / "ict-facekit"
HEAD_VERTEX_COUNT = 26719
MEGABYTE = 1e6


def ict_examples(ict, m, n, rng):
    """m ICT heads (m, 3n) in mm over the first n vertices."""
    scale = CENTIMETRES_TO_MILLIMETRES
    identity = ict.identity_deltas[:, :n].reshape(len(ict.identity_deltas), -1)
    blendshapes = ict.expression_deltas[:, :n].reshape(len(ict.expression_deltas), -1)
    weights = rng.uniform(0, 1, (m, len(blendshapes))) * (rng.random((m, len(blendshapes))) < 0.1)
    examples = ict.neutral[:n].reshape(-1) + rng.standard_normal((m, len(identity))) @ identity
    examples += weights @ blendshapes
    examples *= scale
    examples += 0.01 * rng.standard_normal(examples.shape)
    return examples


def random_examples(m, n, rng, rank=100):
    """Random low-rank data plus noise, (m, 3n), when ICT is unavailable."""
    basis = rng.standard_normal((rank, 3 * n)) * (0.97 ** np.arange(rank))[:, None]
    return 100.0 + rng.standard_normal((m, rank)) @ basis + 0.01 * rng.standard_normal((m, 3 * n))


def timed(function, *args):
    start = time.perf_counter()
    result = function(*args)
    return result, time.perf_counter() - start


def peak_megabytes(function, *args):
    """Peak traced memory (MB) allocated while running ``function(*args)``."""
    tracemalloc.start()
    try:
        baseline = tracemalloc.get_traced_memory()[0]
        function(*args)
        return (tracemalloc.get_traced_memory()[1] - baseline) / MEGABYTE
    finally:
        tracemalloc.stop()


def fit_row(examples, label):
    model, fit_seconds = timed(fit_ppca, examples)
    del model
    peak = peak_megabytes(fit_ppca, examples)
    svd_seconds = None
    if examples.dtype == np.float64:
        _, svd_seconds = timed(np.linalg.svd, examples, False)
    return {"label": label, "fit_s": fit_seconds, "svd_s": svd_seconds, "peak_mb": peak,
            "data_mb": examples.nbytes / MEGABYTE, "float64_mb": examples.size * 8 / MEGABYTE}


def print_fit_table(rows):
    print(f"{'examples x vertices':>26} {'fit s':>8} {'svd s':>8} {'fit/svd':>8} "
          f"{'peak MB':>9} {'data MB':>9} {'peak/data64':>11}")
    for row in rows:
        svd = f"{row['svd_s']:8.2f}" if row["svd_s"] is not None else f"{'-':>8}"
        ratio = f"{row['fit_s'] / row['svd_s']:8.2f}" if row["svd_s"] else f"{'-':>8}"
        print(f"{row['label']:>26} {row['fit_s']:8.2f} {svd} {ratio} {row['peak_mb']:9.0f} "
              f"{row['data_mb']:9.0f} {row['peak_mb'] / row['float64_mb']:11.2f}")


def fit_benchmark(ict, quick, rng):
    rows = []
    counts = (100, 500) if quick else (100, 500, 2000)
    for n in (FACE_VERTEX_COUNT, HEAD_VERTEX_COUNT):
        for m in counts:
            examples = ict_examples(ict, m, n, rng) if ict else random_examples(m, n, rng)
            rows.append(fit_row(examples, f"{m} x {n}"))
            if (m, n) == (500, HEAD_VERTEX_COUNT):
                rows.append(fit_row(examples.astype(np.float32), f"{m} x {n} float32"))
            del examples
    return rows


def quality_benchmark(ict, rng):
    """Compactness, generalization and specificity (mm) of a model of neutral ICT identities."""
    modes = ict.identity_deltas[:, :FACE_VERTEX_COUNT].reshape(len(ict.identity_deltas), -1)
    neutral = ict.neutral[:FACE_VERTEX_COUNT].reshape(-1)
    faces = neutral + rng.standard_normal((100, len(modes))) @ modes
    faces *= CENTIMETRES_TO_MILLIMETRES
    model = fit_ppca(faces, 0.95)
    curve = compactness(fit_ppca(faces))
    counts = {f: int(np.searchsorted(curve, f)) + 1 for f in (0.9, 0.95, 0.99)}
    general = float(generalization(faces, 0.95, folds=10, rng=0).mean())
    specific = float(specificity(model, faces, count=100, rng=0).mean())
    print(f"\nICT identity model, 100 face-region identities (mm), k = {model.n_components} "
          f"(95 % variance)")
    print("compactness: components for " + ", ".join(f"{int(f * 100)} %: {k}"
                                                     for f, k in counts.items()))
    print(f"generalization (10-fold, mean per-vertex error): {general:.3f} mm")
    print(f"specificity (100 samples, mean per-vertex distance to nearest): {specific:.3f} mm")
    return general, specific


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="leave out m = 2000")
    quick = parser.parse_args().quick
    rng = np.random.default_rng(0)
    ict = load_ict_facekit(ICT_FOLDER) if ICT_FOLDER.is_dir() else None
    print("data:", "ICT-FaceKit heads (mm)" if ict else "random low-rank (ICT absent)")
    rows = fit_benchmark(ict, quick, rng)
    print_fit_table(rows)
    general = specific = None
    if ict is None:
        print(f"\nquality measures skipped: {ICT_FOLDER} is absent")
    else:
        general, specific = quality_benchmark(ict, rng)
    key = next(row for row in rows if row["label"] == f"500 x {HEAD_VERTEX_COUNT}")
    print(json.dumps({"fit_s_500x26719": round(key["fit_s"], 3),
                      "svd_s_500x26719": round(key["svd_s"], 3),
                      "peak_mb_500x26719": round(key["peak_mb"], 1),
                      "generalization_mm": None if general is None else round(general, 4),
                      "specificity_mm": None if specific is None else round(specific, 4)}))


if __name__ == "__main__":
    main()
