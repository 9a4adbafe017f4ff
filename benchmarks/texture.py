"""Texture registration benchmark (thesis 4.6) against Blender's Cycles bake.

Virtual textured scans with a known texture, from three sources:

- ``synthetic``: heads of random identity from :mod:`facemorph_addon.synthetic`
  with a procedural colour field of 3D position (mm): a shared pattern, a
  random skin tone and flush per person and a random colour transform
  (gains, contrast, offset: the scan's lighting, thesis 4.3);
- ``ict``: ICT-FaceKit face region of random identity (converted to mm), the
  same kind of colour field;
- ``facefuns``: the 12 facefuns composites with their real 1024^2 textures.

Each scan is the ground-truth head (reference topology) subdivided 1 -> 4
(same surface, another topology), with its UV layout rotated and shrunk and
its own texture image (2048^2) painted in that layout, and with holes cut in
its surface: the eyes (the image still has their colour: texture-coordinate
reconstruction) and a cheek patch (filled by push-pull of the residual to the
texture model's approximation, 4.3, 4.6). The texture model never contains the
scan's own texture: for synthetic and ICT it is built from the ground-truth
textures of other virtual persons (:data:`MODEL_EXAMPLES`, not among the
scans), for facefuns from the other composites (leave one out); the fit is
:func:`facemorph_addon.texture.approximation.approximation_texture`.

Correspondence: every scan is measured with the ground-truth correspondence
(the true head in the reference topology) and, for the synthetic and ICT
scans, also with the core's batch driver
(:func:`facemorph_addon.registration.batch.register_batch`, one scan) as Register Scan
and the ``register`` command run it with a texture model (no shape model; the texture
model and the scan's vertex colours, so the flow matches normals and colours; the
ground-truth landmarks that are not in a hole); a scan the registration
refuses is reported and has no registration row. facefuns has no landmarks
and is measured with the ground truth only. The texture is registered by the core's
entry point :func:`facemorph_addon.texture.scan_texture.register_scan_texture`, the one
Register Scan and the ``register`` command call.

Metrics, against the ground-truth texture in the reference UV layout (the
colour field at each texel's ground-truth surface point, or the composite's
own texture): PSNR and SSIM (scikit-image) over the texels warped from the
scan ("covered"), reconstructed from filled texture coordinates
("recovered") and filled by push-pull ("filled"), and the seconds of the
texture registration without a texture model (sampling, coordinate fill,
push-pull); ``model_fit_seconds`` is what the texture model adds (its fit and
the fill of the residual); ``psnr_filled_plain`` is the filled region with
plain push-pull, for comparison. The peer is
Blender's bake "Selected to Active" (Cycles, CPU, one sample, diffuse colour
pass) from the scan onto the registered mesh at the same size
(``benchmarks/texture_bake.py`` in a subprocess with ``.venv/bin/python``),
measured on the same covered texels;
its seconds are the bake operator's alone (not Blender's start-up or the
scene building).

Run ``.venv/bin/python benchmarks/texture.py [--quick]`` from the repository
root. Images go to ``out/benchmarks/``; the last line is one JSON object.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from skimage import io
from skimage.metrics import peak_signal_noise_ratio, structural_similarity
from skimage.transform import resize

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from facemorph_addon.texture.color_transform import ColorTransform, apply_color_transform  # noqa: E402
from facemorph_addon.models.ict import (CENTIMETRES_TO_MILLIMETRES, FACE_VERTEX_COUNT,  # noqa: E402
                                 load_ict_facekit)
from facemorph_addon.geometry.alignment import Similarity  # noqa: E402
from facemorph_addon.geometry.mesh import median_edge_length, triangulate  # noqa: E402
from facemorph_addon.texture.push_pull import push_pull  # noqa: E402
from facemorph_addon.registration.batch import BatchScan, register_batch  # noqa: E402
from facemorph_addon.registration.pipeline import Reference  # noqa: E402
from facemorph_addon.synthetic import random_identity, reference_head, synthetic_head  # noqa: E402
from facemorph_addon.texture.scan_texture import ScanColour, register_scan_texture  # noqa: E402
from facemorph_addon.texture.registration import texture_points  # noqa: E402
from facemorph_addon.texture.model import fit_texture_model  # noqa: E402
from facemorph_addon.texture.warp import (as_float_image, sample_texture,  # noqa: E402
                                          texel_uv_grid, uv_layout)

DATA = REPO.parent / "shared" / "data"
OUT = REPO / "out" / "benchmarks"
BLENDER_PYTHON = REPO / ".venv" / "bin" / "python"
SCAN_IMAGE_SIZE = 2048
MODEL_SIZE = 256
UV_ROTATION_DEGREES = 8.0
UV_SCALE = 0.85
MODEL_EXAMPLES = 8
"""Virtual persons (not among the scans) whose ground-truth textures make the synthetic and
ICT texture models."""


@dataclass
class Source:
    """A reference (topology, UVs) and what is needed to make scans of it."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    uv_faces: np.ndarray
    landmarks: dict
    face_mask: np.ndarray
    eyes: np.ndarray
    cheek: np.ndarray


