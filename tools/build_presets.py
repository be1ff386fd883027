#!/usr/bin/env python3
"""Reconstruct the EGSR07 material presets and write ``presets/materials/*.toml``.

Why reconstruct
---------------
The paper's database of 22 materials ([Web07]) is unreachable and its Figure 12 prints
four materials rounded to two decimals, which ruins the higher-order terms
(``docs/figure12.md``). So each preset is built from a *target*, a handful of physically
meaningful numbers, by the procedure below. A preset never claims to be measured data.

The procedure (what :func:`target_material` does)
-------------------------------------------------
1. **Head-on constants** (alpha = 0): the seven numbers ``N0, sN0`` (droplets per 20°
   sector), ``V0, sV0`` (mm/s), ``T0, sT0`` (deg), ``xi0`` (GEV shape). For wood, plastic,
   paper and mud every constant Figure 12 prints legibly is kept *exactly*
   (docs/figure12.md readings, incl. plastic's swapped mu_theta/shape_theta); the lost ones,
   and all constants of the other materials, are chosen to honour the paper's qualitative
   statements (Fig. 14, Fig. 15, §3.3; listed in :data:`ORDERINGS` and tested).
2. **Head-on isotropy**: the pure-phi terms (p, p², p³) are 0, so at alpha = 0 every
   surface is independent of phi (EGSR07 §5.1: "the azimuthal angle follows a uniform
   distribution"). Figure 12's small pure-phi terms are rounding-level and would make a
   head-on splash lopsided (wood's -0.08 phi would take mu_N from 17 to 2.6 at 180°).
3. **Inclination**, with ``s = alpha/50°`` and ``u = (phi - 90°)/90°`` (u = -1 down-slope
   at phi = 0, +1 up-slope at phi = 180°):

   * ``mu_N = N0 (1 + n_gain s + n_gain2 s² - n_dir s u)``: more droplets toward phi = 0,
     growing with alpha (§3.3, Fig. 10a). The paper's 6-term basis makes mu_N linear in phi
     at a fixed alpha (its only cross term is a p), so the down-slope half (|phi| < 90°)
     holds ``(1 + k/2) / (1 - k/2)`` times the droplets of the up-slope half, with
     ``k = n_dir s / (1 + n_gain s + n_gain2 s²)``. The class values make that ratio about
     2.4 at 30° for the mean counts (the lamella of an oblique impact splashes mostly on its
     down-slope side; Šikalo et al. 2005, "Impact of droplets onto inclined surfaces",
     Exp. Fluids 38) while the up-slope counts stay positive at 50°; the s² gain is what
     lets k grow more slowly than s so that both hold. ``sigma_N`` has the same shape on
     ``sN0`` with half the phi-slope (:data:`SIGMA_N_DIR_FRACTION`), so it stays positive
     under an azimuthal edit S up to ~2 (eq. 3);
   * ``mu_v = V0 (1 + v_gain s² - v_dir s² u)``, ``sigma_v`` the same shape on ``sV0``:
     faster toward phi = 0 and "rising sharply for large inclination" (§5.2, Fig. 10c,d),
     hence the s² (3rd-order surface terms a², a²p);
   * ``mu_theta = T0 (1 + t_gain s + t_dir s u)``: lower elevations toward phi = 0 (§3.3);
     ``sigma_theta = sT0 (1 + 0.3 t_dir s u)``; ``shape_theta = xi0``.

   Expanding these in the EGSR07 basis gives exact coefficients (e.g. ``s u =
   a p / 4500 - a / 50``), so the target *is* a 54-coefficient material. Wood's
   ``v_gain + v_dir`` is set so that mu_v(50°, 0°) = 4206 mm/s, the value docs/figure12.md
   derives from the published alpha-trend of wood at phi = 0.
   Hydrophobic targets ("at large inclinations droplets only in the direction of
   inclination", §3.3) get ``n_dir = 0.98 (1 + n_gain + n_gain2)`` so up-slope counts
   nearly vanish at 50°.
4. **Crowns** (``crown_height_mm``, ``crown_radius_mm`` at a0 = 1 mm, V_ref): assumed
   class values (a few mm, Cossali et al. 1997 side views; EGSR07 Fig. 5a); absorbent
   materials do not form a corona.
5. Validate (σ > 0, mu_v > 0 on alpha ∈ [0, 50] × phi ∈ [0, 180]) and write TOML.

Task B's fitting pipeline (``compositor.splash.fit``) can regenerate the presets as
*fitted* materials: synthesise measurement sets from ``target_material(name)`` and fit
them (docs/figure12.md §4). Run: ``python tools/build_presets.py [-o DIR]``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

_REPO = Path(__file__).resolve().parent.parent
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

import numpy as np  # noqa: E402

from compositor.splash.model import SplashMaterial  # noqa: E402

#: Reference inclination of the "gain"/"dir" fractions [deg] (the largest measured).
_ALPHA_REF = 50.0

#: sigma_N's phi-slope as a fraction of mu_N's (an assumption: the spread of the count
#: follows its mean down-slope, but an up-slope sector with a near-zero mean keeps some
#: spread, and S-edits of the steep count surface stay valid).
SIGMA_N_DIR_FRACTION = 0.5


@dataclass(frozen=True)
class MaterialTarget:
    """The numbers one preset is reconstructed from (see the module docstring).

    Head-on: ``n0, sn0`` droplets per 20° sector; ``v0, sv0`` mm/s; ``t0, st0`` deg;
    ``xi0`` GEV shape. Inclination fractions at alpha = 50°: ``n_gain, n_gain2, n_dir``
    (counts),
    ``v_gain, v_dir`` (speeds), ``t_gain, t_dir`` (elevation).
    """

    name: str
    category: str
    description: str
    n0: float
    sn0: float
    v0: float
    sv0: float
    t0: float
    st0: float
    xi0: float
    crown_height_mm: float
    crown_radius_mm: float
    forms_corona: bool
    published: tuple[str, ...] = ()  # head-on constants copied from EGSR07 Fig. 12
    basis: str = ""  # the paper's statements the constants follow
    n_gain: float = 0.10
    n_gain2: float = 0.77
    n_dir: float = 1.74
    v_gain: float = 0.55
    v_dir: float = 0.75
    t_gain: float = -0.10
    t_dir: float = 0.35
    hydrophobic: bool = False
    rigid_counterpart: str | None = None  # non-rigid -> rigid material of similar roughness


# Inclination presets by class (fractions at 50°). Non-rigid materials transfer less
# momentum (EGSR07 §3.3), so their speeds rise less with inclination.
# Counts: down/up-slope half ratio at 30° ~2.5 (rigid), ~2.4 (soft); see the module docstring.
_RIGID = dict(n_gain=0.10, n_gain2=0.77, n_dir=1.74, v_gain=0.55, v_dir=0.75, t_gain=-0.10, t_dir=0.35)
_SOFT = dict(n_gain=0.10, n_gain2=0.52, n_dir=1.56, v_gain=0.35, v_dir=0.50, t_gain=-0.10, t_dir=0.30)


def _hydrophobic(**kw) -> dict:
    n_total = 1.0 + kw["n_gain"] + kw["n_gain2"]
    return dict(kw, n_dir=0.98 * n_total, hydrophobic=True)


_FIG12 = "EGSR07 Fig. 12"

#: The fifteen materials EGSR07 names (Fig. 6 text, Fig. 14, Fig. 15; docs/figure12.md).
PAPER_MATERIALS = frozenset(
    {
        "wood",
        "brick",
        "concrete",
        "rusted_iron",
        "marble",
        "glass",
        "plastic",
        "metal",
        "paper",
        "silk",
        "umbrella_cloth",
        "water",
        "moss",
        "mud",
        "leather",
    }
)

#: Every preset's target, by name.
TARGETS: dict[str, MaterialTarget] = {
    t.name: t
    for t in [
        # ------------------------------------------------------------------ rough
        MaterialTarget(
            "wood",
            "rough",
            "Weathered wood (EGSR07's rough example, Fig. 7, 9-11, 13).",
            17.02,
            6.08,
            1715.7,
            409.0,
            36.0,
            13.0,
            -0.25,
            3.0,
            3.2,
            True,
            published=("mu_N", "sigma_N", "mu_v", "sigma_v"),
            basis="Fig. 12 head-on N and v; theta lost in print, chosen between plastic's "
            "flat 32.6 deg and metal's bouncy splashes; mu_v(50,0) = 4206 mm/s from the "
            "published alpha-trend (docs/figure12.md)",
            **dict(_RIGID, v_gain=0.6015, v_dir=0.85),
        ),
        MaterialTarget(
            "brick",
            "rough",
            "Clay brick (Fig. 14, Fig. 15 backyard).",
            21.5,
            7.0,
            1905.0,
            455.0,
            40.0,
            14.0,
            -0.25,
            3.0,
            3.2,
            True,
            basis="Fig. 14 'brick produces a large number of droplets'; Fig. 15 'many "
            "droplets with high velocities' (the most droplets of all presets)",
            **_RIGID,
        ),
        MaterialTarget(
            "concrete",
            "rough",
            "Cast concrete paving (Fig. 15 backyard).",
            19.8,
            6.6,
            1870.0,
            440.0,
            38.0,
            13.5,
            -0.25,
            3.0,
            3.2,
            True,
            basis="Fig. 15 'rough surfaces (concrete and brick) produce splashes with large "
            "numbers of droplets with high velocities'",
            **_RIGID,
        ),
        MaterialTarget(
            "rusted_iron",
            "rough",
            "Rusted iron plate (Fig. 1).",
            15.2,
            5.6,
            1790.0,
            420.0,
            42.0,
            14.0,
            -0.30,
            3.0,
            3.2,
            True,
            basis="rough rigid (Fig. 6); Fig. 1 shows a dense splash; between wood and brick",
            **_RIGID,
        ),
        MaterialTarget(
            "asphalt",
            "rough",
            "Road asphalt (not in EGSR07; a rain-scene staple).",
            20.5,
            6.9,
            1880.0,
            450.0,
            37.0,
            13.0,
            -0.25,
            2.8,
            3.2,
            True,
            basis="rough rigid like concrete and brick (§3.3: roughness drives splashing)",
            **_RIGID,
        ),
        MaterialTarget(
            "granite",
            "rough",
            "Sawn/flamed granite paving (not in EGSR07).",
            16.5,
            5.9,
            1820.0,
            430.0,
            39.0,
            13.5,
            -0.30,
            3.0,
            3.3,
            True,
            basis="rough rigid stone, between rusted iron and concrete",
            **_RIGID,
        ),
        # ------------------------------------------------------------------ smooth
        MaterialTarget(
            "marble",
            "smooth",
            "Polished marble.",
            4.6,
            2.6,
            1480.0,
            380.0,
            45.0,
            13.0,
            -0.35,
            4.0,
            3.5,
            True,
            basis="smooth rigid (Fig. 6): few droplets (roughness drives splashing, §3.3)",
            **_RIGID,
        ),
        MaterialTarget(
            "glass",
            "smooth",
            "Window / windshield glass (Fig. 15 car scene).",
            3.9,
            2.3,
            1450.0,
            370.0,
            48.0,
            13.0,
            -0.35,
            4.0,
            3.5,
            True,
            basis="smooth rigid; Fig. 15 windshield at 50 deg: more, faster droplets along the inclination",
            **_RIGID,
        ),
        MaterialTarget(
            "plastic",
            "smooth",
            "Moulded plastic (EGSR07's smooth example; Fig. 1, 14, 15).",
            2.57,
            1.73,
            1331.5,
            330.0,
            32.56,
            11.44,
            0.05,
            4.0,
            3.5,
            True,
            published=("mu_N", "sigma_N", "mu_v", "mu_theta", "sigma_theta", "shape_theta"),
            basis="Fig. 12 head-on N, mu_v, theta (mu_theta 32.56 and shape 0.05 read as "
            "swapped, docs/figure12.md); sigma_v lost, chosen at the ratio of the other "
            "materials; 'very few droplets with flat trajectories' (Fig. 14)",
            **_RIGID,
        ),
        MaterialTarget(
            "metal",
            "smooth",
            "Painted sheet metal, e.g. a car hood (Fig. 14, 15).",
            5.2,
            2.8,
            1560.0,
            390.0,
            68.0,
            15.0,
            -0.45,
            4.0,
            3.5,
            True,
            basis="Fig. 14 'fewer droplets ... bounce off the surface'; Fig. 15 'far fewer "
            "droplets than the newspaper' and 'larger elevation angles'",
            **_RIGID,
        ),
        MaterialTarget(
            "ceramic_tile",
            "smooth",
            "Glazed ceramic tile (not in EGSR07).",
            4.2,
            2.4,
            1470.0,
            375.0,
            46.0,
            13.0,
            -0.35,
            4.0,
            3.5,
            True,
            basis="smooth rigid like marble and glass",
            **_RIGID,
        ),
        MaterialTarget(
            "car_paint",
            "smooth",
            "Waxed car paint, water beads (not in EGSR07).",
            3.2,
            2.0,
            1420.0,
            360.0,
            58.0,
            14.0,
            -0.40,
            3.5,
            3.3,
            True,
            basis="smooth and hydrophobic: §3.3 'hydrophobic surfaces often produce droplets "
            "with larger elevation angles ... for large inclinations only in the direction "
            "of inclination'",
            **_hydrophobic(**_RIGID),
        ),
        # ------------------------------------------------------------------ non-rigid
        MaterialTarget(
            "paper",
            "non-rigid",
            "Newspaper (EGSR07's non-rigid example; Fig. 15).",
            11.78,
            6.51,
            1519.41,
            342.5,
            63.46,
            22.7,
            -0.609,
            2.0,
            2.8,
            True,
            published=("mu_N", "sigma_N", "mu_v", "sigma_v", "mu_theta", "sigma_theta", "shape_theta"),
            basis="all seven Fig. 12 head-on constants (mu_N phi-term read as -0.09 and "
            "dropped with the other pure-phi terms); 'many more droplets than smooth metal'",
            rigid_counterpart="wood",
            **_SOFT,
        ),
        MaterialTarget(
            "silk",
            "non-rigid",
            "Silk / wool cloth (Fig. 15 wool cap used silk).",
            6.5,
            3.4,
            720.0,
            210.0,
            34.0,
            12.0,
            -0.30,
            1.5,
            2.5,
            False,
            basis="Fig. 15 'the wool cap produces droplets with very low velocities' (the "
            "slowest preset); non-rigid and absorbent: no corona",
            rigid_counterpart="wood",
            **_SOFT,
        ),
        MaterialTarget(
            "umbrella_cloth",
            "non-rigid",
            "Umbrella cloth / waterproof jacket (Fig. 15).",
            2.2,
            1.5,
            1120.0,
            300.0,
            22.0,
            9.0,
            -0.20,
            2.0,
            2.8,
            True,
            basis="Fig. 15 'the jacket produces flatter splashes with fewer droplets'",
            rigid_counterpart="plastic",
            **_SOFT,
        ),
        MaterialTarget(
            "cotton",
            "non-rigid",
            "Cotton fabric, e.g. clothes, awnings (not in EGSR07).",
            8.5,
            4.4,
            1050.0,
            280.0,
            38.0,
            14.0,
            -0.30,
            1.5,
            2.5,
            False,
            basis="non-rigid and absorbent: fewer, slower droplets than rigid rough "
            "materials (§3.3); no corona",
            rigid_counterpart="wood",
            **_SOFT,
        ),
        MaterialTarget(
            "cardboard",
            "non-rigid",
            "Wet cardboard (not in EGSR07).",
            10.4,
            5.5,
            1380.0,
            330.0,
            50.0,
            18.0,
            -0.45,
            2.0,
            2.8,
            True,
            basis="non-rigid like paper (§3.3), slightly stiffer: between paper and wood",
            rigid_counterpart="wood",
            **_SOFT,
        ),
        # ------------------------------------------------------------------ misc
        MaterialTarget(
            "water",
            "misc",
            "Standing water / puddle surface.",
            9.5,
            4.8,
            1650.0,
            420.0,
            62.0,
            16.0,
            -0.40,
            9.0,
            5.0,
            True,
            basis="misc (Fig. 6); a deep film forms the tallest crowns (§3.1 corona splash); "
            "droplets leave the crown rim steeply",
            **_RIGID,
        ),
        MaterialTarget(
            "moss",
            "misc",
            "Moss (soft, absorbent).",
            3.0,
            1.9,
            880.0,
            250.0,
            30.0,
            11.0,
            -0.25,
            1.0,
            2.2,
            False,
            basis="misc (Fig. 6); soft and absorbent: few slow droplets (§3.3 rigidity)",
            **_SOFT,
        ),
        MaterialTarget(
            "mud",
            "misc",
            "Mud (EGSR07's misc. example; Fig. 4).",
            7.53,
            4.30,
            1786.1,
            477.15,
            16.46,
            9.0,
            -0.10,
            3.5,
            3.8,
            True,
            published=("mu_N", "sigma_N", "mu_v", "sigma_v", "mu_theta"),
            basis="Fig. 12 head-on N, v and mu_theta; sigma_theta and shape lost, chosen "
            "for the flat splash mu_theta = 16.5 deg implies",
            **_SOFT,
        ),
        MaterialTarget(
            "leather",
            "misc",
            "Leather, e.g. a basketball (Fig. 15 backyard).",
            6.0,
            3.1,
            1500.0,
            380.0,
            55.0,
            15.0,
            -0.40,
            3.0,
            3.2,
            True,
            basis="treated leather sheds water: hydrophobic (§3.3) - bouncier, and at large "
            "inclination droplets only down-slope",
            **_hydrophobic(**_RIGID),
        ),
        MaterialTarget(
            "grass",
            "misc",
            "Lawn grass (flexible wet blades; not in EGSR07).",
            5.5,
            3.0,
            1100.0,
            300.0,
            45.0,
            15.0,
            -0.30,
            1.0,
            2.2,
            False,
            basis="flexible blades absorb momentum (§3.3 rigidity): fewer, slower droplets; "
            "no continuous film, so no corona",
            **_SOFT,
        ),
    ]
}

#: Qualitative statements of EGSR07 (docs/figure12.md) the presets must obey, in words; the
#: checks are in tests/splash/test_presets.py and :func:`check_orderings`.
ORDERINGS = (
    "brick has the most droplets of all presets (Fig. 14)",
    "brick and concrete: more droplets and faster than wood, plastic, metal, glass, marble",
    "metal: fewer droplets than paper and brick, larger elevation than paper and brick",
    "plastic: fewest droplets of the rigid materials, flatter than metal and brick",
    "silk: the lowest speeds of all presets, below metal and paper",
    "umbrella cloth: flatter and fewer droplets than brick and concrete",
    "non-rigid: fewer droplets and lower speeds than its rigid counterpart",
    "hydrophobic: elevation above the median of the others; at 50 deg up-slope counts "
    "below 10 % of down-slope",
    "inclination: more, faster, flatter droplets toward phi = 0, growing with alpha",
)


def _coefficients(t: MaterialTarget) -> dict[str, np.ndarray]:
    """Exact EGSR07-basis coefficients of a target (module docstring, step 3)."""
    A = _ALPHA_REF
    # s u = a (p - 90) / (50 * 90) = a p / 4500 - a / 50 ;  s^2 u = a^2 p / 225000 - a^2 / 2500.
    su_ap = 1.0 / (A * 90.0)
    s2u_a2p = 1.0 / (A * A * 90.0)

    def count_like(base: float, dir_fraction: float = 1.0) -> np.ndarray:
        # base (1 + g s + g2 s^2 - d s u): terms (1, a, p, ap, a2, p2)
        g, g2, d = t.n_gain, t.n_gain2, t.n_dir * dir_fraction
        return np.array([base, base * (g + d) / A, 0.0, -base * d * su_ap, base * g2 / (A * A), 0.0])

    def speed_like(base: float) -> np.ndarray:
        # base (1 + g s^2 - d s^2 u): terms (1, a, p, ap, a2, p2, a2p, p2a, a3, p3)
        g, d = t.v_gain, t.v_dir
        c = np.zeros(10)
        c[0] = base
        c[4] = base * (g + d) / (A * A)
        c[6] = -base * d * s2u_a2p
        return c

    mu_theta = np.array([t.t0, t.t0 * (t.t_gain - t.t_dir) / A, 0.0, t.t0 * t.t_dir * su_ap, 0.0, 0.0])
    st_dir = 0.3 * t.t_dir
    sigma_theta = np.zeros(10)
    sigma_theta[0] = t.st0
    sigma_theta[1] = -t.st0 * st_dir / A
    sigma_theta[3] = t.st0 * st_dir * su_ap
    return {
        "mu_N": count_like(t.n0),
        "sigma_N": count_like(t.sn0, SIGMA_N_DIR_FRACTION),
        "mu_v": speed_like(t.v0),
        "sigma_v": speed_like(t.sv0),
        "mu_theta": mu_theta,
        "sigma_theta": sigma_theta,
        "shape_theta": np.array([t.xi0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    }


def _provenance(t: MaterialTarget) -> str:
    if t.published:
        head = (
            f"Reconstructed (not the paper's measured coefficients). Head-on constants of "
            f"{', '.join(t.published)} copied exactly from {_FIG12} (docs/figure12.md readings); "
        )
    elif t.name in PAPER_MATERIALS:
        head = (
            "Reconstructed, not measured data: EGSR07 measured this material but its "
            "coefficients are not published ([Web07] is unreachable). Head-on constants chosen "
            "to be consistent with the paper's statements; "
        )
    else:
        head = (
            "Reconstructed, not measured data: the material is not in EGSR07. Head-on "
            "constants chosen by analogy with the paper's materials and statements; "
        )
    return (
        head + f"basis: {t.basis}. Pure-phi terms 0 (head-on isotropy); inclination terms built "
        "from EGSR07 §3.3/§5.2 statements (more, faster, flatter droplets toward phi=0, "
        "speeds rising sharply with alpha) by tools/build_presets.py; crown size assumed."
    )


def target_material(name: str) -> SplashMaterial:
    """The exact 54-coefficient material of a target (validated).

    Parameters
    ----------
    name : str
        A key of :data:`TARGETS`.

    Returns
    -------
    SplashMaterial
    """
    t = TARGETS[name]
    m = SplashMaterial(
        name=t.name,
        category=t.category,
        coefficients=_coefficients(t),
        crown_height_mm=t.crown_height_mm,
        crown_radius_mm=t.crown_radius_mm,
        forms_corona=t.forms_corona,
        provenance=_provenance(t),
        description=t.description,
    )
    m.validate(f"<target {name}>")
    return m


def write_presets(out_dir: Path, names=None) -> list[Path]:
    """Write ``<out_dir>/<name>.toml`` for each target (atomically); returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [target_material(n).save(out_dir / f"{n}.toml") for n in (names or TARGETS)]


def main(argv=None) -> int:
    """Command line: ``python tools/build_presets.py [-o presets/materials]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", type=Path, default=_REPO / "presets" / "materials")
    args = parser.parse_args(argv)
    for path in write_presets(args.out):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
