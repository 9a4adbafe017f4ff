"""A prior's regions (``face``, ``eyes``, ``lips``, ``mouth_interior``) on a reference that lacks them.

A reference made from a bare mesh has no ``face`` region, so registration fits the whole
head, scalp and neck included (on the samples about 6 mm median error instead of 1 mm).
:func:`transfer_regions` takes the regions from a prior by the same correspondence as
:func:`~facemorph_addon.prior.transfer.transfer_prior` (the prior's mean registered onto
the reference, each reference vertex located on it) without carrying any mode over.
"""

import time
from dataclasses import dataclass

import numpy as np

from .transfer import TransferOptions, carried_regions, prior_correspondence


@dataclass(frozen=True)
class RegionTransfer:
    """The prior's regions on a reference.

    Attributes
    ----------
    regions : dict of str to ndarray of bool, shape (n,)
        The prior's regions the reference lacked, in the reference's vertices.
    matched : ndarray, shape (n,), bool
        Reference vertices located on the prior's surface.
    ignored_landmarks : list of str
        Reference landmarks the prior has no counterpart for.
    seconds : float
    """

    regions: dict
    matched: np.ndarray
    ignored_landmarks: list
    seconds: float


def transfer_regions(prior, reference, units="", regions=None, options=TransferOptions()):
    """The prior's regions that ``reference`` lacks, on its vertices.

    Parameters
    ----------
    prior : FaceModel
        With landmarks and regions, e.g. :func:`~facemorph_addon.prior.load_prior` ``("ict")``.
    reference : Reference
    units : str
        The reference's length unit label (checked against the prior's size).
    regions : dict of str to ndarray of bool (n,), optional
        The reference's own regions: those names are not taken from the prior.
    options : TransferOptions

    Returns
    -------
    RegionTransfer

    Raises
    ------
    TransferError
        As :func:`~facemorph_addon.prior.transfer.transfer_prior`: landmarks that do not
        match, a fit that fails, a size that contradicts ``units``.
    """
    started = time.perf_counter()
    own = regions or {}
    correspondence = prior_correspondence(prior, reference, units, options)
    taken = {name: mask for name, mask in carried_regions(prior, correspondence, own).items()
             if name not in own}
    return RegionTransfer(taken, correspondence.matched, correspondence.ignored_landmarks,
                          time.perf_counter() - started)