@dataclass
class Case:
    """One scan: ground-truth vertices and either a colour field or a texture image."""

    name: str
    truth: np.ndarray
    field: object = None
    image: np.ndarray = None


def colour_field(points):
    """A procedural colour (..., 3) in [0.05, 0.95] of points (..., 3) in mm, 4 - 30 mm detail."""
    waves = np.array([[0.21, 0.05, 0.13], [-0.09, 0.31, 0.07], [0.6, -0.4, 0.5],
                      [0.05, 0.9, -0.7], [1.3, 0.2, 0.9]])
    phase = points @ waves.T
    weights = np.array([[0.2, 0.05, 0.1], [0.05, 0.18, 0.08], [0.08, 0.08, 0.05],
                        [0.04, 0.05, 0.07], [0.03, 0.02, 0.04]])
    return 0.5 + np.sin(phase) @ weights


def person_field(rng):
    """The colour field of one virtual person under its own lighting (see the module docstring)."""
    tone = rng.normal(0.0, 0.05, 3)
    flush = rng.normal(0.0, 0.06) * np.array([1.0, 0.35, 0.3])
    lighting = ColorTransform(gains=rng.uniform(0.85, 1.15, 3), contrast=rng.uniform(0.8, 1.1),
                              offset=rng.normal(0.0, 0.02, 3))

    def field(points):
        base = colour_field(points) + tone + flush * np.sin(0.04 * points[..., 1:2])
        return np.clip(apply_color_transform(base, lighting), 0.0, 1.0)

    return field


def near(vertices, centre, radius):
    """Vertices within ``radius`` (mm) of the vertex nearest to ``centre``."""
    nearest = vertices[np.argmin(np.linalg.norm(vertices - centre, axis=1))]
    return np.linalg.norm(vertices - nearest, axis=1) < radius


def synthetic_source():
    head = reference_head()
    lm = head.landmarks
    cheek_centre = 0.5 * (head.vertices[lm["eye_outer_left"]]
                          + head.vertices[lm["mouth_corner_left"]])
    eyes = head.regions["eyes"].copy()
    for side in ("left", "right"):
        middle = 0.5 * (head.vertices[lm[f"eye_outer_{side}"]]
                        + head.vertices[lm[f"eye_inner_{side}"]])
        eyes |= near(head.vertices, middle, 9.0)
    return Source("synthetic", head.vertices, head.faces, head.uv, head.uv_faces, lm,
                  head.regions["face"], eyes, near(head.vertices, cheek_centre, 14.0))


def synthetic_cases(count, rng, colours, prefix="synthetic"):
    return [Case(f"{prefix}_{i}", synthetic_head(random_identity(rng)), field=person_field(colours))
            for i in range(count)]


def ict_source(kit):
    keep = (kit.faces < FACE_VERTEX_COUNT).all(axis=1)
    vertices = kit.neutral[:FACE_VERTEX_COUNT] * CENTIMETRES_TO_MILLIMETRES
    index = kit.landmarks_multipie68
    landmarks = {f"multipie_{i}": int(v) for i, v in enumerate(index)}
    eyes = np.zeros(len(vertices), dtype=bool)
    for contour in (range(36, 42), range(42, 48)):
        eyes |= near(vertices, vertices[index[list(contour)]].mean(axis=0), 14.0)
    cheek = near(vertices, 0.5 * (vertices[index[2]] + vertices[index[31]]), 20.0)
    return Source("ict", vertices, kit.faces[keep], kit.uv, kit.uv_faces[keep], landmarks,
                  np.ones(len(vertices), dtype=bool), eyes, cheek)


