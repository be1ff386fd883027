"""The EGSR07 material model: seven polynomial surfaces M(alpha, phi) and their TOML form.

A material is the 54 coefficients of the seven surfaces
``M(alpha, phi) = [mu_N, sigma_N, mu_v, sigma_v, mu_theta, sigma_theta, shape_theta]``
(EGSR07 §5.2, Fig. 12) in the paper's units: droplets per 20° azimuth sector for the
counts, mm/s for the speeds, degrees for the elevation angles (docs/design.md §3, §5). Terms are
in the paper's order ``(1, a, p, a p, a^2, p^2, a^2 p, p^2 a, a^3, p^3)`` with alpha and
phi in degrees (:mod:`compositor.splash._polynomial`).

Conventions fixed by docs/design.md §5 and applied by :meth:`SplashMaterial.evaluate`:

* phi was measured on one half of the splash, ``[0°, 180°]``; the other half mirrors it,
  ``M(alpha, -phi) = M(alpha, phi)``. Any phi is folded to ``|phi|`` in ``[0°, 180°]``.
* alpha is clipped to the measured range ``[0°, 50°]`` (EGSR07 §4.3); what happens above
  50° (the fade) is the sampler's business (:mod:`compositor.splash.sampler`).
* a standard deviation that evaluates at or below zero is clamped to the floor
  :data:`SIGMA_FLOOR` (a small positive value per surface, in the surface's units).
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType

import numpy as np
import tomli_w

from .._atomic import atomic_write_text
from .._constants import SPLASH_MAX_MEASURED_INCLINATION_DEG
from .._resources import presets_dir
from ..errors import InputError
from ._polynomial import TERMS_PER_ORDER, design_matrix
from ._polynomial import evaluate as _evaluate_poly

#: The seven surfaces, in the paper's order (EGSR07 §5.2).
SURFACE_KEYS = ("mu_N", "sigma_N", "mu_v", "sigma_v", "mu_theta", "sigma_theta", "shape_theta")

#: Polynomial order of each surface (EGSR07 §5.2: 2nd order for mu_N, sigma_N, mu_theta,
#: shape_theta; 3rd order for mu_v, sigma_v, sigma_theta) - 6+6+10+10+6+10+6 = 54 terms.
SURFACE_ORDERS = {
    "mu_N": 2,
    "sigma_N": 2,
    "mu_v": 3,
    "sigma_v": 3,
    "mu_theta": 2,
    "sigma_theta": 3,
    "shape_theta": 2,
}

#: Units of each surface (paper units, docs/design.md §3).
SURFACE_UNITS = {
    "mu_N": "droplets per 20 deg sector",
    "sigma_N": "droplets per 20 deg sector",
    "mu_v": "mm/s",
    "sigma_v": "mm/s",
    "mu_theta": "deg",
    "sigma_theta": "deg",
    "shape_theta": "1",
}

#: Floor a standard deviation is clamped to when its surface evaluates <= 0 (docs/design.md §5
#: "clamped to a small positive value"). Chosen far below any measured spread (the smallest
#: in EGSR07 Fig. 12 are 1.73 droplets, 342 mm/s, 11.4°) so that it only ever guards the
#: sampler against a degenerate distribution; validation rejects presets that reach it.
SIGMA_FLOOR = {"sigma_N": 1.0e-3, "sigma_v": 1.0e-2, "sigma_theta": 1.0e-3}

#: Material categories of EGSR07 Fig. 6.
CATEGORIES = ("rough", "smooth", "non-rigid", "misc")

#: Grid on which :meth:`SplashMaterial.validate` checks positivity [deg]: alpha in 1° steps
#: over [0, 50], phi in 1° steps over [0, 180].
_VALIDATION_ALPHA_DEG = np.linspace(0.0, SPLASH_MAX_MEASURED_INCLINATION_DEG, 51)
_VALIDATION_PHI_DEG = np.linspace(0.0, 180.0, 181)

#: Surfaces that must be strictly positive over the measured range (docs/design.md §5).
_POSITIVE_KEYS = ("sigma_N", "mu_v", "sigma_v", "sigma_theta")

_TOP_LEVEL_KEYS = {
    "name",
    "category",
    "description",
    "provenance",
    "crown_height_mm",
    "crown_radius_mm",
    "forms_corona",
    "coefficients",
    "fit_rms_percent",
}


def fold_phi_deg(phi_deg: np.ndarray) -> np.ndarray:
    """Fold any azimuth onto the measured half ``[0°, 180°]`` (mirror ``M(a,-p) = M(a,p)``).

    Parameters
    ----------
    phi_deg : array_like
        Azimuth in degrees, any range.

    Returns
    -------
    ndarray
        ``|phi|`` after wrapping phi into ``(-180°, 180°]``; same shape as ``phi_deg``.
    """
    p = np.asarray(phi_deg, float)
    wrapped = np.mod(p + 180.0, 360.0) - 180.0  # [-180, 180)
    return np.abs(wrapped)


def _frozen_array(values) -> np.ndarray:
    a = np.array(values, dtype=np.float64, copy=True).reshape(-1)
    a.setflags(write=False)
    return a


def _model_domain(alpha_deg, phi_deg) -> tuple[np.ndarray, np.ndarray]:
    """(alpha, phi) as the surfaces are evaluated (docs/design.md §5): alpha clipped to the
    measured [0°, 50°], phi folded to |phi| in [0°, 180°]."""
    alpha = np.clip(np.asarray(alpha_deg, float), 0.0, SPLASH_MAX_MEASURED_INCLINATION_DEG)
    return alpha, fold_phi_deg(phi_deg)


def _floored(key: str, value: np.ndarray) -> np.ndarray:
    """A surface's value, at least :data:`SIGMA_FLOOR` ``[key]`` for a ``sigma_*`` surface."""
    return np.maximum(value, SIGMA_FLOOR[key]) if key in SIGMA_FLOOR else value


