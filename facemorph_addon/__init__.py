"""facemorph registration core: numpy, scipy and scikit-image only, never ``bpy``.

Every function takes and returns plain arrays. Lengths are in the units of
the data passed in (the scan's units); nothing here assumes millimetres.

Conventions used throughout the core:

- ``vertices``: float array of shape (n, 3).
- ``faces``: int array of shape (f, 3) for triangles, or (f, 4) for a mix of
  quads and triangles where a triangle pads its fourth corner with -1.
- shape vectors: float array of shape (3n,), the vertices flattened in
  x0, y0, z0, x1, ... order (``vertices.reshape(-1)``).
"""
