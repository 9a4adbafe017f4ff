"""3D face recognition across expressions, thesis section 5.1 (tables 5.1, 5.2).

A *gallery* holds one feature vector per person (their neutral face); each
*probe* (the same persons with expressions) is assigned to the nearest
gallery entry. Features are

- ``"shape"``: the registered shape vectors themselves (L2 in data units);
- ``"identity"``: identity coefficients of an identity-only PPCA model
  (eq. 2.7);
- ``"identity+expression"``: identity coefficients of the combined identity +
  expression model (section 2.1.2), the expression coefficients discarded;

compared with the L2 norm or the angle ``arccos(cos)`` between the vectors
(radians; [BV03]). Results are the rank-1 rate, the cumulative match
characteristic (CMC) and the average distances of a probe to its own and to
the other persons' gallery entries (table 5.2).

:func:`sweep_identity_components` repeats the identification for several
``k_id``, coupling ``sigma2`` and ``k_xp`` as in section 2.1.1;
:func:`leave_one_out` compares the linear expression model with the bilinear
one of :mod:`~facemorph_addon.models.bilinear` when the expression model is trained on
the probe persons themselves (one person left out at a time).

Expression removal (fig. 5.3) and transfer are
:func:`~facemorph_addon.models.expression.expression_free` and
:func:`~facemorph_addon.models.expression.transfer_expression`;
:func:`neutralize` only chains inference and removal for many faces.
"""

from dataclasses import dataclass, replace

import numpy as np

from ..models.bilinear import BilinearModel, fit_bilinear, infer_bilinear
from ..models.expression import combined_infer, expression_deltas, expression_free
from ..models.ppca import PPCAModel, assemble, check_examples, decompose, infer, select_components
from ..words import listed_names

NORMS = ("l2", "angle")
"""Distances between feature vectors: Euclidean, and angle in radians."""

FEATURES = ("shape", "identity", "identity+expression")


def _check_norm(norm):
    if norm not in NORMS:
        raise ValueError(f"norm must be one of {NORMS}, got {norm!r}")


def _check_features(features, name):
    """(count, k) float64 finite features, count >= 1, k >= 1."""
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 2 or features.shape[0] == 0 or features.shape[1] == 0:
        raise ValueError(f"{name} must have shape (count, k) with count, k >= 1, "
                         f"got {features.shape}")
    if not np.isfinite(features).all():
        raise ValueError(f"{name} have NaN or infinite values")
    return features


def _check_names(names, count, name, unique=False):
    names = [str(item) for item in names]
    if len(names) != count:
        raise ValueError(f"{len(names)} {name} for {count} feature vectors")
    if unique and len(set(names)) != len(names):
        duplicated = sorted({item for item in names if names.count(item) > 1})
        raise ValueError(f"{name} must be unique (one gallery entry per person); "
                         f"duplicated: {duplicated}")
    return names


def pairwise_distances(probes, gallery, norm="l2"):
    """Distances between every probe and every gallery feature vector.

    Parameters
    ----------
    probes : array_like, shape (b, k)
    gallery : array_like, shape (g, k)
    norm : {"l2", "angle"}
        ``"l2"``: Euclidean distance, in the features' units; ``"angle"``:
        ``arccos`` of the cosine between the vectors, radians in [0, pi].

    Returns
    -------
    ndarray, shape (b, g)
    """
    _check_norm(norm)
    probes, gallery = _check_features(probes, "probes"), _check_features(gallery, "gallery")
    if probes.shape[1] != gallery.shape[1]:
        raise ValueError(f"probes have length {probes.shape[1]}, gallery {gallery.shape[1]}")
    if norm == "l2":
        squared = (np.sum(probes ** 2, axis=1)[:, None] + np.sum(gallery ** 2, axis=1)[None]
                   - 2.0 * probes @ gallery.T)
        return np.sqrt(np.clip(squared, 0.0, None))
    return np.arccos(np.clip(_unit(probes, "probes") @ _unit(gallery, "gallery").T, -1.0, 1.0))


