"""Figures of the splash model in the style of EGSR07 (matplotlib, Agg, no pyplot state).

* :func:`material_figure`: for one material and inclination, the sampled distributions
  P_N, P_v, P_theta near phi = 10° and 170° with the model curves (EGSR07 Fig. 7, 9), the
  seven surfaces over (alpha, phi) with sample estimates as black dots (Fig. 10, 11), the
  droplet count around the splash, and a 3D view of droplet trajectories (Fig. 1).
* :func:`contact_sheet`: every preset side by side.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from .._atomic import atomic_write_bytes
from .._constants import GRAVITY_M_S2, SPLASH_SECTOR_DEG
from .model import SURFACE_KEYS, SURFACE_UNITS, SplashMaterial
from .sampler import (
    SplashSample,
    sample_splashes,
    sector_count_pmf,
    sector_speed_pdf,
    sector_theta_pdf,
)

_MODEL_COLOUR = "#d62728"  # the paper draws its fitted models in red
_HIST_COLOUR = "#4a6fa5"

_LABELS = {
    "mu_N": r"$\mu_N$",
    "sigma_N": r"$\sigma_N$",
    "mu_v": r"$\mu_v$",
    "sigma_v": r"$\sigma_v$",
    "mu_theta": r"$\mu_\theta$",
    "sigma_theta": r"$\sigma_\theta$",
    "shape_theta": r"$\Sigma_\theta$",
}


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> None:
    """Render ``fig`` with Agg and write it atomically (format from the extension)."""
    import io

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fmt = os.path.splitext(os.fspath(path))[1].lstrip(".").lower() or "png"
    fig.savefig(buf, format=fmt, dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())


# ---------------------------------------------------------------------- panels
def _sector_counts(s: SplashSample, phi_lo: float) -> np.ndarray:
    """Per-event droplet counts in the sector [phi_lo, phi_lo + 20) of both mirrored halves
    (two observations per event)."""
    a = np.floor((s.phi_deg - phi_lo) / SPLASH_SECTOR_DEG) == 0
    b = np.floor((-s.phi_deg - phi_lo) / SPLASH_SECTOR_DEG) == 0
    ca = np.bincount(s.event[a], minlength=s.n_events)
    cb = np.bincount(s.event[b], minlength=s.n_events)
    return np.concatenate([ca, cb])


def _in_sector(s: SplashSample, phi_lo: float) -> np.ndarray:
    p = np.abs(s.phi_deg)
    return (p >= phi_lo) & (p < phi_lo + SPLASH_SECTOR_DEG)


def _hist_panels(axes, m: SplashMaterial, s: SplashSample, alpha_deg: float, phi_lo: float):
    ax_n, ax_v, ax_t = axes
    centre = phi_lo + 0.5 * SPLASH_SECTOR_DEG
    counts = _sector_counts(s, phi_lo)
    mu_n = float(m.evaluate("mu_N", alpha_deg, centre))
    sd_n = float(m.evaluate("sigma_N", alpha_deg, centre))
    kmax = int(max(counts.max(initial=0), mu_n + 4 * sd_n)) + 1
    k = np.arange(kmax + 1)
    ax_n.hist(
        counts,
        bins=np.arange(kmax + 2) - 0.5,
        density=True,
        color=_HIST_COLOUR,
        alpha=0.75,
        edgecolor="white",
        linewidth=0.4,
    )
    ax_n.plot(k, sector_count_pmf(m, alpha_deg, centre, k), color=_MODEL_COLOUR, lw=1.2, marker="o", ms=3)
    ax_n.set_xlabel("number of droplets N (per 20° sector)")
    ax_n.set_ylabel(r"$P_N$")
    ax_n.set_title(rf"$P_N$   $\phi$ = {centre:.0f}°", fontsize=10)

    sel = _in_sector(s, phi_lo)
    v_mm = s.speed_m_s[sel] * 1e3
    vmax = max(float(np.percentile(v_mm, 99.5)) if v_mm.size else 1.0, 1.0) * 1.1
    grid_v = np.linspace(0, vmax, 300)
    ax_v.hist(
        v_mm,
        bins=40,
        range=(0, vmax),
        density=True,
        color=_HIST_COLOUR,
        alpha=0.75,
        edgecolor="white",
        linewidth=0.4,
    )
    ax_v.plot(
        grid_v, sector_speed_pdf(m, alpha_deg, phi_lo, grid_v * 1e-3) * 1e-3, color=_MODEL_COLOUR, lw=1.6
    )
    ax_v.set_xlabel("velocity v (mm/s)")
    ax_v.set_ylabel(r"$P_v$")
    ax_v.set_title(rf"$P_v$   $\phi$ = {centre:.0f}°", fontsize=10)

    th = s.theta_deg[sel]
    lo = min(float(np.percentile(th, 0.5)) if th.size else 0.0, 0.0)
    hi = max(float(np.percentile(th, 99.5)) if th.size else 90.0, 10.0)
    grid_t = np.linspace(lo, hi, 300)
    ax_t.hist(
        th,
        bins=40,
        range=(lo, hi),
        density=True,
        color=_HIST_COLOUR,
        alpha=0.75,
        edgecolor="white",
        linewidth=0.4,
    )
    ax_t.plot(grid_t, sector_theta_pdf(m, alpha_deg, phi_lo, grid_t), color=_MODEL_COLOUR, lw=1.6)
    ax_t.set_xlabel(r"elevation angle $\theta$ (degrees)")
    ax_t.set_ylabel(r"$P_\theta$")
    ax_t.set_title(rf"$P_\theta$   $\phi$ = {centre:.0f}°", fontsize=10)
    for ax in axes:
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.25)


def _surface_dots(m: SplashMaterial, rng: np.random.Generator, n_events: int = 40):
    """Sample estimates of mu_N, sigma_N, mu_v, sigma_v per (alpha, 20° sector), like the
    black dots of EGSR07 Fig. 10 (alpha = 0..50 in 10° steps, phi = 10..170)."""
    alphas = np.arange(0, 51, 10.0)
    phis = np.arange(0, 180, SPLASH_SECTOR_DEG)
    out = {k: np.full((alphas.size, phis.size), np.nan) for k in ("mu_N", "sigma_N", "mu_v", "sigma_v")}
    for i, a in enumerate(alphas):
        s = sample_splashes(m, a, rng, n_events=n_events)
        for j, lo in enumerate(phis):
            c = _sector_counts(s, lo)
            out["mu_N"][i, j] = c.mean()
            out["sigma_N"][i, j] = c.std(ddof=1)
            v = s.speed_m_s[_in_sector(s, lo)] * 1e3
            if v.size > 2:
                out["mu_v"][i, j] = v.mean()
                out["sigma_v"][i, j] = v.std(ddof=1)
    return alphas, phis + 0.5 * SPLASH_SECTOR_DEG, out


def _surface_panel(ax, m: SplashMaterial, key: str, dots=None) -> None:
    a = np.linspace(0, 50, 26)
    p = np.linspace(0, 180, 37)
    A, P = np.meshgrid(a, p, indexing="ij")
    Z = m.evaluate(key, A, P)
    ax.plot_surface(A, P, Z, cmap="viridis", alpha=0.8, linewidth=0, antialiased=True)
    if dots is not None:
        da, dp, dz = dots
        DA, DP = np.meshgrid(da, dp, indexing="ij")
        ax.scatter(DA.ravel(), DP.ravel(), dz.ravel(), color="black", s=5, depthshade=False)
    ax.set_xlabel(r"$\alpha$ (deg)", fontsize=8, labelpad=-2)
    ax.set_ylabel(r"$\phi$ (deg)", fontsize=8, labelpad=-2)
    ax.set_title(f"{_LABELS[key]}  [{SURFACE_UNITS[key]}]", fontsize=9)
    ax.tick_params(labelsize=6, pad=0)
    ax.view_init(elev=25, azim=-125)


def trajectories(
    s: SplashSample, alpha_deg: float, duration_s: float = 0.12, n_steps: int = 40
) -> list[np.ndarray]:
    """Ballistic droplet paths in the local frame (x_hat, y_hat, -d) [m], each (T, 3).

    Gravity acts along d (still air); a path ends where it meets the inclined surface
    ``n . p = 0`` with ``n = (sin a, 0, cos a)``, or after ``duration_s``.
    """
    t = np.linspace(0, duration_s, n_steps)
    n = np.array([np.sin(np.radians(alpha_deg)), 0.0, np.cos(np.radians(alpha_deg))])
    g = np.array([0.0, 0.0, -GRAVITY_M_S2])
    paths = []
    for v in s.velocity_local_m_s:
        pts = v[None, :] * t[:, None] + 0.5 * g[None, :] * t[:, None] ** 2
        above = pts @ n >= -1e-12
        end = int(np.argmin(above[1:])) + 1 if not above[1:].all() else n_steps
        paths.append(pts[: max(end, 2)])
    return paths


def _trajectory_panel(
    ax, m, s: SplashSample, alpha_deg: float, title: str, small=False, extent_mm=None
) -> None:
    paths = trajectories(s, alpha_deg)
    ax.set_facecolor("black")
    for pane in (ax.xaxis.pane, ax.yaxis.pane, ax.zaxis.pane):
        pane.set_facecolor((0, 0, 0, 1))
        pane.set_edgecolor((0.25, 0.25, 0.25, 1))
    reach = [float(np.abs(pth[:, :2]).max()) for pth in paths]
    ext = float(np.percentile(reach, 90)) * 1e3 if reach else 0.0  # frame most of the splash
    ext = float(extent_mm) if extent_mm else max(ext, 20.0)
    ta = np.tan(np.radians(min(alpha_deg, 80.0)))
    z_lo = -max(0.5, ta) * ext
    segments = []
    for pth in paths:
        mm = pth * 1e3
        outside = (np.abs(mm[:, 0]) > ext) | (np.abs(mm[:, 1]) > ext) | (mm[:, 2] > ext)
        outside |= mm[:, 2] < z_lo
        end = int(np.argmax(outside)) if outside.any() else mm.shape[0]
        if end >= 2:
            segments.append(mm[:end])
    ax.add_collection3d(
        Line3DCollection(segments, colors="white", linewidths=0.5 if small else 0.7, alpha=0.8)
    )
    # The inclined surface patch: plane n . p = 0 through the impact point.
    gx, gy = np.meshgrid(np.linspace(-ext, ext, 2), np.linspace(-ext, ext, 2))
    ax.plot_surface(gx, gy, -ta * gx, color="#8c6d46", alpha=0.45, linewidth=0)
    ax.set_xlim(-ext, ext)
    ax.set_ylim(-ext, ext)
    ax.set_zlim(z_lo, ext)
    ax.set_title(title, fontsize=8 if small else 10, color="black")
    ax.view_init(elev=18, azim=-60)
    if small:
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
    else:
        ax.set_xlabel("x (mm, down-slope)", fontsize=8)
        ax.set_ylabel("y (mm)", fontsize=8)
        ax.set_zlabel("-d (mm, up)", fontsize=8)
        ax.tick_params(labelsize=6)


def _polar_panel(ax, m: SplashMaterial, s: SplashSample, alpha_deg: float) -> None:
    edges = np.arange(-180, 181, SPLASH_SECTOR_DEG)
    counts, _ = np.histogram(s.phi_deg, bins=edges)
    centres = np.radians(0.5 * (edges[1:] + edges[:-1]))
    ax.bar(
        centres,
        counts / s.n_events,
        width=np.radians(SPLASH_SECTOR_DEG) * 0.9,
        color=_HIST_COLOUR,
        alpha=0.75,
    )
    ph = np.linspace(-180, 180, 361)
    ax.plot(np.radians(ph), m.evaluate("mu_N", alpha_deg, ph), color=_MODEL_COLOUR, lw=1.5)
    ax.set_title(r"droplets per sector vs $\phi$ (model $\mu_N$ red)", fontsize=9)
    ax.tick_params(labelsize=7)


def material_figure(
    m: SplashMaterial, alpha_deg: float, rng: np.random.Generator, n_events: int = 200
) -> Figure:
    """The EGSR07-style overview of one material at one inclination.

    Parameters
    ----------
    m : SplashMaterial
    alpha_deg : float
        Inclination [deg].
    rng : numpy.random.Generator
    n_events : int
        Splashes sampled for the histograms.

    Returns
    -------
    matplotlib.figure.Figure
    """
    s = sample_splashes(m, alpha_deg, rng, n_events=n_events)
    fig = Figure(figsize=(18, 15), layout="constrained")
    gs = fig.add_gridspec(4, 5)
    fig.suptitle(
        f"{m.name} ({m.category}) at α = {alpha_deg:g}°: {s.n_droplets / max(n_events, 1):.1f} "
        f"droplets/splash from {n_events} splashes (EGSR07 model; {m.provenance.split('.')[0]})",
        fontsize=11,
    )
    top = [fig.add_subplot(gs[0, i]) for i in range(3)]
    bottom = [fig.add_subplot(gs[1, i]) for i in range(3)]
    _hist_panels(top, m, s, alpha_deg, 0.0)
    _hist_panels(bottom, m, s, alpha_deg, 160.0)
    ax3d = fig.add_subplot(gs[0:2, 3:5], projection="3d")
    few = sample_splashes(m, alpha_deg, rng, n_events=1)
    _trajectory_panel(ax3d, m, few, alpha_deg, f"one simulated splash, α = {alpha_deg:g}°")
    dots = _surface_dots(m, rng)
    for i, key in enumerate(SURFACE_KEYS[:4]):
        ax = fig.add_subplot(gs[2, i], projection="3d")
        da, dp, dz = dots
        _surface_panel(ax, m, key, (da, dp, dz[key]))
    for i, key in enumerate(SURFACE_KEYS[4:]):
        ax = fig.add_subplot(gs[3, i], projection="3d")
        _surface_panel(ax, m, key)
    _polar_panel(fig.add_subplot(gs[2, 4], projection="polar"), m, s, alpha_deg)
    ax_txt = fig.add_subplot(gs[3, 3:5])
    ax_txt.axis("off")
    h = m.head_on()
    lines = ["head-on model (α = 0), 7 numbers:"]
    lines += [f"  {k:<12s} = {h[k]:10.4g}  {SURFACE_UNITS[k]}" for k in SURFACE_KEYS]
    lines += [
        "",
        f"crown at reference impact: H = {m.crown_height_mm:g} mm, R = {m.crown_radius_mm:g} mm"
        f" ({'forms' if m.forms_corona else 'no'} corona)",
        f"dropped into-surface directions: {s.n_dropped}",
        "red: model; bars: samples; black dots: sample estimates per (α, 20° sector)",
    ]
    ax_txt.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=9)
    return fig


def contact_sheet(materials: Sequence[SplashMaterial], alpha_deg: float, rng: np.random.Generator) -> Figure:
    """One page comparing materials: head-on numbers as bars and one 3D splash each.

    Returns
    -------
    matplotlib.figure.Figure
    """
    materials = list(materials)
    order = sorted(
        materials,
        key=lambda m: (
            ["rough", "smooth", "non-rigid", "misc"].index(m.category)
            if m.category in ("rough", "smooth", "non-rigid", "misc")
            else 9,
            m.name,
        ),
    )
    ncol = 6
    nrow = int(np.ceil(len(order) / ncol))
    fig = Figure(figsize=(20, 4.2 + 3.2 * nrow), layout="constrained")
    gs = fig.add_gridspec(1 + nrow, ncol, height_ratios=[1.3] + [1.0] * nrow)
    fig.suptitle(f"rainify splash presets (EGSR07 model) at α = {alpha_deg:g}°", fontsize=13)
    cat_colour = {"rough": "#8c564b", "smooth": "#1f77b4", "non-rigid": "#2ca02c", "misc": "#9467bd"}
    names = [m.name for m in order]
    colours = [cat_colour.get(m.category, "grey") for m in order]
    heads = [m.head_on() for m in order]
    bars = [
        ("droplets per splash (18 μN)", [18 * h["mu_N"] for h in heads]),
        ("mean speed μv (m/s)", [h["mu_v"] / 1e3 for h in heads]),
        ("elevation μθ (deg)", [h["mu_theta"] for h in heads]),
    ]
    for i, (title, vals) in enumerate(bars):
        ax = fig.add_subplot(gs[0, 2 * i : 2 * i + 2])
        ax.bar(np.arange(len(vals)), vals, color=colours)
        ax.set_xticks(np.arange(len(vals)), names, rotation=70, fontsize=7)
        ax.set_title(f"head-on {title}", fontsize=10)
        ax.tick_params(axis="y", labelsize=8)
        ax.grid(axis="y", alpha=0.3)
    for idx, m in enumerate(order):
        ax = fig.add_subplot(gs[1 + idx // ncol, idx % ncol], projection="3d")
        s = sample_splashes(m, alpha_deg, rng, n_events=1)
        _trajectory_panel(
            ax, m, s, alpha_deg, f"{m.name} [{m.category}] N={s.n_droplets}", small=True, extent_mm=100.0
        )
    return fig
