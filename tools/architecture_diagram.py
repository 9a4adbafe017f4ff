"""Draw docs/architecture.svg: the data path of a scan from the Blender layer through the core and back.

Run ``python tools/architecture_diagram.py [OUT.svg]`` (standard library only). The boxes
name the modules a scan passes; arrows carry what flows between them.
"""

import sys
from pathlib import Path
from xml.sax.saxutils import escape

OUT = Path(__file__).resolve().parent.parent / "docs" / "architecture.svg"

BOX_WIDTH, BOX_HEIGHT = 250, 62
BLENDER, CORE, FILES = "#dbe9f6", "#e6f2e1", "#f6ecd9"

BOXES = {
    "bootstrap": (340, 30, CORE, "registration/bootstrapping.py", "the rule: which shapes grow a model"),
    "options": (650, 30, CORE, "registration/options.py", "RegistrationOptions, KNOBS, checks"),
    "cli": (30, 150, BLENDER, "operators/cli/batch.py", "register: paths, argparse from KNOBS"),
    "pipeline": (650, 180, CORE, "registration/pipeline.py", "register: align, fit, flow, energy, pull"),
    "stages": (960, 180, CORE, "geometry/, models/, registration/*", "alignment, model fit, flow, fit"),
    "driver": (340, 250, CORE, "registration/batch.py", "register_batch: passes, outcomes"),
    "panel": (30, 350, BLENDER, "operators/ops/registration.py", "Register Scan: settings, texture"),
    "folder": (650, 350, CORE, "registration/results_folder.py", "lock, resume state, summaries"),
    "outputs": (960, 350, FILES, "OUTDIR/<name>_registered.*", ".obj .npz .png .json"),
    "scene": (30, 480, BLENDER, "<scan>_registered object", "mesh, heatmap, texture material"),
    "adapters": (340, 480, BLENDER, "operators/data/mesh_*.py", "mesh_files, mesh_data: Blender I/O"),
    "texture": (960, 480, CORE, "texture/scan_texture.py", "register_scan_texture"),
}

ARROWS = [
    ("cli", "driver", "BatchScan loaders", False),
    ("panel", "driver", "one BatchScan", False),
    ("driver", "bootstrap", "shapes -> model", True),
    ("driver", "options", "check", False),
    ("driver", "pipeline", "scan, model / result", True),
    ("pipeline", "stages", "arrays", True),
    ("driver", "adapters", "load(): ScanData", True),
    ("driver", "folder", "outcome", False),
    ("folder", "texture", "result / texture", True),
    ("folder", "outputs", "atomic writes", False),
    ("folder", "adapters", "write_mesh (OBJ)", False),
    ("panel", "scene", "result, texture", False),
]
"""(from, to, label, both ways)."""


def centre(name):
    x, y = BOXES[name][:2]
    return x + BOX_WIDTH / 2, y + BOX_HEIGHT / 2


def edge_point(name, toward):
    """Where the line from the centre of ``name`` towards ``toward`` leaves its box."""
    (cx, cy), (tx, ty) = centre(name), toward
    dx, dy = tx - cx, ty - cy
    scale = min(BOX_WIDTH / 2 / abs(dx) if dx else float("inf"), BOX_HEIGHT / 2 / abs(dy) if dy else float("inf"))
    return cx + dx * scale, cy + dy * scale


def box_svg(name):
    x, y, fill, title, note = BOXES[name]
    return (f'<rect x="{x}" y="{y}" width="{BOX_WIDTH}" height="{BOX_HEIGHT}" rx="8" fill="{fill}" '
            f'stroke="#555"/>'
            f'<text x="{x + 10}" y="{y + 25}" font-size="13" font-weight="bold">{escape(title)}</text>'
            f'<text x="{x + 10}" y="{y + 46}" font-size="12">{escape(note)}</text>')


def arrow_svg(start, end, label, both_ways):
    x1, y1 = edge_point(start, centre(end))
    x2, y2 = edge_point(end, centre(start))
    mx, my = (x1 + x2) / 2, (y1 + y2) / 2
    tail = ' marker-start="url(#tail)"' if both_ways else ""
    return (f'<line x1="{x1:.0f}" y1="{y1:.0f}" x2="{x2:.0f}" y2="{y2:.0f}" stroke="#333" '
            f'marker-end="url(#head)"{tail}/>'
            f'<text x="{mx:.0f}" y="{my - 6:.0f}" font-size="11" fill="#333" text-anchor="middle" '
            f'stroke="white" stroke-width="3" paint-order="stroke">{escape(label)}</text>')


def legend_svg():
    items = [(BLENDER, "Blender layer (operators/, bpy)"), (CORE, "core (facemorph_addon/, no bpy)"),
             (FILES, "files on disk")]
    return "".join(f'<rect x="{30 + 300 * i}" y="575" width="16" height="16" fill="{fill}" stroke="#555"/>'
                   f'<text x="{52 + 300 * i}" y="588" font-size="12">{escape(text)}</text>'
                   for i, (fill, text) in enumerate(items))


def diagram():
    """The SVG document as text."""
    parts = ['<svg xmlns="http://www.w3.org/2000/svg" width="1240" height="610" font-family="sans-serif">',
             '<defs><marker id="head" markerWidth="10" markerHeight="8" refX="9" refY="4" orient="auto">'
             '<path d="M0,0 L10,4 L0,8 z" fill="#333"/></marker>'
             '<marker id="tail" markerWidth="10" markerHeight="8" refX="1" refY="4" orient="auto">'
             '<path d="M10,0 L0,4 L10,8 z" fill="#333"/></marker></defs>',
             '<rect width="1240" height="610" fill="white"/>']
    parts += [box_svg(name) for name in BOXES]
    parts += [arrow_svg(*arrow) for arrow in ARROWS]
    parts.append(legend_svg())
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def main(argv):
    out = Path(argv[0]) if argv else OUT
    out.write_text(diagram(), encoding="utf-8")
    print(out)


if __name__ == "__main__":
    main(sys.argv[1:])
