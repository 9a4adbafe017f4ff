"""The model prior a registration uses, how strongly its expression part binds, and what a
result records about it.

A face model's expression part (thesis 2.1.1) is a prior like its identity part: its
coefficients have a Gaussian prior ``N(0, sigma^2 I)`` in the model's own standard
deviations. ``sigma`` (:attr:`~.options.RegistrationOptions.expression_sigma`) is 1 for the
model as built; below 1 the scan must show more before the model follows it, and 0 leaves
the expression part out (the identity-only prior). A generic expression prior is not free
on expressions it does not contain: the fit explains them with a wrong mixture of its own
expressions, which the later stages are then pulled towards. :func:`prior_use` records per
scan which prior was used (none, identity only, identity and expression; the model's file),
how far the expression coefficients went and whether the fallback
(:mod:`~.pipeline`'s model fit) left the expression part out.
"""

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

NO_MODEL, IDENTITY, IDENTITY_EXPRESSION = "none", "identity", "identity+expression"
"""The kinds of prior a registration can use."""


@dataclass(frozen=True)
class PriorUse:
    """What one registration's model fit used and where it ended.

    Attributes
    ----------
    kind : str
        :data:`NO_MODEL`, :data:`IDENTITY` or :data:`IDENTITY_EXPRESSION`.
    model : str
        The model's file name ("" without a model, "(in memory)" for one made in memory).
    identity_components, expression_components : int
        Components of the basis that was fit (expression 0 for the identity-only prior).
    expression_sigma : float
        The expression prior's standard deviation, in the model's own standard deviations.
    expression_max_sigma : float
        Largest ``|c_j|`` of the fitted expression coefficients in the model's own
        standard deviations (0 without an expression part; with the fallback, of the
        expression fit the scan overruled).
    expression_mahalanobis : float
        ``|c|`` of the same coefficients, the Mahalanobis norm under the model's
        ``N(0, I)`` (about ``sqrt(k)`` for a typical draw of ``k`` components).
    fallback : bool
        The expression part was offered but left out because the scan overruled it.
    reason : str
        Why the fallback fired ("" when it did not).
    surface_share, landmark_share : float or None
        The fallback's evidence (:func:`expression_gain`): the share of what the identity
        part leaves of the scan's surface, and of its distances to the placed landmarks,
        that the expression part explains; None where it was not measured (no fallback
        test, no placed landmarks).
    """

    kind: str
    model: str = ""
    identity_components: int = 0
    expression_components: int = 0
    expression_sigma: float = 0.0
    expression_max_sigma: float = 0.0
    expression_mahalanobis: float = 0.0
    fallback: bool = False
    reason: str = ""
    surface_share: float = None
    landmark_share: float = None

    def record(self):
        """The fields as a JSON-ready dict (a batch summary's ``prior``)."""
        return asdict(self)

    def text(self):
        """One line for a report, e.g. ``identity+expression prior (ict_face_prior.npz): ...``."""
        if self.kind == NO_MODEL:
            return "no model prior"
        line = f"{self.kind} prior ({self.model}, {self.identity_components} identity"
        line += (f", {self.expression_components} expression components)"
                 if self.expression_components else " components)")
        if self.expression_components or self.fallback:
            line += (f"; expression coefficients at most {self.expression_max_sigma:.2g} sigma, "
                     f"Mahalanobis norm {self.expression_mahalanobis:.2g}")
        if self.fallback:
            return line + f"; expression fallback: {self.reason}"
        if self.surface_share is None:
            return line
        evidence = [f"{self.surface_share:.0%} of the surface"] + (
            [] if self.landmark_share is None else [f"{self.landmark_share:.0%} of the placed landmarks"])
        return line + f"; expression part kept: of what the identity part leaves it explains {', '.join(evidence)}"


def model_name(model):
    """The file name of ``model`` for :attr:`PriorUse.model` ("" for None)."""
    if model is None:
        return ""
    return Path(model.source).name if model.source else "(in memory)"


