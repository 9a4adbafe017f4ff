"""The texture registration entry point: a scan's vertex colours reach the reference's UV map."""

from types import SimpleNamespace

import numpy as np

from facemorph_addon.geometry.alignment import Similarity
from facemorph_addon.registration.pipeline import Reference
from facemorph_addon.synthetic.reference_head import reference_head
from facemorph_addon.texture.scan_texture import ScanColour, register_scan_texture
from facemorph_addon.texture.warp import uv_layout, vertex_color_texture


def test_a_scan_registered_onto_itself_keeps_its_vertex_colours():
    head = reference_head()
    reference = Reference.from_mesh(head.vertices, head.faces, head.landmarks, uv=head.uv,
                                    uv_faces=head.uv_faces)
    low, high = head.vertices.min(axis=0), head.vertices.max(axis=0)
    colours = (head.vertices - low) / (high - low)
    result = SimpleNamespace(vertices=head.vertices, no_data=np.zeros(len(head.vertices), dtype=bool),
                             alignment=SimpleNamespace(transform=Similarity(1.0, np.eye(3), np.zeros(3))))
    registered = register_scan_texture(ScanColour(head.vertices, head.faces, colors=colours), reference, result,
                                       size=128)
    layout = uv_layout(head.uv, head.uv_faces, head.faces, 128)
    expected, covered = vertex_color_texture(layout, colours)
    assert registered.texture.shape == (128, 128, 3) and np.isfinite(registered.texture).all()
    assert registered.warped[covered].mean() > 0.95
    both = registered.warped & covered
    assert np.abs(registered.texture[both] - expected[both]).max() < 0.02
    assert register_scan_texture(ScanColour(head.vertices, head.faces), reference, result) is None
