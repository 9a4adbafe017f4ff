"""The output folder of a batch registration: one set of files per scan, resumable.

For a scan named ``NAME`` the folder holds::

    NAME_registered.obj    the reference topology at the registered positions (written by
                           the caller's ``write_mesh``, e.g. Blender's OBJ exporter)
    NAME_registered.npz    per-vertex no_data, distance, smoothness, the registered shape
                           (model_vertices); per-triangle caricature bounds
    NAME_registered.png    the registered texture, when ``write_texture`` gives one
    NAME_registered.json   the summary: figures, ``reference_to_scan`` (4 x 4), the model
                           components, the prior the model fit used (``prior``: kind,
                           model file, extent of the expression coefficients, whether
                           the expression fallback fired), the bootstrap pass, the scan's source fingerprint
                           (path, size, SHA-256 of each input file) and the options; written
                           last, it marks the scan as done

A scan counts as done only when its summary records the same source fingerprint and the
same options. The folder is locked while a batch writes into it
(:func:`~facemorph_addon.files.folder_lock.folder_lock`), only dead processes' temporary
files are deleted (those of this machine's), and a folder registered with other options is
refused unless ``redo`` (then every scan is registered again). The batch's process holds
the lock; :meth:`ResultsFolder.save` may run in other processes that see the folder at the
same path (Dask workers, ``register_batch(write_where_registered=True)``).
"""

import hashlib
import json
import re
import zipfile
from contextlib import contextmanager
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

from ..files.atomic import atomic_path, write_text_atomic
from ..files.folder_lock import folder_lock, remove_stale_temporaries
from ..files.meshes import REGISTERED_SUFFIX
from ..files.pictures import eight_bit, save_picture
from ..words import listed_names
from .batch import Finished
from .debug import save_debug_pictures

SUMMARY_GLOB = f"*{REGISTERED_SUFFIX}.json"


MAX_LISTED_DIFFERENCES = 4
"""Differing options a refused folder's message lists by name."""


class ResultsFolderError(ValueError):
    """The output folder cannot take this batch; the message says why and what to do."""


