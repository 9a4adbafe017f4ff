"""Checking a written ``.blend`` file is complete, without Blender.

A saved file is either plain (``BLENDER`` magic, ending with the ``ENDB`` block) or
compressed as seekable zstd: zstd frames followed by a skippable frame whose seek table
lists every frame's compressed size (footer magic ``0x8F92EAB1``). A file cut short by a
full disk fails both checks.
"""

import struct

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
SEEK_TABLE_FOOTER_MAGIC = 0x8F92EAB1
SEEK_TABLE_FRAME_HEADER_BYTES = 8
SEEK_TABLE_FOOTER_BYTES = 9
END_BLOCK_SEARCH_BYTES = 64
"""The plain format's ``ENDB`` block header lies within this many bytes of the end."""


def blend_problem(data):
    """Why the bytes of a ``.blend`` file are not a complete file, or None if they are.

    Parameters
    ----------
    data : bytes
        The whole file.

    Returns
    -------
    str or None
    """
    if data.startswith(b"BLENDER"):
        return None if b"ENDB" in data[-END_BLOCK_SEARCH_BYTES:] else "no end block"
    if not data.startswith(ZSTD_MAGIC):
        return "neither a plain nor a compressed Blender file" if data else "the file is empty"
    if len(data) < SEEK_TABLE_FOOTER_BYTES:
        return "too short for a seek table"
    frames, descriptor, magic = struct.unpack("<IBI", data[-SEEK_TABLE_FOOTER_BYTES:])
    if magic != SEEK_TABLE_FOOTER_MAGIC:
        return "no seek table at the end"
    entry_bytes = 12 if descriptor & 0x80 else 8
    table_bytes = SEEK_TABLE_FRAME_HEADER_BYTES + frames * entry_bytes + SEEK_TABLE_FOOTER_BYTES
    if table_bytes > len(data):
        return "the seek table is longer than the file"
    table = data[len(data) - table_bytes + SEEK_TABLE_FRAME_HEADER_BYTES:-SEEK_TABLE_FOOTER_BYTES]
    compressed = sum(struct.unpack_from("<I", table, i * entry_bytes)[0] for i in range(frames))
    if compressed + table_bytes != len(data):
        return f"the frames take {compressed + table_bytes} bytes, the file {len(data)}"
    return None
