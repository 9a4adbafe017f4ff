"""Face priors: the generic model bundled with the add-on and its transfer onto any reference.

A prior is an ordinary face model file (:mod:`facemorph_addon.models.model_file`) with
landmarks, regions and named expressions. :func:`build_ict_prior` derives the
generic one from ICT-FaceKit (the ``make-prior`` command writes it into
``prior/data/`` with :func:`make_ict_prior`), :func:`load_prior` reads a bundled
prior by name (``"ict"``) or any model file, :func:`prior_reference` is the
reference head it defines, and :func:`transfer_prior` carries its identity
modes and expressions onto a user's own reference mesh of any topology;
:func:`transfer_regions` gives a reference only the prior's regions (``face``, ``eyes`` ...).
"""

from .bundled import BUNDLED_PRIORS, load_prior, prior_path, prior_reference
from .ict_prior import (IDENTITY_VARIANCE_FRACTION, MULTIPIE_NAMES, build_ict_prior,
                        make_ict_prior, prior_regions)
from .regions import RegionTransfer, transfer_regions
from .transfer import PriorTransfer, TransferError, TransferOptions, transfer_prior

__all__ = ["BUNDLED_PRIORS", "IDENTITY_VARIANCE_FRACTION", "MULTIPIE_NAMES", "PriorTransfer",
           "RegionTransfer", "TransferError", "TransferOptions", "build_ict_prior", "load_prior", "make_ict_prior",
           "prior_path", "prior_reference", "prior_regions", "transfer_prior",
           "transfer_regions"]
