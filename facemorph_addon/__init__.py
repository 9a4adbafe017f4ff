"""facemorph registration core: numpy, scipy and scikit-image only, never ``bpy``.

The subpackages follow the thesis:

- :mod:`.geometry`: meshes, Laplacians, rasters, landmark alignment, the cylindrical
  projection, point-to-surface distances (3.3, 4.2.1, A.1).
- :mod:`.models`: PPCA, expression, combined, reduced and bilinear models, their files
  and their quality (chapter 2, 5.1).
- :mod:`.holes`: statistical, Laplace and Poisson hole filling (chapter 3).
- :mod:`.registration`: the registration pipeline, its quality measures and
  bootstrapping (chapter 4).
- :mod:`.texture`: texture warping, push-pull, the texture model (4.3, 4.6).
- :mod:`.recognition`: recognition across expressions (5.1).
- :mod:`.synthetic`: reference heads, synthetic faces and the virtual scanner (4.7).
- :mod:`.files`: atomic writes, checked ``.npz`` archives, pictures.

Every function takes and returns plain arrays. Lengths are in the units of
the data passed in (the scan's units); nothing here assumes millimetres.

Conventions used throughout the core:

- ``vertices``: float array of shape (n, 3).
- ``faces``: int array of shape (f, 3) for triangles, or (f, 4) for a mix of
  quads and triangles where a triangle pads its fourth corner with -1.
- shape vectors: float array of shape (3n,), the vertices flattened in
  x0, y0, z0, x1, ... order (``vertices.reshape(-1)``).
"""