def ict_cases(kit, count, rng, colours, prefix="ict"):
    cases = []
    for i in range(count):
        head = kit.head(identity=rng.standard_normal(100))[:FACE_VERTEX_COUNT]
        cases.append(Case(f"{prefix}_{i}", head * CENTIMETRES_TO_MILLIMETRES,
                          field=person_field(colours)))
    return cases


def read_ply(path):
    """Vertices (n, 3) and triangles (f, 3) of a binary little-endian triangle PLY."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode("ascii").splitlines()
    count = {line.split()[1]: int(line.split()[2]) for line in header if line.startswith("element")}
    vertices = np.frombuffer(raw, "<f4", 3 * count["vertex"], end).reshape(-1, 3)
    faces = np.frombuffer(raw, [("n", "u1"), ("i", "<i4", (3,))], count["face"],
                          end + 12 * count["vertex"])
    if not (faces["n"] == 3).all():
        raise ValueError(f"{path}: only triangle PLY files are read")
    return vertices.astype(np.float64), faces["i"].astype(np.int64)


def read_obj(path):
    """Vertices (n, 3) and fan-triangulated faces (f, 3) of an OBJ file."""
    vertices, faces = [], []
    for line in path.read_text().splitlines():
        words = line.split()
        if words[:1] == ["v"]:
            vertices.append([float(x) for x in words[1:4]])
        elif words[:1] == ["f"]:
            corners = [int(word.split("/")[0]) - 1 for word in words[1:]]
            faces.extend([corners[0], a, b] for a, b in zip(corners[1:], corners[2:]))
    return np.array(vertices), np.array(faces)


def read_obj_uv(path):
    """Per-vertex texture coordinates (n, 2) of an OBJ whose ``vt`` follow its ``v``."""
    return np.array([[float(x) for x in line.split()[1:3]]
                     for line in path.read_text().splitlines() if line.startswith("vt ")])


def uv_disc(uv, centre, radius):
    return np.linalg.norm(uv - np.asarray(centre), axis=1) < radius


def facefuns_source():
    folder = DATA / "facefuns"
    vertices, faces = read_ply(folder / "ply" / "f18.ply")
    uv = read_obj_uv(folder / "obj" / "example.obj")
    eyes = uv_disc(uv, (0.31, 0.50), 0.045) | uv_disc(uv, (0.53, 0.62), 0.045)
    return Source("facefuns", vertices, faces, uv, faces, {}, np.ones(len(vertices), dtype=bool),
                  eyes, uv_disc(uv, (0.36, 0.36), 0.05))


def facefuns_cases(names):
    folder = DATA / "facefuns"
    return [Case(f"facefuns_{name}", read_ply(folder / "ply" / f"{name}.ply")[0],
                 image=as_float_image(io.imread(folder / "png" / f"avg_{name}.png")))
            for name in names]


def subdivide(vertices, triangles, corner_uv):
    """Midpoint subdivision 1 -> 4 of triangles with per-corner UVs; also the parent triangle."""
    sides = np.stack([triangles[:, [1, 2]], triangles[:, [2, 0]], triangles[:, [0, 1]]], axis=1)
    edges, inverse = np.unique(np.sort(sides.reshape(-1, 2), axis=1), axis=0, return_inverse=True)
    middle = len(vertices) + inverse.reshape(-1, 3)
    points = np.concatenate([vertices, vertices[edges].mean(axis=1)])
    a, b, c = triangles.T
    ma, mb, mc = middle.T  # opposite a, b, c
    children = np.stack([np.stack([a, mc, mb], 1), np.stack([mc, b, ma], 1),
                         np.stack([mb, ma, c], 1), np.stack([mc, ma, mb], 1)], axis=1)
    ua, ub, uc = corner_uv[:, 0], corner_uv[:, 1], corner_uv[:, 2]
    uma, umb, umc = 0.5 * (ub + uc), 0.5 * (uc + ua), 0.5 * (ua + ub)
    child_uv = np.stack([np.stack([ua, umc, umb], 1), np.stack([umc, ub, uma], 1),
                         np.stack([umb, uma, uc], 1), np.stack([umc, uma, umb], 1)], axis=1)
    parent = np.repeat(np.arange(len(triangles)), 4)
    return points, children.reshape(-1, 3), child_uv.reshape(-1, 3, 2), parent


def uv_distortion():
    """The scan layout's affine map ``uv' = A (uv - 0.5) + 0.5`` as ``(A, A^-1)``."""
    angle = np.radians(UV_ROTATION_DEGREES)
    matrix = UV_SCALE * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return matrix, np.linalg.inv(matrix)


@dataclass
class Scan:
    vertices: np.ndarray
    triangles: np.ndarray
    corner_uv: np.ndarray
    image: np.ndarray
    landmarks: dict


def make_scan(source, case, image_size):
    """The virtual textured scan of a case (see the module docstring)."""
    triangles = triangulate(source.faces)
    corner_uv = source.uv[triangulate(source.uv_faces)]
    points, children, child_uv, parent = subdivide(case.truth, triangles, corner_uv)
    matrix, inverse = uv_distortion()
    scan_uv = (child_uv - 0.5) @ matrix.T + 0.5
    flat_faces = np.arange(children.size).reshape(-1, 3)
    image = scan_image(points, children, scan_uv, flat_faces, case, inverse, image_size)
    hole = (source.eyes | source.cheek)[triangles].any(axis=1)[parent]
    on_surface = ~(source.eyes | source.cheek)
    landmarks = {name: case.truth[index] for name, index in source.landmarks.items()
                 if on_surface[index]}
    return Scan(points, children[~hole], scan_uv[~hole], image, landmarks)


def scan_image(points, triangles, corner_uv, flat_faces, case, inverse, size):
    """The scan's own texture image, painted in its (distorted) layout, with a margin."""
    if case.image is not None:
        original_uv = (texel_uv_grid((size, size)) - 0.5) @ inverse.T + 0.5
        return sample_texture(case.image, original_uv)
    layout = uv_layout(corner_uv.reshape(-1, 2), flat_faces, triangles, size)
    colour = case.field(np.nan_to_num(texture_points(layout, points)))
    return push_pull(colour, layout.inside)


