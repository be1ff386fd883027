"""The EGSR07 polynomial surfaces over inclination alpha and azimuth phi (docs/design.md §5).

Terms in the paper's order ``(1, a, p, a p, a^2, p^2, a^2 p, p^2 a, a^3, p^3)`` with
alpha (a) and phi (p) in degrees; a 2nd-order surface uses the first 6 terms, a
3rd-order one all 10 (EGSR07 Fig. 12).
"""

from __future__ import annotations

import numpy as np

#: Number of coefficients of a surface of each order.
TERMS_PER_ORDER = {2: 6, 3: 10}

#: Human-readable names of the terms, in order.
TERM_NAMES = ("1", "a", "p", "a*p", "a^2", "p^2", "a^2*p", "p^2*a", "a^3", "p^3")


def design_matrix(alpha_deg: np.ndarray, phi_deg: np.ndarray, order: int) -> np.ndarray:
    """The polynomial terms at each (alpha, phi).

    Parameters
    ----------
    alpha_deg, phi_deg : array_like
        Inclination and azimuth in degrees; broadcast against each other.
    order : {2, 3}
        Surface order.

    Returns
    -------
    (..., 6) or (..., 10) ndarray
        The terms in EGSR07 order.
    """
    a, p = np.broadcast_arrays(np.asarray(alpha_deg, float), np.asarray(phi_deg, float))
    terms = [np.ones_like(a), a, p, a * p, a * a, p * p]
    if order == 3:
        terms += [a * a * p, p * p * a, a * a * a, p * p * p]
    elif order != 2:
        raise ValueError(f"surface order must be 2 or 3, got {order}")
    return np.stack(terms, axis=-1)


def evaluate(coefficients: np.ndarray, alpha_deg: np.ndarray, phi_deg: np.ndarray) -> np.ndarray:
    """Evaluate one surface with 6 or 10 coefficients at (alpha, phi) in degrees."""
    c = np.asarray(coefficients, float)
    order = 2 if c.shape[-1] == 6 else 3
    return design_matrix(alpha_deg, phi_deg, order) @ c