def _unit(features, name):
    lengths = np.linalg.norm(features, axis=1, keepdims=True)
    if (lengths == 0).any():
        raise ValueError(f"{name}: the angle is undefined for a zero feature vector "
                         f"(rows {np.flatnonzero(lengths[:, 0] == 0).tolist()})")
    return features / lengths


@dataclass(frozen=True)
class Identification:
    """Probes matched against a gallery.

    Attributes
    ----------
    distances : ndarray, shape (b, g)
        Probe-to-gallery distances (units of the norm).
    probe_names : list of str, length b
        The true person of each probe.
    gallery_names : list of str, length g
    ranks : ndarray of int, shape (b,)
        1-based rank of the probe's own gallery entry among all entries,
        sorted by distance; ties count against the probe (an equally close
        other person ranks first).
    """

    distances: np.ndarray
    probe_names: list
    gallery_names: list
    ranks: np.ndarray

    @property
    def predicted(self):
        """Name of the nearest gallery entry of each probe, list of length b."""
        return [self.gallery_names[i] for i in np.argmin(self.distances, axis=1)]

    @property
    def rank1(self):
        """Fraction of probes whose own gallery entry is the nearest, in [0, 1]."""
        return float(np.mean(self.ranks == 1))

    def cmc(self):
        """Cumulative match characteristic, see :func:`cmc_curve`; shape (g,)."""
        return cmc_curve(self.ranks, len(self.gallery_names))

    def average_distances(self):
        """Mean distance to the own and to the other gallery entries (table 5.2).

        Returns
        -------
        same : float
            Mean over probes of the distance to the probe's own gallery entry.
        other : float
            Mean over probes and the other ``g - 1`` entries (NaN when g = 1).
        """
        own = _own_mask(self.probe_names, self.gallery_names)
        other = self.distances[~own] if self.distances.shape[1] > 1 else np.array([np.nan])
        return float(np.mean(self.distances[own])), float(np.mean(other))


def _own_mask(probe_names, gallery_names):
    """Bool (b, g): entry (i, j) is True where gallery entry j is probe i's person."""
    index = {name: j for j, name in enumerate(gallery_names)}
    mask = np.zeros((len(probe_names), len(gallery_names)), dtype=bool)
    mask[np.arange(len(probe_names)), [index[name] for name in probe_names]] = True
    return mask


def identify(probes, probe_names, gallery, gallery_names, norm="l2"):
    """Nearest-neighbour identification of probes against a gallery.

    Parameters
    ----------
    probes : array_like, shape (b, k)
        Probe feature vectors.
    probe_names : sequence of str, length b
        True person of each probe; each must be in the gallery.
    gallery : array_like, shape (g, k)
        One feature vector per person.
    gallery_names : sequence of str, length g
        Unique person names.
    norm : {"l2", "angle"}

    Returns
    -------
    Identification
    """
    distances = pairwise_distances(probes, gallery, norm)
    return identification_from_distances(distances, probe_names, gallery_names)


def identification_from_distances(distances, probe_names, gallery_names):
    """:class:`Identification` from a precomputed (b, g) distance matrix."""
    distances = _check_features(distances, "distances")
    gallery_names = _check_names(gallery_names, distances.shape[1], "gallery names", unique=True)
    probe_names = _check_names(probe_names, distances.shape[0], "probe names")
    missing = sorted(set(probe_names) - set(gallery_names))
    if missing:
        raise ValueError(f"probes of persons not in the gallery: {listed_names(missing)}")
    own = _own_mask(probe_names, gallery_names)
    true_distance = distances[own][:, None]
    ranks = 1 + np.sum((distances <= true_distance) & ~own, axis=1)
    return Identification(distances, probe_names, gallery_names, ranks)