def truth_texture(layout, case):
    if case.image is not None:
        return resize_image(case.image, layout.shape[0])
    return case.field(np.nan_to_num(texture_points(layout, case.truth)))


def scan_colour(scan):
    """The scan's geometry and image as the core's texture registration takes them."""
    return ScanColour(scan.vertices, scan.triangles, uv=scan.corner_uv.reshape(-1, 2),
                      uv_faces=np.arange(scan.triangles.size).reshape(-1, 3), image=scan.image)


def ground_truth_result(case):
    """The true head as a registration result: every vertex on the scan, no pose."""
    return SimpleNamespace(vertices=case.truth, no_data=np.zeros(len(case.truth), dtype=bool),
                           alignment=SimpleNamespace(transform=Similarity(1.0, np.eye(3), np.zeros(3))))


def correspond(case, scan, colour, reference, method, texture_model):
    """The registration result of ``method``, or None if the registration refuses the scan."""
    if method == "ground truth":
        return ground_truth_result(case)
    batch = register_batch([BatchScan.from_arrays(scan.vertices, scan.triangles, scan.landmarks,
                                                  colors=colour.vertex_rgb(), name=case.name)],
                           reference, texture_model=texture_model, keep_results=True)
    outcome = batch.outcomes[0]
    if outcome.status != "ok":
        print(f"  {case.name}: registration refused ({outcome.message}); row skipped")
        return None
    return outcome.result


def timed_texture(colour, reference, result, size, texture_model, eyes):
    """:func:`register_scan_texture` and its seconds."""
    clock = time.perf_counter()
    texture = register_scan_texture(colour, reference, result, size, texture_model, eyes)
    return texture, time.perf_counter() - clock


def resize_image(image, size):
    if image.shape[:2] == (size, size):
        return image
    return resize(image, (size, size, image.shape[2]), order=1, anti_aliasing=True)