def safe_name(stem):
    """A file-name-safe version of a scan name (no path separators, no leading dots)."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).lstrip(".")
    return cleaned or "scan"


def output_names(paths):
    """Stable output names of scan files, and a note per renamed one.

    A name is the scan's file stem when that is safe and no other path of the list has
    the same stem; otherwise the cleaned stem followed by ``-`` and 8 hex digits of a
    hash of the absolute path. So a name never depends on the position in the list, a
    cleaned name never takes the name of a scan whose stem it equals, and two scans
    never share one.

    Parameters
    ----------
    paths : sequence of pathlib.Path

    Returns
    -------
    names : list of str
    notes : list of str
        ``"'<path>' is written as <name>"`` for every name that is not the plain stem.
    """
    stems = [path.stem for path in paths]
    names, notes = [], []
    for path in paths:
        name = safe_name(path.stem)
        if name != path.stem or stems.count(path.stem) > 1:
            digest = hashlib.sha256(str(Path(path).absolute()).encode()).hexdigest()[:8]
            name = f"{name}-{digest}"
            notes.append(f"'{path}' is written as {name}")
        names.append(name)
    return names, notes


class ResultsFolder:
    """The store of :func:`~.batch.register_batch` that writes one folder.

    Parameters
    ----------
    folder : path-like
        Kept as an absolute path: a Dask worker that saves into it runs elsewhere.
    reference : Reference
        Its faces and UVs make the registered meshes.
    options : dict
        What the results depend on, JSON-ready (e.g.
        :func:`~.options.options_record` plus the texture settings and the model's
        fingerprint); recorded in every summary.
    write_mesh : callable
        ``write_mesh(path, vertices, faces, uv, uv_faces)`` writes a mesh file atomically
        (as :func:`~facemorph_addon.files.atomic.atomic_path` does; Blender's exporter in the
        Blender layer writes through it): the folder does not wrap it again.
    write_texture : callable, optional
        ``write_texture(data, result) -> image or None``: the registered texture
        (H, W, C) in [0, 1] of a scan (:class:`~.batch.ScanData`), None without one.
    redo : bool
        Register every scan again, whatever the folder holds.
    report : callable, optional
        ``report(text)`` for what :meth:`open` finds (a stale lock, removed temporaries).
    """

    def __init__(self, folder, reference, options, write_mesh, write_texture=None, redo=False,
                 report=None):
        self.folder, self.reference = Path(folder).absolute(), reference
        self.options = json.loads(json.dumps(options))
        self.write_mesh, self.write_texture = write_mesh, write_texture
        self.redo, self.report = redo, report or _unreported
        self.names = {}

    @contextmanager
    def open(self):
        """Lock the folder, clean what dead batches left and check its options, for the block.

        Raises
        ------
        FolderLockedError
            If another running batch writes into it.
        ResultsFolderError
            If it holds scans registered with other options and not ``redo``.
        OSError
            If it cannot be created or written.
        """
        with folder_lock(self.folder, self.report):
            removed = remove_stale_temporaries(self.folder)
            if removed:
                self.report(f"removed {len(removed)} temporary files of a batch that ended unfinished")
            if not self.redo:
                self._check_options()
            yield self

    def _check_options(self):
        for path in sorted(self.folder.glob(SUMMARY_GLOB)):
            recorded = _read_summary(path).get("options")
            if recorded is not None and recorded != self.options:
                differing = option_differences(recorded, self.options)
                shown = listed_names(differing, MAX_LISTED_DIFFERENCES)
                raise ResultsFolderError(
                    f"output folder '{self.folder}' holds scans registered with other options "
                    f"({path.name}: {shown}); pass --redo to register them "
                    "again with these options, or choose another folder")

    @property
    def written_parts(self):
        """``written_parts(outcome, data) -> (outcome, data)``: a registration reduced to what
        :meth:`save` writes, its texture registered already (:func:`written_parts`), the
        ``returned`` of :func:`~.batch.register_batch`."""
        return partial(written_parts, write_texture=self.write_texture)

    def paths(self, name):
        """``{suffix: path}`` of a scan's outputs (``.obj``, ``.npz``, ``.png``, ``.json``)."""
        stem = self.folder / f"{name}{REGISTERED_SUFFIX}"
        return {suffix: stem.with_suffix(suffix) for suffix in (".obj", ".npz", ".png", ".json")}

    def finished(self, scan):
        """:class:`~.batch.Finished` when the folder holds this scan's results for the same
        source and options, else None."""
        if self.redo:
            return None
        paths = self.paths(scan.name)
        summary = _read_summary(paths[".json"])
        if not summary or summary.get("source") != scan.fingerprint or summary.get("options") != self.options:
            return None
        return Finished(int(summary.get("bootstrap_pass", 1)), _registered_shape(paths[".npz"]),
                        _recorded_figure(summary, "median_distance_reference_units"),
                        _recorded_figure(summary, "no_data_percent"))

    def save(self, scan, data, result, outcome):
        """Write a registered scan's mesh, measures, texture and (last) its summary, atomically."""
        paths, reference = self.paths(scan.name), self.reference
        self.write_mesh(paths[".obj"], result.model_vertices, reference.faces, reference.uv, reference.uv_faces)
        with atomic_path(paths[".npz"]) as temporary:
            np.savez_compressed(temporary, no_data=result.no_data, distance=result.distance,
                                smoothness=result.smoothness, caricature_lower=result.caricature_lower,
                                caricature_upper=result.caricature_upper,
                                model_vertices=result.model_vertices)
        texture = self._texture(data, result)
        if texture is not None:
            save_picture(paths[".png"], texture)
        if result.debug:
            save_debug_pictures(result.debug, self.folder / "debug", scan.name)
        write_text_atomic(paths[".json"], json.dumps(self._summary(scan, data, result, outcome), indent=1) + "\n")

    def _texture(self, data, result):
        """The registered texture of a scan: the one :func:`written_parts` registered where
        the scan was (its source then left behind), else registered here from the scan's
        source; None without one."""
        if data.source is None or self.write_texture is None:
            return data.texture
        return self.write_texture(data, result)

    def _summary(self, scan, data, result, outcome):
        identity, expression = outcome.model_components
        return {"scan": scan.name, "seconds": outcome.seconds, "cpu_seconds": outcome.cpu_seconds,
                "median_distance_reference_units": outcome.median_distance,
                "no_data_percent": outcome.no_data_percent, "landmark_rms": float(result.alignment.rms),
                "reference_to_scan": result.pose.matrix().tolist(),
                "timings": result.timings, "warnings": list(result.warnings),
                "model_components": {"identity": identity, "expression": expression},
                "prior": result.prior.record(),
                "bootstrap_pass": outcome.bootstrap_pass, "source": scan.fingerprint,
                "options": self.options, "detected_landmarks": list(data.detected_landmarks)}