def cmc_curve(ranks, gallery_size):
    """Cumulative match characteristic.

    Parameters
    ----------
    ranks : array_like of int, shape (b,)
        1-based rank of each probe's true match.
    gallery_size : int
        Number ``g`` of gallery entries.

    Returns
    -------
    ndarray, shape (g,)
        Entry ``r - 1`` is the fraction of probes identified within rank ``r``;
        non-decreasing, 1 at ``r = g``.
    """
    ranks = np.asarray(ranks)
    if ranks.ndim != 1 or len(ranks) == 0:
        raise ValueError(f"ranks must be a non-empty 1-D array, got shape {ranks.shape}")
    if ranks.min() < 1 or ranks.max() > gallery_size:
        raise ValueError(f"ranks must be in 1 .. {gallery_size}")
    counts = np.bincount(ranks, minlength=gallery_size + 1)[1:]
    return np.cumsum(counts) / len(ranks)


def shape_features(shapes):
    """Shape vectors (b, 3n) from shapes (b, n, 3) or (b, 3n), in data units."""
    shapes = np.asarray(shapes, dtype=np.float64)
    if shapes.ndim == 3:
        shapes = shapes.reshape(len(shapes), -1)
    return _check_features(shapes, "shapes")


def identity_features(identity, shapes):
    """Identity coefficients (b, k_id) of shapes under an identity-only model (eq. 2.7).

    Parameters
    ----------
    identity : PPCAModel
    shapes : array_like, shape (b, n, 3) or (b, 3n)
    """
    return np.atleast_2d(infer(identity, shape_features(shapes)))


def combined_identity_features(identity, expression, shapes):
    """Identity coefficients (b, k_id) under the combined model; expression coefficients dropped.

    Parameters
    ----------
    identity, expression : PPCAModel
    shapes : array_like, shape (b, n, 3) or (b, 3n)
    """
    fit = combined_infer(identity, expression, shape_features(shapes))
    return np.atleast_2d(fit.identity_coefficients)


def neutralize(identity, expression, shapes):
    """Expression-free reconstructions (b, 3n) of faces (thesis fig. 5.3).

    The faces are decomposed with the combined model and rebuilt with the
    expression coefficients set to zero (``mean_id + C_id a_id``).
    """
    fit = combined_infer(identity, expression, shape_features(shapes))
    return np.atleast_2d(expression_free(identity, fit))


@dataclass(frozen=True)
class TrainingSpectra:
    """Decompositions of the identity and expression training sets, for any ``k_id``.

    Build with :func:`training_spectra`; :meth:`models` assembles the models.

    Attributes
    ----------
    neutrals : ndarray, shape (m, d)
        Identity training set (neutral faces).
    identity : SampleDecomposition
    deltas : ndarray, shape (q, d) or None
        Expression displacements (expression minus the person's neutral).
    expression : SampleDecomposition or None
    """

    neutrals: np.ndarray
    identity: object
    deltas: np.ndarray = None
    expression: object = None

    @property
    def max_identity_components(self):
        """Largest ``k_id``: the number of non-zero eigenvalues of the identity set."""
        return len(self.identity.spectrum)

    def models(self, n_identity, with_expression=True):
        """Identity model with ``n_identity`` components and the coupled expression model.

        ``k_xp`` is the count whose expression noise variance (eq. 2.5) is
        closest to the identity model's ``sigma2`` (section 2.1.1).

        Returns
        -------
        identity : PPCAModel
        expression : PPCAModel or None
            None without expression data or when ``with_expression`` is False.
        """
        n_identity = select_components(self.identity.spectrum, self.identity.dim, int(n_identity))
        identity = assemble(self.neutrals, self.identity, n_identity)
        if not with_expression or self.deltas is None:
            return identity, None
        k_xp = select_components(self.expression.spectrum, self.expression.dim,
                                 target_sigma2=identity.sigma2)
        return identity, assemble(self.deltas, self.expression, k_xp)


