"""Hole filling (thesis chapter 3): statistical, Laplace and Poisson reconstruction of
the vertices a mesh lacks (:mod:`.reconstruction`) and the front door that picks a method
and its prior for a mesh on a model's topology (:mod:`.fill`).
"""

from .fill import FILL_METHODS, fill_holes
from .reconstruction import HoleFiller, HoleFillingError

__all__ = ["FILL_METHODS", "HoleFiller", "HoleFillingError", "fill_holes"]