def prior_use(model, identity_components, expression_coefficients, expression_sigma, reason="",
              shares=(float("nan"), float("nan"))):
    """The :class:`PriorUse` of a model fit.

    Parameters
    ----------
    model : FaceModel or None
        The model offered (None: no model, or the model fit skipped).
    identity_components : int
    expression_coefficients : array_like, shape (e,)
        Fitted coefficients of the expression basis, in its own units (the model's
        standard deviations divided by ``expression_sigma``); empty for the identity-only
        prior. With ``reason``, those of the expression fit the scan overruled.
    expression_sigma : float
    reason : str
        Why the expression part was left out by the fallback ("": it was not).
    shares : (float, float)
        The fallback test's ``(surface, landmarks)`` shares (:func:`expression_gain`; NaN
        where not measured).

    Returns
    -------
    PriorUse
    """
    if model is None:
        return PriorUse(NO_MODEL)
    coefficients = np.asarray(expression_coefficients, dtype=np.float64) * expression_sigma
    extent = ((float(np.abs(coefficients).max()), float(np.linalg.norm(coefficients)))
              if len(coefficients) else (0.0, 0.0))
    kept = len(coefficients) > 0 and not reason
    return PriorUse(IDENTITY_EXPRESSION if kept else IDENTITY, model_name(model), identity_components,
                    len(coefficients) if kept else 0, float(expression_sigma) if kept else 0.0,
                    *extent, fallback=bool(reason), reason=reason,
                    **{name: float(share) if np.isfinite(share) else None
                       for name, share in zip(("surface_share", "landmark_share"), shares)})


def explained_share(residual, identity_residual):
    """``1 - residual^2 / identity_residual^2``: the share of the identity-only fit's squared
    residual (an RMS) that the expression part explains (NaN when either is missing or the
    identity-only fit leaves nothing)."""
    if not (np.isfinite(residual) and np.isfinite(identity_residual)) or identity_residual <= 0:
        return float("nan")
    return 1.0 - (residual / identity_residual) ** 2


def expression_gain(fit, identity_fit, placed=None):
    """What the expression part of ``fit`` explains that the identity-only ``identity_fit``
    leaves (two :class:`~facemorph_addon.registration.model_fit.ModelFit`): the shares
    (:func:`explained_share`) of the scan's surface residual and of the distances of the
    landmarks ``placed`` (bool (L,), those the user placed; all by default),
    ``(surface, landmarks)``."""
    return (explained_share(fit.rms, identity_fit.rms),
            explained_share(fit.landmark_rms(placed), identity_fit.landmark_rms(placed)))


def overruled(fit, identity_fit, min_gain, min_landmark_gain, placed=None):
    """Why the scan overrules the expression part of ``fit``, or "" when it does not.

    An expression the model contains leaves little of the scan unexplained once the
    expression part is fit: much of what the identity part alone could not explain goes,
    of the surface or of the landmarks (an open jaw, pulled mouth corners, raised brows move
    them). An expression or a face outside the model is matched only in part, by a mixture
    of the model's own expressions that moves the face in ways the scan does not (the later
    stages are pulled towards it, and along the skin, where no residual sees it): the
    expression part is left out unless it explains at least ``min_gain`` of the
    identity-only fit's squared surface residual or ``min_landmark_gain`` of its squared
    distances to the landmarks ``placed`` (bool (L,); all by default) (:func:`expression_gain`).
    Only landmarks the user placed (clicked, or read from their file) are evidence: detected
    ones come from a detector's own model fit, which an expression part reproduces whether
    or not the scan shows that expression. A neutral face the identity part explains leaves
    nothing to gain either, and is then registered with the identity part, as it would be
    anyway.
    """
    surface, landmarks = expression_gain(fit, identity_fit, placed)
    if not np.isfinite(surface) and not np.isfinite(landmarks):
        return ""
    if surface >= min_gain or landmarks >= min_landmark_gain:
        return ""
    counted = len(fit.landmark_distances) if placed is None else int(np.count_nonzero(placed))
    if np.isfinite(landmarks):
        landmark_text = (f" and {max(landmarks, 0.0):.0%} of its distances to the {counted} placed "
                         f"landmarks (RMS {identity_fit.landmark_rms(placed):.3g} -> "
                         f"{fit.landmark_rms(placed):.3g}); need {min_gain:.0%} of the surface or "
                         f"{min_landmark_gain:.0%} of the landmarks")
    else:
        detected = len(fit.landmark_distances) - counted
        landmark_text = ((f" ({detected} detected landmarks do not count)" if detected else "")
                         + f"; need {min_gain:.0%} of the surface")
    return (f"the expression part explains {max(surface, 0.0):.0%} of what the identity part leaves "
            f"of the scan's surface (RMS {identity_fit.rms:.3g} -> {fit.rms:.3g}){landmark_text}: "
            f"the scan's expression is outside the model")