def training_spectra(neutrals, expressions=None, expression_neutrals=None, persons=None):
    """Decompose the identity (and expression) training sets once.

    Parameters
    ----------
    neutrals : array_like, shape (m, n, 3) or (m, 3n)
        Neutral faces of the identity training set (D1).
    expressions : array_like, shape (q, n, 3) or (q, 3n), optional
        Expression faces of the expression training set (D2).
    expression_neutrals : array_like, shape (p, n, 3) or (p, 3n), optional
        Neutral face of each person of the expression set.
    persons : array_like of int, shape (q,), optional
        Index into ``expression_neutrals`` of each expression's person.

    Returns
    -------
    TrainingSpectra
    """
    neutrals = check_examples(shape_features(neutrals), "neutrals")
    if expressions is None:
        return TrainingSpectra(neutrals, decompose(neutrals))
    if expression_neutrals is None or persons is None:
        raise ValueError("expressions need expression_neutrals and persons")
    deltas = expression_deltas(shape_features(expressions), shape_features(expression_neutrals),
                               persons)
    if deltas.shape[1] != neutrals.shape[1]:
        raise ValueError(f"expressions have length {deltas.shape[1]}, neutrals {neutrals.shape[1]}")
    return TrainingSpectra(neutrals, decompose(neutrals), deltas, decompose(deltas))


@dataclass(frozen=True)
class RecognitionScore:
    """One row of table 5.1 / 5.2.

    Attributes
    ----------
    features : str
        One of :data:`FEATURES`.
    n_identity, n_expression : int or None
        ``k_id`` and ``k_xp`` (None for shape vectors; ``k_xp = 0`` identity-only).
    sigma : float or None
        Noise standard deviation ``sqrt(sigma2)`` of the model, data units.
    norm : str
    rank1 : float
        Identification rate in [0, 1].
    mean_same, mean_other : float
        Average distance of a probe to its own / to the other gallery entries.
    cmc : ndarray, shape (g,)
    """

    features: str
    n_identity: object
    n_expression: object
    sigma: object
    norm: str
    rank1: float
    mean_same: float
    mean_other: float
    cmc: np.ndarray


def score(identification, features, norm, identity=None, expression=None):
    """:class:`RecognitionScore` of an identification with the models that made the features."""
    same, other = identification.average_distances()
    n_identity = None if identity is None else identity.n_components
    n_expression = (None if identity is None
                    else 0 if expression is None else expression.n_components)
    sigma = None if identity is None else float(np.sqrt(identity.sigma2))
    return RecognitionScore(features, n_identity, n_expression, sigma, norm,
                            identification.rank1, same, other, identification.cmc())


def model_features(shapes, identity=None, expression=None):
    """Features of shapes: the shape vectors, or identity coefficients of the given model(s)."""
    if identity is None:
        return shape_features(shapes)
    if expression is None:
        return identity_features(identity, shapes)
    return combined_identity_features(identity, expression, shapes)


def evaluate(gallery, gallery_names, probes, probe_names, identity=None, expression=None,
             norms=NORMS):
    """Identify probes with the features of one model, for each norm.

    Parameters
    ----------
    gallery : array_like, shape (g, n, 3) or (g, 3n)
        Gallery faces, one per person.
    gallery_names : sequence of str, length g
    probes : array_like, shape (b, n, 3) or (b, 3n)
    probe_names : sequence of str, length b
    identity : PPCAModel, optional
        Without it the shape vectors are compared directly.
    expression : PPCAModel, optional
        With ``identity``: use the combined model's identity coefficients.
    norms : sequence of str

    Returns
    -------
    list of RecognitionScore
        One per norm.
    """
    kind = FEATURES[0 if identity is None else 1 if expression is None else 2]
    gallery_features = model_features(gallery, identity, expression)
    probe_features = model_features(probes, identity, expression)
    return [score(identify(probe_features, probe_names, gallery_features, gallery_names, norm),
                  kind, norm, identity, expression) for norm in norms]


