"""Spread of an apple's feature-point depths: SD, LP (paper 001), CoV, PA (paper 000).

All four describe how well the depths of one apple's feature points agree (a self-consistency
figure, not an error against truth). With ``D_i`` the ``n`` depths and ``D'`` their mean:

- ``SD = sqrt(sum((D_i - D')**2) / n)``, metres: paper 001 Eq. 13 (population SD, divides by n).
- ``LP = 1 - (D_max - D') / D'``: paper 001 Eq. 14.
- ``CoV = S / D'`` with ``S`` the SD above: paper 000 Eq. 10 (and paper 002).
- ``PA = 1 - max(D_max - D', D' - D_min) / D'``: paper 000 Eq. 11. The printed equation reads
  ``(1 - max(Pzmax - mean, Pzmin - mean)) / mean``, which is garbled twice: ``Pzmin - mean`` is
  never positive (so the max would ignore the near side) and ``1 - ...`` must be outside the
  fraction for PA to be a ratio near 1 like LP. We read it as the worst one-sided deviation
  relative to the mean, which reduces to LP when the far side deviates most.

Example (paper 001's two-point apple): depths 1.1710 m and 1.2226 m give mean 1.1968 m,
SD 0.0258 m and LP = 1 - 0.0258 / 1.1968 = 0.9784.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fruitloc.errors import expect


@dataclass(frozen=True)
class DepthSpread:
    """Spread figures of one apple's feature-point depths (see module docstring)."""

    mean_m: float
    sd_m: float
    lp: float
    cov: float
    pa: float
    n: int


def _depths(depths_m: object) -> np.ndarray:
    d = np.asarray(depths_m, np.float64).reshape(-1)
    expect(d.size >= 1, "at least one depth", "none")
    expect(bool(np.isfinite(d).all() and (d > 0).all()), "finite depths > 0 m", d.tolist())
    return d


def depth_sd(depths_m: np.ndarray) -> float:
    """Population standard deviation of the depths, metres (paper 001 Eq. 13)."""
    return float(np.std(_depths(depths_m)))


def localization_precision(depths_m: np.ndarray) -> float:
    """LP = 1 - (D_max - D') / D' (paper 001 Eq. 14); 1 when all depths agree."""
    d = _depths(depths_m)
    mean = d.mean()
    return float(1.0 - (d.max() - mean) / mean)


def coefficient_of_variation(depths_m: np.ndarray) -> float:
    """CoV = SD / mean depth (paper 000 Eq. 10); 0 when all depths agree."""
    d = _depths(depths_m)
    return float(np.std(d) / d.mean())


def positioning_accuracy(depths_m: np.ndarray) -> float:
    """PA = 1 - max(D_max - D', D' - D_min) / D' (paper 000 Eq. 11, as read in the module doc)."""
    d = _depths(depths_m)
    mean = d.mean()
    return float(1.0 - max(d.max() - mean, mean - d.min()) / mean)


def depth_spread(depths_m: np.ndarray) -> DepthSpread:
    """All four figures at once.

    Parameters
    ----------
    depths_m : array_like of shape (n,), metres, n >= 1, every depth finite and > 0.

    >>> s = depth_spread([1.1710, 1.2226])
    >>> round(s.mean_m, 4), round(s.sd_m, 4), round(s.lp, 4)
    (1.1968, 0.0258, 0.9784)
    """
    d = _depths(depths_m)
    mean, sd, lp, cov, pa = (float(v) for v in depth_spreads(d[None])[0])
    return DepthSpread(mean_m=mean, sd_m=sd, lp=lp, cov=cov, pa=pa, n=int(d.size))


def depth_spreads(depths_m: np.ndarray) -> np.ndarray:
    """:func:`depth_spread` of each row of ``depths_m`` (P, n) at once (every depth finite and
    > 0, not checked here): (P, 5), the columns ``mean_m, sd_m, lp, cov, pa``."""
    d = np.asarray(depths_m, np.float64)
    mean, sd = d.mean(axis=1), d.std(axis=1)
    d_max, d_min = d.max(axis=1), d.min(axis=1)
    return np.column_stack([mean, sd, 1.0 - (d_max - mean) / mean, sd / mean,
                            1.0 - np.maximum(d_max - mean, mean - d_min) / mean])
