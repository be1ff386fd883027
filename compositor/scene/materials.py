"""The material map: which splash material each mask label (or palette colour) is.

A TOML file (docs/design.md §10, issue 2)::

    [labels]
    0 = "sky"                                    # no surface: no splashes, no occlusion, full fog
    9 = "none"                                   # no splashes (people, ...)
    1 = "concrete"                               # a preset name
    2 = "my_materials/tarmac.toml"               # a material file (relative to the map)
    3 = { blend = ["wood", "brick"], beta = 0.3 }                      # EGSR07 eq. 2
    4 = { blend = ["wood", "brick", "mud"], weights = [0.5, 0.3, 0.2] }
    5 = { material = "metal", bias = { mu_theta = 10.0 }, azimuthal_scale = 1.5,
          velocity = [0.0, 0.0, -2.0] }          # edits (EGSR07 §6.3) + a moving surface [m/s]

    [colors]                                     # for colour-palette masks
    "#808080" = 1                                # a colour -> a label of [labels]
    "#c04020" = "brick"                          # or directly a material / table

Without a material map every non-zero label is concrete and label 0 is "none".

``"sky"`` is the one material that is not a surface: its pixels have no depth whatever the
depth map says there (stereo and monocular depth is unreliable in a textureless sky), and
the holes of the depth are filled everywhere else (compositor.io, issue 16).
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._tomlfile import read_toml
from ..errors import InputError, RainifyError

#: Material of every non-zero label when no material map is given.
DEFAULT_MATERIAL = "concrete"

#: The material name that marks the sky (no surface) in a material map.
SKY_MATERIAL = "sky"


@dataclass(frozen=True)
class MaterialMap:
    """Resolved material map.

    Attributes
    ----------
    materials : dict[int, SplashMaterial or None]
        Label -> material (None = no splashes).
    velocities_m_s : dict[int, (3,) ndarray]
        Label -> surface velocity (camera frame) for moving surfaces.
    colors : dict[tuple[int, int, int], int]
        Palette colour -> label (palette masks only).
    source : str
    sky_labels : frozenset[int]
        Labels whose material is ``"sky"`` (no surface; their material is None).
    """

    materials: dict[int, Any]
    velocities_m_s: dict[int, np.ndarray] = field(default_factory=dict)
    colors: dict[tuple[int, int, int], int] = field(default_factory=dict)
    source: str = "<default>"
    sky_labels: frozenset[int] = frozenset()

    def sky_mask(self, labels: np.ndarray) -> np.ndarray | None:
        """(H, W) bool: the pixels of ``labels`` (H, W) that are sky; None if no label is."""
        if not self.sky_labels:
            return None
        return np.isin(labels, np.fromiter(self.sky_labels, np.int64))

    def labels_from_rgb(self, rgb: np.ndarray, mask_path: str) -> np.ndarray:
        """Convert a colour-palette mask (H, W, 3) uint8 to labels; unknown colours are an error."""
        if not self.colors:
            raise InputError(mask_path, "is a colour mask but the material map has no [colors] table")
        key = (rgb[..., 0].astype(np.int64) << 16) | (rgb[..., 1].astype(np.int64) << 8) | rgb[..., 2]
        labels = np.full(key.shape, -2, np.int32)
        for (r, g, b), label in self.colors.items():
            labels[key == ((r << 16) | (g << 8) | b)] = label
        missing = np.unique(key[labels == -2])
        if missing.size:
            shown = ", ".join(f"#{int(c):06x}" for c in missing[:8])
            more = f" and {missing.size - 8} more" if missing.size > 8 else ""
            raise InputError(
                mask_path, f"colours {shown}{more} are not in the [colors] table of {self.source}"
            )
        return labels

    def check_labels(self, labels: np.ndarray, mask_path: str) -> None:
        """Every label in the mask must be in the map (listing those that are not)."""
        present = set(np.unique(labels).tolist()) - {-1}
        missing = sorted(present - set(self.materials))
        if missing:
            raise InputError(
                mask_path,
                f"labels {', '.join(map(str, missing))} are not in the material map {self.source}"
                " (add them to [labels], e.g. '{} = \"none\"')".format(missing[0]),
            )


def default_material_map(labels: np.ndarray | None) -> MaterialMap:
    """Every non-zero label concrete, label 0 none."""
    from ..splash import load_material

    present = [0] if labels is None else sorted(set(np.unique(labels).tolist()) - {-1})
    concrete = load_material(DEFAULT_MATERIAL)
    return MaterialMap({int(k): (None if k == 0 else concrete) for k in present}, source="<default>")


def load_material_map(path: str | os.PathLike) -> MaterialMap:
    """Parse and resolve a material map TOML file; errors name the file, line or key."""
    path = os.fspath(path)
    data = read_toml(path, "material map")
    unknown = set(data) - {"labels", "colors"}
    if unknown:
        raise InputError(
            path, f"unknown table(s) {', '.join(sorted(unknown))}; expected [labels] and [colors]"
        )
    base = Path(path).resolve().parent
    materials: dict[int, Any] = {}
    velocities: dict[int, np.ndarray] = {}
    labels_table = data.get("labels", {})
    if not isinstance(labels_table, dict):
        raise InputError(path, "[labels] must be a table of label = material")
    sky: set[int] = set()
    for key, spec in labels_table.items():
        label = _parse_label(key, path)
        if _is_sky(spec):
            sky.add(label)
        materials[label], vel = _resolve(spec, base, path, f"labels.{key}")
        if vel is not None:
            velocities[label] = vel
    colors: dict[tuple[int, int, int], int] = {}
    colors_table = data.get("colors", {})
    if not isinstance(colors_table, dict):
        raise InputError(path, '[colors] must be a table of "#rrggbb" = label or material')
    next_label = max([*materials, 0]) + 1000
    for key, spec in colors_table.items():
        rgb = _parse_colour(key, path)
        if isinstance(spec, int) and not isinstance(spec, bool):
            if spec not in materials:
                raise InputError(path, f'colors."{key}" refers to label {spec}, which is not in [labels]')
            colors[rgb] = spec
        else:
            if _is_sky(spec):
                sky.add(next_label)
            materials[next_label], vel = _resolve(spec, base, path, f'colors."{key}"')
            if vel is not None:
                velocities[next_label] = vel
            colors[rgb] = next_label
            next_label += 1
    if not materials:
        raise InputError(path, "has no [labels] or [colors] entries")
    return MaterialMap(materials, velocities, colors, source=path, sky_labels=frozenset(sky))


def _is_sky(spec: Any) -> bool:
    """A label entry ``"sky"`` or ``{ material = "sky" }`` (_resolve refuses edits of it)."""
    name = spec.get("material") if isinstance(spec, Mapping) else spec
    return isinstance(name, str) and name.strip().lower() == SKY_MATERIAL


def _parse_label(key: str, path: str) -> int:
    try:
        label = int(key)
    except ValueError:
        raise InputError(path, f"label '{key}' in [labels] is not an integer") from None
    if not 0 <= label <= 65535:
        raise InputError(path, f"label {label} is outside 0..65535 (8/16-bit masks)")
    return label


def _parse_colour(key: str, path: str) -> tuple[int, int, int]:
    k = key.strip().lstrip("#")
    if len(k) != 6:
        raise InputError(path, f"colour '{key}' in [colors] must be written #rrggbb")
    try:
        v = int(k, 16)
    except ValueError:
        raise InputError(path, f"colour '{key}' in [colors] must be written #rrggbb") from None
    return (v >> 16) & 255, (v >> 8) & 255, v & 255


def _load_one(name: str, base: Path, path: str, where: str):
    from ..splash import list_materials, load_material

    if name.strip().lower() in ("none", SKY_MATERIAL):
        return None
    candidate = base / name
    if name.endswith(".toml"):
        return load_material(candidate if candidate.exists() else name)
    try:
        return load_material(name)
    except RainifyError:
        names = [m.name for m in list_materials()]
        near = difflib.get_close_matches(name, names, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else f"; known: {', '.join(sorted(names))}"
        raise InputError(path, f"{where}: unknown material '{name}'{hint}") from None


def _resolve(spec: Any, base: Path, path: str, where: str):
    """A label's entry -> (material or None, velocity or None)."""
    from ..splash import add_bias, azimuthal_scale, blend

    if isinstance(spec, str):
        return _load_one(spec, base, path, where), None
    if not isinstance(spec, Mapping):
        raise InputError(path, f'{where} must be a material name, a file, "none" or a table')
    allowed = {"material", "blend", "beta", "weights", "bias", "azimuthal_scale", "velocity", "name"}
    unknown = set(spec) - allowed
    if unknown:
        raise InputError(path, f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    if ("material" in spec) == ("blend" in spec):
        raise InputError(path, f"{where} needs exactly one of 'material' or 'blend'")
    if "material" in spec:
        if not isinstance(spec["material"], str):
            raise InputError(path, f"{where}.material must be a material name or file")
        material = _load_one(spec["material"], base, path, where)
        if material is None:
            if spec["material"].strip().lower() == SKY_MATERIAL and set(spec) - {"material", "name"}:
                raise InputError(path, f'{where}: "sky" is no surface and takes no edits or velocity')
            return None, None
    else:
        names = spec["blend"]
        if not isinstance(names, list) or len(names) < 2 or not all(isinstance(n, str) for n in names):
            raise InputError(path, f"{where}.blend must list two or more materials")
        parts = [_load_one(n, base, path, where) for n in names]
        if any(p is None for p in parts):
            raise InputError(path, f'{where}.blend cannot include "none" or "sky"')
        if "weights" in spec:
            weights = spec["weights"]
            if not isinstance(weights, list) or len(weights) != len(parts):
                raise InputError(path, f"{where}.weights must have one number per blended material")
        elif len(parts) == 2:
            beta = spec.get("beta", 0.5)
            if not isinstance(beta, int | float) or not 0.0 <= beta <= 1.0:
                raise InputError(path, f"{where}.beta must be a number in [0, 1], got {beta!r}")
            weights = [1.0 - beta, beta]
        else:
            raise InputError(path, f"{where}: blending more than two materials needs 'weights'")
        try:
            material = blend(parts, [float(w) for w in weights], name=spec.get("name"))
        except RainifyError as exc:
            raise InputError(path, f"{where}: {exc}") from None
    try:
        if "bias" in spec:
            if not isinstance(spec["bias"], Mapping):
                raise InputError(path, f"{where}.bias must be a table like {{ mu_theta = 10 }}")
            material = add_bias(material, dict(spec["bias"]))
        if "azimuthal_scale" in spec:
            s = spec["azimuthal_scale"]
            if not isinstance(s, int | float) or s < 0:
                raise InputError(path, f"{where}.azimuthal_scale must be a number >= 0, got {s!r}")
            material = azimuthal_scale(material, float(s))
    except InputError:
        raise
    except (RainifyError, KeyError, ValueError) as exc:
        raise InputError(path, f"{where}: {exc}") from None
    velocity = None
    if "velocity" in spec:
        v = spec["velocity"]
        if not isinstance(v, list) or len(v) != 3 or not all(isinstance(c, int | float) for c in v):
            raise InputError(path, f"{where}.velocity must be [x, y, z] in m/s (camera frame)")
        velocity = np.asarray(v, np.float64)
    return material, velocity