@dataclass(frozen=True, eq=False)
class SplashMaterial:
    """One material of the EGSR07 splash model (54 coefficients + crown and provenance).

    Parameters
    ----------
    name : str
        Short identifier (``"wood"``, ``"rusted_iron"``).
    category : {"rough", "smooth", "non-rigid", "misc"}
        EGSR07 Fig. 6 class.
    coefficients : Mapping[str, (6,) or (10,) array_like]
        The coefficient vector of each surface in :data:`SURFACE_KEYS`, in paper units
        (droplets per 20° sector, mm/s, degrees) and EGSR07 term order.
    crown_height_mm, crown_radius_mm : float
        Height and radius of the fully formed crown at the reference impact
        (a0 = 1 mm at V_ref ≈ 6.32 m/s, EGSR07 §4.2 "Measuring Crown Parameters").
    forms_corona : bool
        Whether head-on impacts on the wet material form a crown (corona splash, §3.1).
    provenance : str
        Where the numbers come from (measured, published, reconstructed, fitted ...).
    description : str, optional
        Free text for people.
    fit_rms_percent : Mapping[str, float] or None, optional
        RMS error of each surface fit in percent (EGSR07 §5.2 reports 3-6 %), when the
        coefficients come from a fit.
    """

    name: str
    category: str
    coefficients: Mapping[str, np.ndarray]
    crown_height_mm: float
    crown_radius_mm: float
    forms_corona: bool
    provenance: str
    description: str = ""
    fit_rms_percent: Mapping[str, float] | None = field(default=None)

    def __post_init__(self) -> None:
        missing = [k for k in SURFACE_KEYS if k not in self.coefficients]
        extra = [k for k in self.coefficients if k not in SURFACE_KEYS]
        where = f"<material {self.name!r}>"
        if missing or extra:
            raise InputError(
                where,
                f"coefficients: missing {missing} / unknown {extra}; expected {list(SURFACE_KEYS)}",
            )
        coeffs = {}
        for key in SURFACE_KEYS:
            arr = _frozen_array(self.coefficients[key])
            expected = TERMS_PER_ORDER[SURFACE_ORDERS[key]]
            if arr.size != expected:
                raise InputError(where, f"coefficients.{key}: expected {expected} numbers, got {arr.size}")
            coeffs[key] = arr
        object.__setattr__(self, "coefficients", MappingProxyType(coeffs))
        if self.fit_rms_percent is not None:
            object.__setattr__(
                self,
                "fit_rms_percent",
                MappingProxyType({str(k): float(v) for k, v in self.fit_rms_percent.items()}),
            )
        object.__setattr__(self, "crown_height_mm", float(self.crown_height_mm))
        object.__setattr__(self, "crown_radius_mm", float(self.crown_radius_mm))
        object.__setattr__(self, "forms_corona", bool(self.forms_corona))

    # ------------------------------------------------------------------ comparison
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SplashMaterial):
            return NotImplemented
        same_coeffs = all(np.array_equal(self.coefficients[k], other.coefficients[k]) for k in SURFACE_KEYS)
        rms_a = None if self.fit_rms_percent is None else dict(self.fit_rms_percent)
        rms_b = None if other.fit_rms_percent is None else dict(other.fit_rms_percent)
        return (
            same_coeffs
            and self.name == other.name
            and self.category == other.category
            and self.crown_height_mm == other.crown_height_mm
            and self.crown_radius_mm == other.crown_radius_mm
            and self.forms_corona == other.forms_corona
            and self.provenance == other.provenance
            and self.description == other.description
            and rms_a == rms_b
        )

    __hash__ = None  # type: ignore[assignment]  # holds arrays; equality is by value

    def __repr__(self) -> str:
        return f"SplashMaterial(name={self.name!r}, category={self.category!r})"

    # ------------------------------------------------------------------ evaluation
    def evaluate_raw(self, key: str, alpha_deg, phi_deg) -> np.ndarray:
        """One surface's polynomial as stored, without folding, clipping or clamping.

        Parameters
        ----------
        key : str
            One of :data:`SURFACE_KEYS`.
        alpha_deg, phi_deg : array_like
            Inclination and azimuth in degrees; broadcast together.

        Returns
        -------
        ndarray
            The polynomial value, broadcast shape of the inputs, paper units.
        """
        if key not in SURFACE_ORDERS:
            raise KeyError(f"unknown surface {key!r}; expected one of {SURFACE_KEYS}")
        return _evaluate_poly(self.coefficients[key], alpha_deg, phi_deg)

    def evaluate(self, key: str, alpha_deg, phi_deg) -> np.ndarray:
        """One surface M(alpha, phi) under the model's conventions (docs/design.md §5).

        phi is folded to ``|phi|`` in ``[0°, 180°]`` (mirror symmetry), alpha is clipped to
        ``[0°, 50°]``, and a ``sigma_*`` surface is clamped to at least
        :data:`SIGMA_FLOOR` ``[key]``.

        Parameters
        ----------
        key : str
            One of :data:`SURFACE_KEYS`.
        alpha_deg, phi_deg : array_like
            Inclination and azimuth in degrees; broadcast together.

        Returns
        -------
        ndarray
            Broadcast shape of the inputs, in the surface's paper units
            (:data:`SURFACE_UNITS`).
        """
        a, p = _model_domain(alpha_deg, phi_deg)
        return _floored(key, self.evaluate_raw(key, a, p))

    def evaluate_many(self, keys, alpha_deg, phi_deg) -> dict[str, np.ndarray]:
        """Several surfaces at the same (alpha, phi), each exactly as :meth:`evaluate` gives it.

        The folding, clipping and polynomial terms are computed once for all ``keys`` (the
        sampler evaluates five or more surfaces on the same grid for every material and frame);
        each surface is the same terms times its coefficients, so the values are equal to
        :meth:`evaluate`'s bit for bit.

        Parameters
        ----------
        keys : iterable of str
            Some of :data:`SURFACE_KEYS`.
        alpha_deg, phi_deg : array_like
            Inclination and azimuth in degrees; broadcast together.

        Returns
        -------
        dict[str, ndarray]
            Keyed by ``keys``; each of the broadcast shape of the inputs.
        """
        terms = design_matrix(*_model_domain(alpha_deg, phi_deg), 3)
        by_order = {10: terms, 6: np.ascontiguousarray(terms[..., :6])}
        out = {}
        for key in keys:
            if key not in SURFACE_ORDERS:
                raise KeyError(f"unknown surface {key!r}; expected one of {SURFACE_KEYS}")
            c = np.asarray(self.coefficients[key], float)
            out[key] = _floored(key, by_order[c.shape[-1]] @ c)
        return out

    def surfaces(self, alpha_deg, phi_deg) -> dict[str, np.ndarray]:
        """All seven surfaces at (alpha, phi), as :meth:`evaluate` gives them.

        Returns
        -------
        dict[str, ndarray]
            Keyed by :data:`SURFACE_KEYS`; each of the broadcast shape of the inputs.
        """
        return {k: self.evaluate(k, alpha_deg, phi_deg) for k in SURFACE_KEYS}

    def head_on(self) -> dict[str, float]:
        """The seven head-on numbers (alpha = 0), EGSR07 §5.1.

        Each is the azimuthal mean of the surface at alpha = 0 over ``[0°, 180°]``,
        computed exactly from the polynomial: ``c0 + 90 c_p + 180²/3 c_p² + 180³/4 c_p³``.
        For an isotropic head-on model (no pure-phi terms, as in every shipped preset) this
        is the constant coefficient itself.

        Returns
        -------
        dict[str, float]
            Keyed by :data:`SURFACE_KEYS`, paper units.
        """
        out = {}
        for key in SURFACE_KEYS:
            c = self.coefficients[key]
            value = c[0] + 90.0 * c[2] + (180.0**2 / 3.0) * c[5]
            if c.size == 10:
                value += (180.0**3 / 4.0) * c[9]
            out[key] = float(value)
        return out

    # ------------------------------------------------------------------ validation
    def validate(self, source: str | os.PathLike | None = None) -> None:
        """Check the coefficients can drive the sampler (docs/design.md §5).

        Checks: lengths, finiteness, ``sigma_N, sigma_v, sigma_theta > 0`` and
        ``mu_v > 0`` over alpha ∈ [0°, 50°] × phi ∈ [0°, 180°] (1° grid), category,
        crown size finite and >= 0.

        Parameters
        ----------
        source : str or os.PathLike, optional
            The file the material came from, named in the error.

        Raises
        ------
        InputError
            Naming ``source`` and the offending field.
        """
        where = os.fspath(source) if source is not None else f"<material {self.name!r}>"
        if not isinstance(self.name, str) or not self.name.strip():
            raise InputError(where, "name: must be a non-empty string")
        if self.category not in CATEGORIES:
            raise InputError(where, f"category: {self.category!r} is not one of {', '.join(CATEGORIES)}")
        for attr in ("crown_height_mm", "crown_radius_mm"):
            v = getattr(self, attr)
            if not math.isfinite(v) or v < 0:
                raise InputError(where, f"{attr}: must be a finite number >= 0, got {v}")
        for key in SURFACE_KEYS:
            c = self.coefficients[key]
            expected = TERMS_PER_ORDER[SURFACE_ORDERS[key]]
            if c.size != expected:
                raise InputError(where, f"coefficients.{key}: expected {expected} numbers, got {c.size}")
            if not np.all(np.isfinite(c)):
                raise InputError(where, f"coefficients.{key}: contains a non-finite number")
        a, p = np.meshgrid(_VALIDATION_ALPHA_DEG, _VALIDATION_PHI_DEG, indexing="ij")
        for key in _POSITIVE_KEYS:
            value = self.evaluate_raw(key, a, p)
            if not np.all(value > 0):
                i, j = np.unravel_index(np.argmin(value), value.shape)
                raise InputError(
                    where,
                    f"coefficients.{key}: must be > 0 for alpha in [0, 50] deg and phi in "
                    f"[0, 180] deg, but is {value[i, j]:.4g} at alpha={a[i, j]:g} deg, "
                    f"phi={p[i, j]:g} deg",
                )
        for key in SURFACE_KEYS:
            if not np.all(np.isfinite(self.evaluate_raw(key, a, p))):
                raise InputError(where, f"coefficients.{key}: evaluates to a non-finite value")

    # ------------------------------------------------------------------ TOML
    def to_dict(self) -> dict:
        """A plain-Python dict of the material (the TOML/JSON layout)."""
        d = {
            "name": self.name,
            "category": self.category,
            "description": self.description,
            "provenance": self.provenance,
            "crown_height_mm": self.crown_height_mm,
            "crown_radius_mm": self.crown_radius_mm,
            "forms_corona": self.forms_corona,
            "coefficients": {k: [float(x) for x in self.coefficients[k]] for k in SURFACE_KEYS},
        }
        if self.fit_rms_percent is not None:
            d["fit_rms_percent"] = dict(self.fit_rms_percent)
        return d

    def to_toml(self) -> str:
        """The material as TOML text; floats are written exactly (shortest repr)."""
        header = (
            "# rainify splash material (EGSR07 54-coefficient model).\n"
            "# Term order (1, a, p, a*p, a^2, p^2, a^2*p, p^2*a, a^3, p^3), alpha/phi in deg;\n"
            "# mu_N/sigma_N: droplets per 20 deg sector; mu_v/sigma_v: mm/s; theta: deg.\n"
        )
        return header + tomli_w.dumps(self.to_dict())

    def save(self, path: str | os.PathLike) -> Path:
        """Write the TOML file atomically (temp file + rename).

        Returns
        -------
        Path
            The written path.
        """
        return atomic_write_text(path, self.to_toml())

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "<dict>") -> SplashMaterial:
        """Build and validate a material from the TOML/JSON layout.

        Raises
        ------
        InputError
            Naming ``source`` and the offending field.
        """
        if not isinstance(data, Mapping):
            raise InputError(source, "expected a table of material fields")
        top_level = [k for k in SURFACE_KEYS if k in data]
        if top_level:
            # Also accept the seven surfaces as top-level keys (a flat hand-written file).
            if "coefficients" in data:
                raise InputError(
                    source,
                    f"{top_level[0]}: give the surfaces either in [coefficients] or at "
                    "the top level, not both",
                )
            data = dict(data)
            data["coefficients"] = {k: data.pop(k) for k in top_level}
        unknown = sorted(set(data) - _TOP_LEVEL_KEYS)
        if unknown:
            raise InputError(source, f"unknown field(s) {unknown}; allowed: {sorted(_TOP_LEVEL_KEYS)}")
        for key in ("name", "category", "provenance", "coefficients"):
            if key not in data:
                raise InputError(source, f"{key}: missing")
        for key in ("name", "category", "provenance", "description"):
            if key in data and not isinstance(data[key], str):
                raise InputError(source, f"{key}: must be a string")
        for key in ("crown_height_mm", "crown_radius_mm"):
            if key not in data:
                raise InputError(source, f"{key}: missing")
            if isinstance(data[key], bool) or not isinstance(data[key], (int, float)):
                raise InputError(source, f"{key}: must be a number (mm)")
        if "forms_corona" not in data:
            raise InputError(source, "forms_corona: missing")
        if not isinstance(data["forms_corona"], bool):
            raise InputError(source, "forms_corona: must be true or false")
        coeffs_in = data["coefficients"]
        if not isinstance(coeffs_in, Mapping):
            raise InputError(source, "coefficients: must be a table of the seven surfaces")
        coeffs = {}
        for key in SURFACE_KEYS:
            if key not in coeffs_in:
                raise InputError(source, f"coefficients.{key}: missing")
            values = coeffs_in[key]
            expected = TERMS_PER_ORDER[SURFACE_ORDERS[key]]
            if not isinstance(values, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
            ):
                raise InputError(source, f"coefficients.{key}: must be a list of numbers")
            if len(values) != expected:
                raise InputError(
                    source,
                    f"coefficients.{key}: expected {expected} numbers "
                    f"(order {SURFACE_ORDERS[key]} surface), got {len(values)}",
                )
            coeffs[key] = values
        extra = sorted(set(coeffs_in) - set(SURFACE_KEYS))
        if extra:
            raise InputError(source, f"coefficients: unknown surface(s) {extra}")
        rms = data.get("fit_rms_percent")
        if rms is not None:
            if not isinstance(rms, Mapping) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in rms.values()
            ):
                raise InputError(source, "fit_rms_percent: must be a table of numbers")
        material = cls(
            name=data["name"],
            category=data["category"],
            coefficients=coeffs,
            crown_height_mm=data["crown_height_mm"],
            crown_radius_mm=data["crown_radius_mm"],
            forms_corona=data["forms_corona"],
            provenance=data["provenance"],
            description=data.get("description", ""),
            fit_rms_percent=rms,
        )
        material.validate(source)
        return material

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>") -> SplashMaterial:
        """Parse and validate TOML text (see :meth:`to_toml`).

        Raises
        ------
        InputError
            Naming ``source`` and the problem (TOML syntax or a field).
        """
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InputError(source, f"not valid TOML: {exc}") from None
        return cls.from_dict(data, source=source)

    @classmethod
    def load(cls, path: str | os.PathLike) -> SplashMaterial:
        """Read a material TOML file.

        Raises
        ------
        InputError
            When the file is missing, unreadable or invalid.
        """
        from .._tomlfile import read_toml

        return cls.from_dict(read_toml(path, "material file"), source=os.fspath(path))

    def renamed(self, name: str, **changes) -> SplashMaterial:
        """A copy with a new name (and any other fields changed)."""
        return replace(self, name=name, **changes)


