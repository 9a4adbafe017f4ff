"""Files the core writes and reads: atomic writes (a temporary beside the destination,
renamed into place), checked ``.npz`` archives without pickles, and PNG pictures.
"""

from .atomic import atomic_path, write_text_atomic
from .pictures import save_picture, stack_pictures

__all__ = ["atomic_path", "save_picture", "stack_pictures", "write_text_atomic"]
