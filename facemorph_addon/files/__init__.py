"""Files the core writes and reads: atomic writes (a temporary beside the destination,
renamed into place, refused when it came out incomplete), files moved aside rather than
deleted, bounded reads of regular files,
checked ``.npz`` archives without pickles or zip bombs, PLY / OBJ files checked before an
importer reads them, complete ``.blend`` files, vertex index lists, PNG pictures, content
fingerprints of input files and the advisory lock on an output folder.
"""

from .atomic import (IncompleteWriteError, WriteError, atomic_path, check_file_targets, incomplete_write, move_aside,
                     reason_in_words, write_text_atomic)
from .blend import blend_problem
from .fingerprint import file_fingerprint, fingerprints
from .folder_lock import FolderLockedError, folder_lock, remove_stale_temporaries
from .meshes import (MESH_SUFFIXES, REGISTERED_SUFFIX, MeshFileError, check_mesh_file, check_mesh_suffix, mesh_paths,
                     without_registered_suffix, written_obj_contents)
from .pictures import save_picture, stack_pictures
from .reads import read_limited, regular_file_size
from .vertex_indices import vertex_index_array

__all__ = ["FolderLockedError", "IncompleteWriteError", "MESH_SUFFIXES", "MeshFileError", "REGISTERED_SUFFIX",
           "WriteError", "atomic_path", "blend_problem", "check_file_targets", "check_mesh_file", "check_mesh_suffix", "file_fingerprint",
           "fingerprints", "folder_lock", "incomplete_write", "mesh_paths", "move_aside", "read_limited",
           "reason_in_words", "regular_file_size", "remove_stale_temporaries", "save_picture", "stack_pictures",
           "vertex_index_array", "without_registered_suffix", "write_text_atomic", "written_obj_contents"]