def texture_models(source, cases, modelled, examples):
    """For each modelled case a texture model that does not contain its texture.

    With ``examples`` (cases not measured) one model of their ground-truth
    textures serves every case; without, each facefuns composite gets a
    model of the other composites.
    """
    if examples is None:
        textures = {case.name: resize_image(case.image, MODEL_SIZE) for case in cases}
        return {case.name: fit_texture_model(np.stack([t for name, t in textures.items()
                                                       if name != case.name]))
                for case in modelled}
    layout = uv_layout(source.uv, source.uv_faces, source.faces, MODEL_SIZE)
    model = fit_texture_model(np.stack([truth_texture(layout, case) for case in examples]),
                              uv=source.uv, uv_faces=source.uv_faces)
    return {case.name: model for case in modelled}


def bake(scan, registered, source, size, extrusion):
    """Blender's bake of the scan onto the registered mesh: (texture, bake seconds)."""
    triangles = triangulate(source.faces)
    with tempfile.TemporaryDirectory() as folder:
        request, answer = Path(folder) / "in.npz", Path(folder) / "out.npz"
        np.savez(request, scan_vertices=scan.vertices, scan_triangles=scan.triangles,
                 scan_corner_uv=scan.corner_uv, scan_image=scan.image.astype(np.float32),
                 target_vertices=registered, target_triangles=triangles,
                 target_corner_uv=source.uv[triangulate(source.uv_faces)], size=size,
                 cage_extrusion=extrusion, max_ray_distance=2 * extrusion, samples=1)
        subprocess.run([str(BLENDER_PYTHON), str(REPO / "benchmarks" / "texture_bake.py"),
                        str(request), str(answer)], check=True, capture_output=True)
        with np.load(answer) as data:
            return data["texture"].astype(np.float64), float(data["bake_seconds"])


def region_scores(truth, texture, mask):
    """PSNR (dB) and mean SSIM over a texel mask; NaN for an empty mask."""
    if not mask.any():
        return float("nan"), float("nan")
    psnr = peak_signal_noise_ratio(truth[mask], np.clip(texture[mask], 0, 1), data_range=1.0)
    _, ssim_map = structural_similarity(truth, np.clip(texture, 0, 1), channel_axis=2,
                                        data_range=1.0, full=True)
    return float(psnr), float(ssim_map[mask].mean())


def save_images(name, **images):
    OUT.mkdir(parents=True, exist_ok=True)
    for label, image in images.items():
        io.imsave(OUT / f"texture_{name}_{label}.png",
                  (np.clip(np.nan_to_num(image), 0, 1) * 255).astype(np.uint8),
                  check_contrast=False)


def run_case(source, case, scan, layout, references, models, method, args):
    """Scores of one scan and correspondence method, or None when registration refuses it.

    ``references`` is ``(registration reference or None, texture reference)``."""
    model = models[case.name]
    colour = scan_colour(scan)
    registration_reference, reference = references
    registered = correspond(case, scan, colour, registration_reference, method, model)
    if registered is None:
        return None
    truth = truth_texture(layout, case)
    plain, seconds = timed_texture(colour, reference, registered, args.size, None, source.eyes)
    result, model_seconds = timed_texture(colour, reference, registered, args.size, model, source.eyes)
    spacing = median_edge_length(case.truth, source.faces)
    baked, bake_seconds = bake(scan, registered.vertices, source, args.size, 0.5 * spacing)
    scores = {"case": case.name, "correspondence": method, "seconds": seconds,
              "bake_seconds": bake_seconds, "model_fit_seconds": model_seconds - seconds}
    for label, mask in (("covered", result.warped), ("recovered", result.recovered),
                        ("filled", result.filled)):
        psnr, ssim = region_scores(truth, result.texture, mask)
        scores[f"psnr_{label}"], scores[f"ssim_{label}"] = psnr, ssim
    scores["psnr_filled_plain"] = region_scores(truth, plain.texture, plain.filled)[0]
    scores["bake_psnr_covered"], scores["bake_ssim_covered"] = region_scores(truth, baked,
                                                                             result.warped)
    save_images(f"{case.name}_{method.replace(' ', '_')}", ours=result.texture, bake=baked,
                truth=truth)
    return scores


