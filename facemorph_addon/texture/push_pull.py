"""Push-pull fill of missing image values (thesis section 4.6, after [GGSC96], [DCOY03]).

*Push*: the known values are averaged down an image pyramid, 2 x 2 blocks at
a time; a coarse texel has a value when any of its four children has one,
and holds their mean. *Pull*: from the coarsest level up, texels without a
value take the bilinear upsampling of the filled coarser level, and a few
Jacobi sweeps of the discrete Laplace equation smooth the upsampling: every
texel that is not fixed becomes the mean of its four neighbours. At the full
resolution the known texels are fixed; at coarser levels only the texels
whose four children are all known are (a partly known block's mean sits off
its centre, and fixing it would bend the fill), the others start from their
mean and relax. This is the thesis's "repeating the push and pull steps with
increasing bottom-scale resolutions": a coarse-to-fine solve of the membrane
(diffusion) equation with the known texels as boundary values, so a linear
ramp is filled with (nearly) the ramp. Known texels are returned unchanged,
bit for bit.

With an approximation (the model texture of the approximation step, 4.3) the
fill is applied to the residual ``image - approximation`` and added back, so
the structure of the approximation survives inside the holes.

Images are (H, W) or (H, W, C) float arrays in any unit; masks are (H, W) bool.
"""

import numpy as np

DEFAULT_SWEEPS = 12
"""Jacobi sweeps of the Laplace equation per pyramid level."""

DENSE_FRACTION = 0.2
"""Above this fraction of free (or unknown) texels a level is relaxed (or upsampled) with
whole-image operations; below it only those texels are computed."""

PYRAMID_DTYPE = np.float32
"""Precision of the pyramid and the sweeps; their rounding (about 1e-7 of the residual) is far
below a 16-bit colour step, and single precision halves the memory traffic."""


def push_pull(image, known, approximation=None, sweeps=DEFAULT_SWEEPS):
    """Fill the unknown texels of ``image`` by push-pull diffusion.

    Parameters
    ----------
    image : array_like, shape (H, W) or (H, W, C)
        Values; only those at ``known`` texels are read (others may be NaN).
    known : array_like of bool, shape (H, W)
        Texels whose value is given.
    approximation : array_like, shape like ``image``, optional
        A complete image whose structure is kept: the residual
        ``image - approximation`` is diffused and added to it.
    sweeps : int
        Jacobi sweeps of the Laplace equation per pyramid level; more give a
        smoother (closer to harmonic) fill.

    Returns
    -------
    ndarray, shape like ``image``, float64
        ``image`` at known texels; the filled values elsewhere. With no known
        texel at all, ``approximation`` (or zeros).
    """
    image = np.asarray(image, dtype=np.float64)
    known = np.asarray(known, dtype=bool)
    if known.shape != image.shape[:2]:
        raise ValueError(f"known must have shape {image.shape[:2]}, got {known.shape}")
    base = np.zeros_like(image) if approximation is None else np.asarray(approximation,
                                                                            dtype=np.float64)
    if base.shape != image.shape:
        raise ValueError(f"approximation must have shape {image.shape}, got {base.shape}")
    channels = image.reshape(image.shape[:2] + (-1,))
    given = _per_channel(known, channels.shape[2])
    residual = np.subtract(channels, base.reshape(channels.shape), where=given,
                           out=np.zeros(channels.shape, dtype=PYRAMID_DTYPE))
    filled = base.reshape(channels.shape) + _fill(residual, known, sweeps)
    np.copyto(filled, channels, where=given)
    return filled.reshape(image.shape)


def _per_channel(mask, channels):
    """A texel mask (H, W) repeated over ``channels``: (H, W, C).

    Ufunc ``where`` and ``copyto`` take several times longer with a broadcast mask.
    """
    return np.repeat(mask[..., None], channels, axis=2)


def _fill(values, known, sweeps):
    """Push-pull fill of ``values`` (H, W, C), zero at unknown texels."""
    if not known.any():
        return np.zeros_like(values)
    levels = _push(values, known)
    coarse_values, coarse_known, _ = levels[-1]
    filled = np.where(coarse_known[..., None], coarse_values,
                      coarse_values[coarse_known].mean(axis=0))
    for level_values, level_known, level_fixed in reversed(levels[:-1]):
        filled = _relax(_pull(filled, level_values, level_known), level_fixed, sweeps)
    return filled


def _pull(coarse, values, known):
    """A level (H, W, C): ``values`` at ``known`` texels, the upsampled ``coarse`` elsewhere."""
    unknown = ~known
    if unknown.mean() > DENSE_FRACTION:
        pulled = _upsample(coarse, known.shape)
        np.copyto(pulled, values, where=_per_channel(known, values.shape[2]))
        return pulled
    rows, columns = np.nonzero(unknown)
    (row, next_row), (column, next_column) = (_coarse_neighbours(rows, coarse.shape[0]),
                                              _coarse_neighbours(columns, coarse.shape[1]))
    near = 0.75 * coarse[row, column] + 0.25 * coarse[next_row, column]
    far = 0.75 * coarse[row, next_column] + 0.25 * coarse[next_row, next_column]
    pulled = values.copy()
    pulled[rows, columns] = 0.75 * near + 0.25 * far
    return pulled