def sweep_identity_components(spectra, n_identity_values, gallery, gallery_names, probes,
                              probe_names, combined=True, norms=NORMS):
    """Identification rates for several ``k_id`` (thesis fig. 5.1 and 5.2).

    For each ``k_id`` the identity model gets the eq. 2.5 noise variance of
    the discarded components and, if ``combined``, the expression model the
    ``k_xp`` matching it (section 2.1.1).

    Parameters
    ----------
    spectra : TrainingSpectra
    n_identity_values : sequence of int
        Values of ``k_id``, each in 0 .. ``spectra.max_identity_components``.
    gallery, gallery_names, probes, probe_names
        See :func:`evaluate`.
    combined : bool
        Combined identity + expression model (fig. 5.1) or identity-only (fig. 5.2).
    norms : sequence of str

    Returns
    -------
    list of RecognitionScore
        ``len(n_identity_values) * len(norms)`` rows, by ``k_id`` then norm.
    """
    if combined and spectra.deltas is None:
        raise ValueError("the combined sweep needs expression training data")
    rows = []
    for n_identity in n_identity_values:
        identity, expression = spectra.models(n_identity, with_expression=combined)
        rows += evaluate(gallery, gallery_names, probes, probe_names, identity, expression, norms)
    return rows


def _reduced_identity(identity, columns):
    """The identity model in an orthonormal basis ``Q`` of ``span([C_id, columns])``.

    For vectors ``s`` with ``s - mean_id`` in that span, ``Q^T (s - mean_id)``
    keeps every inner product, so least-squares fits and posterior inference
    of in-span models give the same coefficients in ``Q``'s coordinates
    (dimension ``k_id + columns``) at a fraction of the cost.

    Parameters
    ----------
    identity : PPCAModel
    columns : ndarray, shape (d, c)

    Returns
    -------
    reduced : PPCAModel
        Mean zero, components ``Q^T C_id``, same ``sigma2`` and spectrum.
    basis : ndarray, shape (d, r)
        ``Q``.
    """
    basis, _ = np.linalg.qr(np.hstack([identity.components, columns]))
    reduced = PPCAModel(mean=np.zeros(basis.shape[1]), components=basis.T @ identity.components,
                        sigma2=identity.sigma2, variances=identity.variances,
                        spectrum=identity.spectrum)
    return reduced, basis


def bilinear_identity_features(model, shapes, max_iterations=100):
    """Identity coefficients (b, k_id) of shapes under a bilinear model (ALS inference).

    Every model face lies in ``mean_id + span([C_id, T])``: the inference runs
    in that span (see :func:`_reduced_identity`), with the same result as
    :func:`~facemorph_addon.models.bilinear.infer_bilinear` on the full vectors.

    Parameters
    ----------
    model : BilinearModel
    shapes : array_like, shape (b, n, 3) or (b, 3n)
    max_iterations : int
        Alternating least-squares sweeps per face.
    """
    tensor = model.tensor
    reduced, basis = _reduced_identity(model.identity, tensor.reshape(len(tensor), -1))
    projected_model = BilinearModel(reduced, np.tensordot(basis.T, tensor, axes=1),
                                    model.training_expression_coefficients)
    return _bilinear_coefficients(projected_model,
                                  (shape_features(shapes) - model.identity.mean) @ basis,
                                  max_iterations)


def _bilinear_coefficients(model, shapes, max_iterations):
    return np.stack([infer_bilinear(model, shape, max_iterations=max_iterations)
                     .identity_coefficients for shape in shapes])


def _linear_fold(identity, neutrals, expressions, train, dim):
    """Features function of the combined linear model trained on persons ``train``.

    ``dim`` is the length of the original shape vectors, which sets the
    eq. 2.5 noise variance (and so ``k_xp``) when the data are reduced.
    """
    p, e, d = expressions.shape
    persons = np.repeat(np.arange(len(train)), e)
    deltas = expression_deltas(expressions[train].reshape(-1, d), neutrals[train], persons)
    decomposition = replace(decompose(deltas), dim=dim)
    k_xp = select_components(decomposition.spectrum, dim, target_sigma2=identity.sigma2)
    expression = assemble(deltas, decomposition, k_xp)
    return lambda shapes: combined_identity_features(identity, expression, shapes)