# ---------------------------------------------------------------------- presets
def canonical_name(name: str) -> str:
    """Preset key of a name: lower case, spaces and hyphens to underscores."""
    return "_".join(name.strip().lower().replace("-", " ").split())


def preset_names() -> list[str]:
    """Names of the shipped material presets, sorted."""
    folder = presets_dir("materials")
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.toml"))


def load_material(name_or_path: str | os.PathLike) -> SplashMaterial:
    """A preset by name (``"wood"``, ``"rusted iron"``) or a material TOML file by path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A preset name, or a path (anything ending in ``.toml`` or naming an existing file).

    Returns
    -------
    SplashMaterial

    Raises
    ------
    InputError
        For a missing/invalid file, or an unknown preset name (with the nearest names).
    """
    if isinstance(name_or_path, SplashMaterial):
        return name_or_path
    text = os.fspath(name_or_path)
    path = Path(text)
    if text.lower().endswith(".toml") or path.is_file() or os.sep in text:
        return SplashMaterial.load(path)
    key = canonical_name(text)
    names = preset_names()
    if key in names:
        return SplashMaterial.load(presets_dir("materials") / f"{key}.toml")
    near = difflib.get_close_matches(key, names, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(repr(n) for n in near)}?" if near else ""
    raise InputError(text, f"unknown material{hint} (see `rainify materials list`)")


def list_materials() -> list[SplashMaterial]:
    """Every shipped preset, loaded and validated, sorted by name."""
    folder = presets_dir("materials")
    return [SplashMaterial.load(folder / f"{n}.toml") for n in preset_names()]