def sources_and_cases(args, rng):
    """``(source, cases, model examples)`` per source; facefuns has no separate examples.

    Colours and the model examples have their own generators, so the scans'
    identities depend on ``rng`` alone.
    """
    colours, others = np.random.default_rng(1), np.random.default_rng(2)
    chosen = [(synthetic_source(), synthetic_cases(args.scans, rng, colours),
               synthetic_cases(MODEL_EXAMPLES, others, colours, "synthetic_example"))]
    if (DATA / "ict-facekit").is_dir():
        kit = load_ict_facekit(DATA / "ict-facekit")
        chosen.append((ict_source(kit), ict_cases(kit, args.scans, rng, colours),
                       ict_cases(kit, MODEL_EXAMPLES, others, colours, "ict_example")))
    else:
        print(f"ICT-FaceKit absent ({DATA / 'ict-facekit'}): skipped")
    if (DATA / "facefuns").is_dir():
        names = sorted(p.stem for p in (DATA / "facefuns" / "ply").glob("*.ply"))
        chosen.append((facefuns_source(), facefuns_cases(names), None))
    else:
        print(f"facefuns absent ({DATA / 'facefuns'}): skipped")
    return chosen


def print_table(rows):
    keys = ("psnr_covered", "ssim_covered", "bake_psnr_covered", "bake_ssim_covered",
            "psnr_recovered", "psnr_filled", "psnr_filled_plain", "seconds", "bake_seconds",
            "model_fit_seconds")
    print(f"{'case':<16} {'corr.':<13}" + "".join(f"{k:>19}" for k in keys))
    for row in rows:
        print(f"{row['case']:<16} {row['correspondence']:<13}"
              + "".join(f"{row.get(k, float('nan')):>19.3f}" for k in keys))


def summary(rows):
    """The JSON summary: means over all scans, then per correspondence method."""
    def mean(key, selected):
        values = [row.get(key, np.nan) for row in selected]
        return round(float(np.nanmean(values)), 3) if selected else None

    keys = ("psnr_covered", "psnr_filled", "ssim_covered", "seconds", "bake_psnr_covered",
            "bake_seconds", "psnr_recovered", "bake_ssim_covered", "psnr_filled_plain",
            "model_fit_seconds")
    result = {key: mean(key, rows) for key in keys}
    for method in ("ground truth", "registration"):
        selected = [row for row in rows if row["correspondence"] == method]
        tag = method.replace(" ", "_")
        for key in ("psnr_covered", "bake_psnr_covered"):
            result[f"{key}_{tag}"] = mean(key, selected)
    result["scans"] = len(rows)
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="one scan per source, 512^2, registration on the synthetic one only")
    parser.add_argument("--size", type=int, default=1024, help="registered texture size")
    parser.add_argument("--scans", type=int, default=3, help="synthetic and ICT scans")
    parser.add_argument("--no-registration", dest="registration", action="store_false",
                        help="ground-truth correspondence only")
    args = parser.parse_args()
    if args.quick:
        args.scans, args.size = 1, 512
    args.scan_size = 2 * args.size
    rng = np.random.default_rng(0)
    rows = []
    for number, (source, cases, examples) in enumerate(sources_and_cases(args, rng)):
        chosen = cases[:1] if args.quick else cases
        models = texture_models(source, cases, chosen, examples)
        methods = ["ground truth"]
        if args.registration and source.landmarks and not (args.quick and number > 0):
            methods.append("registration")
        layout = uv_layout(source.uv, source.uv_faces, source.faces, args.size)
        references = (Reference.from_mesh(source.vertices, source.faces, source.landmarks,
                                          source.face_mask, uv=source.uv,
                                          uv_faces=source.uv_faces) if source.landmarks else None,
                      Reference(source.vertices, source.faces, source.landmarks, source.face_mask,
                                uv=source.uv, uv_faces=source.uv_faces))
        for case in chosen:
            scan = make_scan(source, case, args.scan_size)
            for method in methods:
                row = run_case(source, case, scan, layout, references, models, method, args)
                if row is not None:
                    rows.append(row)
                    print(f"  {case.name}: done ({method})", flush=True)
    print_table(rows)
    print(json.dumps(summary(rows)))


if __name__ == "__main__":
    main()