def _bilinear_fold(identity, neutrals, expressions, train, n_identity_modes, n_components,
                   max_iterations):
    """Features function of the bilinear model trained on persons ``train``."""
    model = fit_bilinear(identity, neutrals[train], expressions[train],
                         n_identity_modes=n_identity_modes, n_components=n_components)
    return lambda shapes: _bilinear_coefficients(model, shapes, max_iterations)


def _check_grid(expressions, neutral_shape):
    """Expressions as a (p, e, d) grid matching neutrals of shape (p, d)."""
    expressions = np.asarray(expressions, dtype=np.float64)
    if expressions.ndim == 4:
        expressions = expressions.reshape(expressions.shape[0], expressions.shape[1], -1)
    p, d = neutral_shape
    if expressions.ndim != 3 or expressions.shape[0] != p or expressions.shape[2] != d:
        raise ValueError(f"expressions must have shape ({p}, e, {d}) or ({p}, e, {d // 3}, 3), "
                         f"got {np.shape(expressions)}")
    if expressions.shape[1] == 0 or not np.isfinite(expressions).all():
        raise ValueError("expressions must be finite with at least one per person")
    return expressions


def leave_one_out(identity, neutrals, expressions, names, kind="bilinear", norm="angle",
                  n_identity_modes=None, n_components=None, max_iterations=100):
    """Leave-one-person-out identification with an expression model trained on the others.

    For each person the expression model (linear, section 2.1.1, or bilinear,
    section 5.1) is trained on the other persons' complete expression grids;
    that person's expressions are the probes and every person's neutral,
    projected with the same model, the gallery. The identity model is fixed.

    Parameters
    ----------
    identity : PPCAModel
        Identity model (trained on other persons, D1).
    neutrals : array_like, shape (p, n, 3) or (p, 3n)
        Neutral face of each person (the gallery).
    expressions : array_like, shape (p, e, n, 3) or (p, e, 3n)
        ``expressions[i, j]``: person ``i`` with expression ``j``.
    names : sequence of str, length p
        Unique person names.
    kind : {"bilinear", "linear"}
    norm : {"l2", "angle"}
    n_identity_modes, n_components : int, optional
        Bilinear ``j`` and ``k_xp`` (see :func:`~facemorph_addon.models.bilinear.fit_bilinear`);
        the linear model couples ``k_xp`` to ``sigma2`` instead.
    max_iterations : int
        Bilinear ALS sweeps per face.

    Returns
    -------
    Identification
        Probes ordered by person, then expression.
    """
    _check_norm(norm)
    if kind not in ("bilinear", "linear"):
        raise ValueError(f"kind must be 'bilinear' or 'linear', got {kind!r}")
    neutrals = shape_features(neutrals)
    expressions = _check_grid(expressions, neutrals.shape)
    p = len(neutrals)
    names = _check_names(names, p, "names", unique=True)
    if p < 3:
        raise ValueError(f"leave-one-out needs at least 3 persons, got {p}")
    e, d = expressions.shape[1:]
    data = np.vstack([neutrals, expressions.reshape(-1, d)]) - identity.mean
    reduced, basis = _reduced_identity(identity, data.T)
    neutrals, expressions = data[:p] @ basis, (data[p:] @ basis).reshape(p, e, -1)
    rows = []
    for person in range(p):
        train = np.delete(np.arange(p), person)
        if kind == "linear":
            features = _linear_fold(reduced, neutrals, expressions, train, d)
        else:
            features = _bilinear_fold(reduced, neutrals, expressions, train, n_identity_modes,
                                      n_components, max_iterations)
        projected = features(np.vstack([expressions[person], neutrals]))
        n_probes = expressions.shape[1]
        rows.append(pairwise_distances(projected[:n_probes], projected[n_probes:], norm))
    probe_names = [name for name in names for _ in range(expressions.shape[1])]
    return identification_from_distances(np.vstack(rows), probe_names, names)
