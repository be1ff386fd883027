#!/usr/bin/env python3
"""Regenerate ``presets/materials/*.toml`` through the measurement-and-fitting pipeline.

For every target of ``tools/build_presets.py`` (``TARGETS``, ``target_material(name)``,
reconstructed from EGSR07 and docs/figure12.md there), this script

1. synthesises a measurement as the paper made one (EGSR07 §4.3, §5.2), but with 20 splashes
   per inclination where the paper took 10 (see ``EVENTS_PER_ALPHA``), at alpha = 0°, 10°,
   ..., 50°, sampled from the target with the project's sampler, keeping the measured half
   phi ∈ [0°, 180°] (``compositor.splash.rig.sample_rows``; the seed of each material is
   fixed: CRC-32 of its name);
2. fits it with ``compositor.splash.fit.fit_material`` (per-20°-sector Gaussian N and v,
   truncation-aware GEV θ, weighted least-squares surfaces of the paper's orders);
3. writes the fitted material, whose provenance says exactly this, with the RMS errors.

Two constraints keep what the targets fix by construction:

* the head-on constants Figure 12 prints legibly (``MaterialTarget.published``: wood,
  plastic, paper, mud) are held at their published values (``fixed_constants``) — with 10-20
  splashes per inclination a free fit moves them by a few percent (wood μN by ~±0.5
  droplets), and they are the only numbers of the paper that survive;
* wood's μv(50°, 0°) = 4206 mm/s, the value docs/figure12.md derives from the published
  α-trend, is held the same way (``PUBLISHED_POINTS_DEG``, an equality constraint);
* the pure-phi terms (p, p², p³) are held at 0 (``isotropic_head_on``), the head-on
  isotropy every target has (build_presets step 2).

The counts are corrected for the droplets the sampler drops (directions into the surface,
redrawn ``max_resample`` times), which the synthetic rows lack by construction.

Everything else — all inclination terms and the unpublished constants — comes from the fit.

Run: ``python tools/regenerate_presets.py [-o presets/materials] [--events 10] [--report DIR]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import sys
import zlib
from pathlib import Path

_REPO = Path(__file__).resolve().parent.parent
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

import numpy as np  # noqa: E402

from compositor._atomic import atomic_write_text  # noqa: E402
from compositor.splash.fit import (  # noqa: E402
    FitResult,
    fit_material,
    plot_fit_report,
)
from compositor.splash.rig import sample_rows  # noqa: E402
from compositor.splash.sampler import sample_splashes  # noqa: E402
from tools.build_presets import TARGETS, target_material  # noqa: E402

#: Inclinations of the synthetic measurement [deg] (EGSR07 measured 0°–50°, §4.3).
ALPHAS_DEG = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0)

#: Values away from the head-on constants that docs/figure12.md reads from Fig. 12 and the target
#: honours exactly: wood's mu_v at (alpha, phi) = (50°, 0°), 4206 mm/s from the published
#: alpha-trend. Held as equality constraints of the fit like the published constants.
PUBLISHED_POINTS_DEG = {"wood": {"mu_v": ((50.0, 0.0),)}}

#: The sampler's redraws of a direction into the surface before it drops a droplet; the
#: fit undoes those drops in the synthetic counts (fit_material(sampler_max_resample=...)),
#: so the preset samples like its target instead of losing the dropped droplets twice.
SAMPLER_MAX_RESAMPLE = inspect.signature(sample_splashes).parameters["max_resample"].default

#: Splashes per inclination. EGSR07 §5.2 measured "over the 10 splashes"; we take 20 because
#: with 10 the sparse non-rigid materials' small alpha = 10° trends sit inside the fit noise:
#: umbrella cloth's down- vs up-slope mu_v difference (45 mm/s in the target) came out -2 mm/s
#: from one 10-splash draw, reversing the paper's "faster toward phi = 0" at that inclination.
EVENTS_PER_ALPHA = 20


def material_seed(name: str) -> int:
    """The fixed seed of a material's synthetic measurement (CRC-32 of its name)."""
    return zlib.crc32(name.encode("utf-8"))


def regenerate(name: str, n_events: int = EVENTS_PER_ALPHA) -> FitResult:
    """Synthetic measurement of target ``name`` → fit → the fitted material (validated).

    Returns
    -------
    FitResult
        ``result.material`` is the preset to write.
    """
    target = target_material(name)
    spec = TARGETS[name]
    seed = material_seed(name)
    rows = sample_rows(target, ALPHAS_DEG, n_events, np.random.default_rng(seed))
    fixed = {k: float(target.coefficients[k][0]) for k in spec.published}
    points = {
        key: [(a, p, float(target.evaluate_raw(key, a, p))) for a, p in pts]
        for key, pts in PUBLISHED_POINTS_DEG.get(name, {}).items()
    }
    result = fit_material(
        rows,
        name,
        target.category,
        crown_height_mm=target.crown_height_mm,
        crown_radius_mm=target.crown_radius_mm,
        forms_corona=target.forms_corona,
        description=target.description,
        fixed_constants=fixed,
        isotropic_head_on=True,
        fixed_points=points,
        sampler_max_resample=SAMPLER_MAX_RESAMPLE,
    )
    rms = ", ".join(f"{k} {v:.2f} %" for k, v in result.rms_percent.items())
    held = (
        f"head-on constants of {', '.join(spec.published)} held at the published values; "
        if spec.published
        else ""
    )
    point_note = "".join(
        f"{key}({a:g}, {p:g}) held at the target's {v:.6g} (docs/figure12.md reading); "
        for key, pts in points.items()
        for a, p, v in pts
    )
    provenance = (
        f"Reconstructed, then fitted (not the paper's measured coefficients). Target: "
        f"tools/build_presets.py ({target.provenance}) "
        f"Coefficients: fitted by tools/regenerate_presets.py with rainify's EGSR07 §5.2 "
        f"pipeline (compositor.splash.fit) to a synthetic measurement of that target - "
        f"{n_events} splashes per inclination at alpha = "
        f"{', '.join(f'{a:g}' for a in ALPHAS_DEG)} deg, measured half phi in [0, 180] deg, "
        f"{rows.n_droplets} droplets, seed {seed} (the sampler's counter-based random stream of "
        f"issue 17, compositor/splash/_stream.py); {held}{point_note}pure-phi terms held at 0 (head-on "
        f"isotropy); counts corrected for the sampler's drops of directions into the surface "
        f"(max_resample {SAMPLER_MAX_RESAMPLE}). Fit RMS errors against the sector estimates: {rms}."
    )
    result = dataclasses.replace(result, material=dataclasses.replace(result.material, provenance=provenance))
    result.material.validate(f"<regenerated {name}>")
    return result


def main(argv=None) -> int:
    """Command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", type=Path, default=_REPO / "presets" / "materials")
    parser.add_argument("--events", type=int, default=EVENTS_PER_ALPHA)
    parser.add_argument("--report", type=Path, default=None, help="folder for NAME_fit.png figures")
    parser.add_argument("names", nargs="*", help="materials (default: all targets)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.names or list(TARGETS)
    results = {}
    for name in names:  # fit everything before writing anything
        results[name] = regenerate(name, args.events)
    for name, result in results.items():
        path = atomic_write_text(args.out / f"{name}.toml", result.material.to_toml())
        if args.report is not None:
            args.report.mkdir(parents=True, exist_ok=True)
            plot_fit_report(result, args.report / f"{name}_fit.png")
        rms = " ".join(f"{k}={v:.1f}%" for k, v in result.rms_percent.items())
        print(f"{path}  {rms}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
