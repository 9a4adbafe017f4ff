"""Files the core writes and reads: atomic writes (a temporary beside the destination,
renamed into place), checked ``.npz`` archives without pickles, PNG pictures, content
fingerprints of input files and the advisory lock on an output folder.
"""

from .atomic import atomic_path, write_text_atomic
from .fingerprint import file_fingerprint, fingerprints
from .folder_lock import FolderLockedError, folder_lock, remove_stale_temporaries
from .pictures import save_picture, stack_pictures

__all__ = ["FolderLockedError", "atomic_path", "file_fingerprint", "fingerprints", "folder_lock",
           "remove_stale_temporaries", "save_picture", "stack_pictures", "write_text_atomic"]
