"""The ``bpy.types.Operator`` classes, one module per job, with the job's panel and, where the
job also runs on the command line, its subcommand.

Each module lists what it registers in ``CLASSES``; :mod:`operators` registers them in the
order of its ``MODULES``. An operator turns the scene's objects into arrays (:mod:`..data`),
calls ``facemorph_addon`` and writes the results back as new objects, shape keys and
attributes; the user's objects are never modified.
"""

__all__ = ["build_model", "detect_landmarks_tool", "fill_holes", "heatmap_material", "identify", "landmark_tool",
           "prior", "prior_reference", "reference_file", "registration", "sliders"]
