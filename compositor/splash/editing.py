"""Editing splash materials (EGSR07 §6.3): blends, global biases, azimuthal bias.

Every operation works on the coefficient vectors, so the result is again an exact
54-coefficient :class:`~compositor.splash.model.SplashMaterial` that can be saved and
loaded. The surfaces are linear in their coefficients, hence:

* a blend of coefficients is the blend of the surfaces (eq. 2);
* a global bias on a surface is a bias on its constant term;
* the azimuthal bias (eq. 3) ``M(a, 90°) + S (M(a, p) - M(a, 90°))`` is again a polynomial
  of the same order: every term carrying phi is scaled by S, and the phi-terms evaluated at
  phi = 90° move, times ``(1 - S)``, into the alpha-only terms of the same alpha power.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import SettingsError
from .model import CATEGORIES, SURFACE_KEYS, SplashMaterial

# Term index -> (alpha power, phi power), EGSR07 order (1, a, p, ap, a2, p2, a2p, p2a, a3, p3).
_TERM_POWERS = ((0, 0), (1, 0), (0, 1), (1, 1), (2, 0), (0, 2), (2, 1), (1, 2), (3, 0), (0, 3))
_ALPHA_ONLY_TERM = {0: 0, 1: 1, 2: 4, 3: 8}


def blend(
    materials: Sequence[SplashMaterial], weights: Sequence[float], name: str | None = None
) -> SplashMaterial:
    """A novel material as the weighted sum of materials, EGSR07 eq. 2.

    For two materials ``weights = (1 - beta, beta)`` gives ``(1 - beta) M1 + beta M2``.
    Crown height and radius blend the same way; the blend forms a corona if any input with
    non-zero weight does; the category is the heaviest input's.

    Parameters
    ----------
    materials : sequence of SplashMaterial
        Two or more (one is allowed: the identity).
    weights : sequence of float
        One per material, each >= 0, summing to 1 (within 1e-9).
    name : str, optional
        Name of the result (default ``"blend(a*0.7,b*0.3)"``).

    Returns
    -------
    SplashMaterial
        Validated.

    Raises
    ------
    SettingsError
        For mismatched lengths or weights that are negative or do not sum to 1.
    """
    materials = list(materials)
    w = [float(x) for x in weights]
    if not materials or len(materials) != len(w):
        raise SettingsError("blend needs one weight per material and at least one material")
    if any(not math.isfinite(x) or x < 0 for x in w) or abs(sum(w) - 1.0) > 1e-9:
        raise SettingsError(f"blend weights must be >= 0 and sum to 1, got {w}")
    pairs = list(zip(materials, w, strict=True))
    used = [(m, wi) for m, wi in pairs if wi != 0.0]
    if len(used) == 1 and name in (None, used[0][0].name):
        return used[0][0]  # beta = 0 or 1: the input itself (eq. 2 is then exact)
    coeffs = {}
    for key in SURFACE_KEYS:
        acc = np.zeros_like(materials[0].coefficients[key])
        for m, wi in used:
            acc = acc + wi * m.coefficients[key]
        coeffs[key] = acc
    label = ",".join(f"{m.name}*{wi:g}" for m, wi in pairs)
    name = name or f"blend({label})"
    heaviest = max(used, key=lambda mw: mw[1])[0]
    result = SplashMaterial(
        name=name,
        category=heaviest.category if heaviest.category in CATEGORIES else "misc",
        coefficients=coeffs,
        crown_height_mm=sum(wi * m.crown_height_mm for m, wi in used),
        crown_radius_mm=sum(wi * m.crown_radius_mm for m, wi in used),
        forms_corona=any(m.forms_corona for m, _ in used),
        provenance=f"EGSR07 eq. 2 blend of {label}; inputs: "
        + " | ".join(f"{m.name}: {m.provenance}" for m, _ in used),
        description=f"Blend {label}",
    )
    _validate_edit(result, name)
    return result


def add_bias(
    material: SplashMaterial, biases: Mapping[str, float], name: str | None = None
) -> SplashMaterial:
    """Global biases added to surfaces, identically for all (alpha, phi) (EGSR07 §6.3).

    Parameters
    ----------
    material : SplashMaterial
    biases : Mapping[str, float]
        Surface key -> bias in paper units (droplets per sector, mm/s, degrees, shape).
        E.g. ``{"mu_theta": 10}`` gives the splash more bounce.
    name : str, optional

    Returns
    -------
    SplashMaterial
        Validated (a bias that makes a sigma or mu_v <= 0 is refused).

    Raises
    ------
    SettingsError
        For an unknown surface key or a non-finite bias.
    """
    coeffs = {k: np.array(v) for k, v in material.coefficients.items()}
    parts = []
    for key, bias in biases.items():
        if key not in SURFACE_KEYS:
            raise SettingsError(f"unknown surface {key!r}; expected one of {', '.join(SURFACE_KEYS)}")
        b = float(bias)
        if not math.isfinite(b):
            raise SettingsError(f"bias for {key} must be finite")
        coeffs[key][0] += b
        parts.append(f"{key}{b:+g}")
    name = name or f"{material.name}+bias"
    result = SplashMaterial(
        name=name,
        category=material.category,
        coefficients=coeffs,
        crown_height_mm=material.crown_height_mm,
        crown_radius_mm=material.crown_radius_mm,
        forms_corona=material.forms_corona,
        provenance=f"{material.name} with global biases ({', '.join(parts) or 'none'}), "
        f"EGSR07 §6.3; base: {material.provenance}",
        description=material.description,
    )
    _validate_edit(result, name)
    return result


def azimuthal_scale(material: SplashMaterial, S: float, name: str | None = None) -> SplashMaterial:
    """Azimuthal bias, EGSR07 eq. 3: ``M(a, 90°) + S (M(a, p) - M(a, 90°))``, exactly.

    Applied to all seven surfaces. ``S > 1`` exaggerates the dependence on phi,
    ``0 <= S < 1`` suppresses it, ``S = 1`` is the identity.

    Parameters
    ----------
    material : SplashMaterial
    S : float
        Scale of the phi-dependence, >= 0.
    name : str, optional

    Returns
    -------
    SplashMaterial
        Validated.
    """
    S = float(S)
    if not math.isfinite(S) or S < 0:
        raise SettingsError(f"azimuthal scale S must be >= 0, got {S}")
    if S == 1.0:
        return material if name is None else material.renamed(name)
    coeffs = {}
    for key in SURFACE_KEYS:
        c = np.asarray(material.coefficients[key], float)
        out = np.zeros_like(c)
        for i, ci in enumerate(c):
            pa, pp = _TERM_POWERS[i]
            if pp == 0:
                out[i] += ci
            else:
                out[i] += S * ci
                # (1 - S) * c * a^pa * 90^pp joins the alpha-only term of power pa.
                out[_ALPHA_ONLY_TERM[pa]] += (1.0 - S) * ci * 90.0**pp
        coeffs[key] = out
    name = name or f"{material.name}*S{S:g}"
    result = SplashMaterial(
        name=name,
        category=material.category,
        coefficients=coeffs,
        crown_height_mm=material.crown_height_mm,
        crown_radius_mm=material.crown_radius_mm,
        forms_corona=material.forms_corona,
        provenance=f"{material.name} with azimuthal bias S={S:g} (EGSR07 eq. 3); base: {material.provenance}",
        description=material.description,
    )
    _validate_edit(result, name)
    return result


def _validate_edit(material: SplashMaterial, name: str) -> None:
    from ..errors import InputError

    try:
        material.validate(f"<edited material {name}>")
    except InputError as exc:
        raise SettingsError(f"the edit makes an invalid material: {exc}") from None
