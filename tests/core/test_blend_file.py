"""A saved .blend file cut short (a full disk) is recognised as incomplete."""

import struct

from facemorph_addon.files.blend import SEEK_TABLE_FOOTER_MAGIC, blend_problem


def seekable_zstd(frames):
    """Bytes laid out like a compressed .blend: frames, then the seek table frame."""
    entries = b"".join(struct.pack("<II", len(frame), 4 * len(frame)) for frame in frames)
    footer = struct.pack("<IBI", len(frames), 0, SEEK_TABLE_FOOTER_MAGIC)
    table = struct.pack("<II", 0x184D2A5E, len(entries) + len(footer)) + entries + footer
    return b"".join(frames) + table


def test_complete_files_pass_and_cut_ones_fail():
    compressed = seekable_zstd([b"\x28\xb5\x2f\xfd" + b"a" * 100, b"b" * 50])
    plain = b"BLENDER17-01" + b"x" * 200 + b"ENDB" + b"\0" * 28
    assert blend_problem(compressed) is None and blend_problem(plain) is None
    assert blend_problem(compressed[:-1]) == "no seek table at the end"
    assert blend_problem(compressed[:60] + compressed[-50:]) is not None
    assert blend_problem(plain[:100]) == "no end block"
    assert blend_problem(b"") == "the file is empty"
