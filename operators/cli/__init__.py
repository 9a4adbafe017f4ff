"""The ``blender -c facemorph`` command line: the parser and its dispatch (:mod:`.main`),
``register`` on folders of scans (:mod:`.batch`) and its Dask coordinator and worker side
(:mod:`.cluster`, :mod:`.dask_worker`, and :mod:`.main_thread` for the Blender calls of a
worker's task thread), ``detect-landmarks``, ``demo`` and
``make-samples`` with the bundled samples' layout, and the argparse types the
subcommands share (:mod:`.arguments`). The subcommands of jobs that also have
an operator (``build-model``, ``fit``, ``import-model``, ``fill-holes``, ``identify``,
``make-prior``, ``transfer-model``) live beside that operator in :mod:`..ops`.
"""

__all__ = ["arguments", "batch", "cluster", "dask_worker", "demo", "detect_landmarks", "main", "main_thread",
           "samples"]