def written_parts(outcome, data, write_texture=None):
    """A registered scan's outcome and data with only what :meth:`ResultsFolder.save` writes.

    Applied where the scan was registered, so that only this reaches the store.
    The result keeps its measures, registered shape, pose and summary figures; its
    approximation, model coefficients and vertices in the scan's frame are left out
    (None), and so are the scan's own arrays and source: with ``write_texture`` the
    texture is registered from them here and kept, 8-bit as the folder writes it
    (``data.texture``). A failed outcome is given back as it is.

    Parameters
    ----------
    outcome : ScanOutcome
    data : ScanData or None
    write_texture : callable, optional
        :class:`ResultsFolder`'s ``write_texture(data, result) -> image or None``.

    Returns
    -------
    outcome, data
    """
    if outcome.result is None:
        return outcome, data
    texture = write_texture(data, outcome.result) if write_texture is not None else None
    result = replace(outcome.result, approximation=None, coefficients=None, vertices=None)
    kept = replace(data, vertices=None, faces=None, colors=None, exclude=None, source=None,
                   texture=None if texture is None else eight_bit(texture))
    return replace(outcome, result=result), kept


def option_differences(recorded, wanted, key=""):
    """``"KEY: RECORDED -> WANTED"`` for each option that differs between two options records:
    nested records by dotted keys (``registration.energy.wsmooth: 0.5 -> 0.3``), an input
    file's fingerprint (:func:`~facemorph_addon.files.fingerprint.file_fingerprint`) by its
    path (``model: '/a.npz' changed`` when only its content did)."""
    if recorded == wanted:
        return []
    if isinstance(recorded, dict) and isinstance(wanted, dict) and not _is_fingerprint(recorded):
        return [line for name in sorted(set(recorded) | set(wanted))
                for line in option_differences(recorded.get(name), wanted.get(name),
                                               f"{key}.{name}" if key else name)]
    if _is_fingerprint(recorded) and _is_fingerprint(wanted) and recorded["path"] == wanted["path"]:
        return [f"{key}: '{recorded['path']}' changed"]
    return [f"{key}: {_option_text(recorded)} -> {_option_text(wanted)}"]


def _is_fingerprint(value):
    return isinstance(value, dict) and {"path", "sha256"} <= set(value)


def _option_text(value):
    """An option's value in a message: a file by its path, None as ``none``, else JSON."""
    if _is_fingerprint(value):
        return f"'{value['path']}'"
    return "none" if value is None else json.dumps(value)


def _unreported(text):
    """The default ``report`` of a :class:`ResultsFolder`: nothing (picklable, so a folder
    goes to Dask workers)."""


def _read_summary(path):
    """A summary's content, or {} when it is missing or unreadable."""
    try:
        summary = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return summary if isinstance(summary, dict) else {}


def _recorded_figure(summary, key):
    """A number a summary recorded, or NaN (missing, or not a number)."""
    value = summary.get(key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else float("nan")


def _registered_shape(path):
    """The registered shape (n, 3) a finished scan's ``.npz`` holds, or None (unreadable, or
    written by a version without it)."""
    try:
        with np.load(path) as data:
            return data["model_vertices"] if "model_vertices" in data else None
    except (OSError, ValueError, zipfile.BadZipFile):
        return None
