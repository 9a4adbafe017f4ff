"""Synthetic data: a procedural reference head, a parametric identity and
expression model on it, and a virtual range scanner (numpy and scipy only).

All lengths are millimetres unless a result says otherwise (a
:class:`~facemorph_addon.synthetic.scanner.VirtualScan` reports its units).

- :func:`reference_head`: closed- or open-mouth reference head with UVs,
  landmarks and regions (:mod:`.reference_head`).
- :func:`synthetic_head`, :func:`random_identity`: heads of varying identity
  and expression on the reference topology (:mod:`.face_variation`).
- :func:`virtual_scan`: a multi-view range scan of any mesh with ground
  truth (:mod:`.scanner`).
"""

from .face_variation import (ACTION_UNITS, EXPRESSIONS, IDENTITY_MODES, random_identity,
                             synthetic_head)
from .reference_head import ReferenceHead, reference_head
from .scanner import ScannerOptions, VirtualScan, virtual_scan

__all__ = ["ACTION_UNITS", "EXPRESSIONS", "IDENTITY_MODES", "ReferenceHead", "ScannerOptions",
           "VirtualScan", "random_identity", "reference_head", "synthetic_head", "virtual_scan"]