def _coarse_neighbours(index, count):
    """The coarse texel over fine texels ``index`` along an axis, and the next nearest one.

    The sparse form of :func:`_double`: fine texel ``2k`` is 3/4 of coarse
    ``k`` and 1/4 of ``k - 1``, ``2k + 1`` 3/4 of ``k`` and 1/4 of ``k + 1``
    (clamped to ``[0, count)``).
    """
    half = index // 2
    return half, np.clip(np.where(index % 2 == 1, half + 1, half - 1), 0, count - 1)


def _push(values, known):
    """Pyramid ``[(values, known, fixed), ...]`` from full size down to 1 x 1 (or 1 x n).

    ``values`` (H, W, C) are zero at unknown texels, on every level, so block
    sums of ``values`` are sums of the known ones.
    """
    levels = [(values, known, known)]
    while max(known.shape) > 1:
        count = _block_sums(known.astype(np.uint8))
        total = _block_sums(values)
        coarse_known = count > 0
        coarse = np.divide(total, count[..., None], out=np.zeros_like(total),
                           where=coarse_known[..., None])
        levels.append((coarse, coarse_known, count == 4))
        values, known = coarse, coarse_known
    return levels


def _block_sums(values):
    """Sums (ceil(H / 2), ceil(W / 2), ...) of the 2 x 2 blocks of ``values`` (H, W, ...).

    Past odd sizes the blocks are padded with zeros.
    """
    height, width = values.shape[:2]
    if height % 2 or width % 2:
        values = np.pad(values, ((0, height % 2), (0, width % 2)) + ((0, 0),) * (values.ndim - 2))
    return values[0::2, 0::2] + values[1::2, 0::2] + values[0::2, 1::2] + values[1::2, 1::2]


def _upsample(values, shape):
    """Bilinear upsampling of a coarse level (h, w, C) to the finer level ``shape`` (H, W).

    The coarse level covers ``2h x 2w`` fine texels (zero padding past odd
    sizes), so it is doubled along both axes (fine texel ``i`` sits at coarse
    coordinate ``i / 2 - 1/4``, clamped at the border) and cropped.
    """
    doubled = _double(_double(values, 0), 1)
    return doubled[:shape[0], :shape[1]]


def _double(values, axis):
    """Linear interpolation of ``values`` at twice the resolution along ``axis``, edges clamped."""
    count = values.shape[axis]
    before = np.take(values, np.maximum(np.arange(count) - 1, 0), axis=axis)
    after = np.take(values, np.minimum(np.arange(count) + 1, count - 1), axis=axis)
    even, odd = 0.75 * values + 0.25 * before, 0.75 * values + 0.25 * after
    return np.stack([even, odd], axis=axis + 1).reshape(
        values.shape[:axis] + (2 * count,) + values.shape[axis + 1:])


def _relax(values, fixed, sweeps):
    """Jacobi sweeps of the 4-neighbour Laplace equation on the texels not ``fixed``.

    Neighbours past the border are the border texel itself. With few free
    texels only those are updated, through their flat indices, so the cost
    follows the size of the holes; otherwise whole shifted images are used.
    """
    free = ~fixed
    if not free.any():
        return values
    if free.mean() > DENSE_FRACTION:
        return _relax_dense(values, free, sweeps)
    height, width = fixed.shape
    row, column = np.divmod(np.flatnonzero(free), width)
    neighbours = [np.maximum(row - 1, 0) * width + column,
                  np.minimum(row + 1, height - 1) * width + column,
                  row * width + np.maximum(column - 1, 0),
                  row * width + np.minimum(column + 1, width - 1)]
    flat = values.reshape(height * width, -1).copy()
    index = row * width + column
    for _ in range(sweeps):
        flat[index] = 0.25 * (flat[neighbours[0]] + flat[neighbours[1]] + flat[neighbours[2]]
                              + flat[neighbours[3]])
    return flat.reshape(values.shape)


def _relax_dense(values, free, sweeps):
    """:func:`_relax` on whole images (H, W, C): a padded copy is updated in place.

    The one-texel border of the copy repeats the edge texels (refreshed
    after every sweep), so shifted views of it are the four neighbours.
    """
    padded = np.pad(values, ((1, 1), (1, 1), (0, 0)), mode="edge")
    inner = padded[1:-1, 1:-1]
    mean = np.empty_like(values)
    update = _per_channel(free, values.shape[2])
    for _ in range(sweeps):
        np.add(padded[:-2, 1:-1], padded[2:, 1:-1], out=mean)
        mean += padded[1:-1, :-2]
        mean += padded[1:-1, 2:]
        mean *= 0.25
        np.copyto(inner, mean, where=update)
        padded[0], padded[-1] = padded[1], padded[-2]
        padded[:, 0], padded[:, -1] = padded[:, 1], padded[:, -2]
    return inner.copy()
