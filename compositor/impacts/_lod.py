"""Level of detail for splashes: energy-preserving thinning of splashes far below a pixel.

The rule (issue 5 §5). A droplet whose projected radius r (pixels) is well below a pixel adds to
the image an energy proportional to its projected area, pi r^2, times its radiance and the
fraction of the exposure it is visible: its shape is lost in the pixel, only that energy is
seen. Each splash event is therefore kept with probability

    p = clip((r_event / r_min)^2, p_min, 1),

r_event the mean projected radius of the event's droplets at the impact depth and r_min the
threshold, and a kept splash carries weight 1/p (its droplets are drawn with weight 1/p). The
expected energy of every splash, E[w e] = p (1/p) e = e, is unchanged, so the pass's total
energy is preserved in expectation, and its relative fluctuation falls as 1/sqrt(kept splashes).
Splashes whose droplets reach ``r_min`` keep p = 1 and are never touched. The keep decision
uses a uniform variate drawn with the impact (part of its key), so it is the same in every
frame that draws the splash. Crowns follow the same rule with their own threshold
(``CROWN_LOD_RADIUS_PX``, on the fully-grown crown radius).
"""

from __future__ import annotations

import numpy as np


def lod_keep_probability(radius_px: np.ndarray, min_radius_px: float, min_keep_fraction: float) -> np.ndarray:
    """Keep probability p of splash events.

    Parameters
    ----------
    radius_px : (E,) ndarray
        Mean projected droplet radius of each event [px].
    min_radius_px : float
        Radius from which splashes are always kept [px].
    min_keep_fraction : float
        Lower bound p_min of p (bounds the weights 1/p), in (0, 1].

    Returns
    -------
    (E,) float64 in [p_min, 1].
    """
    r = np.asarray(radius_px, np.float64)
    p = np.square(np.where(np.isfinite(r), r, 0.0) / float(min_radius_px))
    return np.clip(p, float(min_keep_fraction), 1.0)


def lod_weights(
    radius_px: np.ndarray, uniform: np.ndarray, min_radius_px: float, min_keep_fraction: float
) -> np.ndarray:
    """Weight of each splash event after thinning: 1/p if kept (``uniform < p``), else 0.

    Parameters
    ----------
    radius_px : (E,) ndarray
        Mean projected droplet radius of each event [px].
    uniform : (E,) ndarray
        The event's own uniform variate in [0, 1) (drawn with the impact).
    min_radius_px, min_keep_fraction : float
        See :func:`lod_keep_probability`.

    Returns
    -------
    (E,) float64
    """
    p = lod_keep_probability(radius_px, min_radius_px, min_keep_fraction)
    return np.where(np.asarray(uniform) < p, 1.0 / p, 0.0)
