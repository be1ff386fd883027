"""Fitting the EGSR07 splash model to measurement rows (EGSR07 §5.2, docs/design.md §6).

A measurement is a table of droplets, one row each::

    event, alpha_deg, phi_deg, theta_deg, speed_m_s

(phi on the measured half, ``[0°, 180°]``; EGSR07 footnote ¶). The fit follows the paper:

1. per inclination alpha and 20° azimuth sector (EGSR07 §5.2 "bins of size Δφ = 20°"):
   a Gaussian fit of N, the number of droplets per event in the sector (events with no
   droplet in the sector count as zeros), a Gaussian fit of the speeds (truncated to v > 0) and a generalised
   extreme value fit of the elevations (scipy ``genextreme``, ``c = -Σ``, EGSR07 appendix);
2. weighted least-squares polynomial surfaces of the paper's orders over (alpha, phi) in
   degrees, the weights being the inverse squared standard errors of the sector estimates,
   so that sectors with few droplets weigh less; sectors with too few droplets for a fit are
   left out and listed;
3. a :class:`~compositor.splash.model.SplashMaterial` with the 54 coefficients and each
   surface's RMS error.

Two departures from a plain reading of the paper, both to stay faithful to the model the
sampler draws from (docs/design.md §5): counts are fitted as rounded, clipped Gaussians and speeds
as Gaussians truncated to v > 0 (maximum likelihood, not sample moments); and on an
inclined sample the elevations are fitted as a GEV truncated at the surface (a droplet
cannot leave into it), with sectors that lose more than :data:`MAX_TRUNCATED_FRACTION` of
their elevations left out. Surfaces that must be positive (σN, μv, σv, σθ) are held above
a small floor by a constrained solve when the plain one dips below it; constant terms,
single points and the pure-φ terms can be held fixed (:func:`fit_surface`).

An event with no droplet at all still counts (zeros in every sector) when the rows carry a
*marker row* for it: ``event`` and ``alpha_deg`` given, ``phi_deg``, ``theta_deg`` and
``speed_m_s`` all empty. :func:`write_rows_csv` writes such markers for empty events.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import linalg, optimize, special

from .._atomic import atomic_write_text
from .._constants import SPLASH_MAX_MEASURED_INCLINATION_DEG, SPLASH_SECTOR_DEG
from ..errors import InputError, SettingsError
from ._polynomial import TERMS_PER_ORDER, design_matrix

#: Columns every measurement CSV must have (docs/design.md §10).
ROW_COLUMNS = ("event", "alpha_deg", "phi_deg", "theta_deg", "speed_m_s")

#: The seven surfaces and their orders (EGSR07 §5.2). Kept here as well as in
#: :mod:`compositor.splash.model` so this module's numeric core imports without it; the
#: two are checked against each other in tests/fitting.
_SURFACE_KEYS = ("mu_N", "sigma_N", "mu_v", "sigma_v", "mu_theta", "sigma_theta", "shape_theta")
_SURFACE_ORDERS = {
    "mu_N": 2,
    "sigma_N": 2,
    "mu_v": 3,
    "sigma_v": 3,
    "mu_theta": 2,
    "sigma_theta": 3,
    "shape_theta": 2,
}

#: Exponents (alpha power, phi power) of the ten EGSR07 terms, in the paper's order
#: ``(1, a, p, a p, a^2, p^2, a^2 p, p^2 a, a^3, p^3)``.
_TERM_POWERS = ((0, 0), (1, 0), (0, 1), (1, 1), (2, 0), (0, 2), (2, 1), (1, 2), (3, 0), (0, 3))

#: Scales of alpha and phi inside the least-squares solver [deg]: the columns are solved in
#: (alpha / 50°, phi / 180°) so the cubic terms are O(1) rather than O(10^6) (the paper's
#: degree basis spans 1 ... 180³ ≈ 5.8e6, condition number ~1e13); the solution is mapped
#: back to the degree basis exactly, coefficient by coefficient.
_ALPHA_SCALE_DEG = SPLASH_MAX_MEASURED_INCLINATION_DEG
_PHI_SCALE_DEG = 180.0

#: Number of 20° sectors on the measured half [0°, 180°].
N_HALF_SECTORS = int(round(180.0 / SPLASH_SECTOR_DEG))

#: Fewest droplets in a sector for its speed fit (mean and spread of a Gaussian).
MIN_DROPLETS_SPEED = 5

#: Fewest droplets in a sector for its GEV elevation fit (three parameters; with fewer the
#: maximum-likelihood shape is dominated by the two or three extreme samples).
MIN_DROPLETS_GEV = 15

#: Largest fraction of a sector's fitted elevation distribution that the inclined surface may
#: cut off (:func:`elevation_lower_bound_deg`) for the sector to enter the θ surfaces. Beyond
#: it only the upper tail is seen and the truncated GEV fit is ill-posed (location and scale
#: run off together), so such up-slope sectors at large α are left out and reported.
MAX_TRUNCATED_FRACTION = 0.3

#: Fewest events at an inclination for the count fit (a spread needs two).
MIN_EVENTS_COUNT = 2


# ====================================================================== rows
@dataclass(frozen=True)
class MeasurementRows:
    """Droplet rows of one or more measured splashes.

    Attributes
    ----------
    event : (M,) int ndarray
        Event (splash) id of each droplet; unique across the whole set.
    alpha_deg, phi_deg, theta_deg, speed_m_s : (M,) float ndarray
        Inclination [deg], azimuth on the measured half [0°, 180°] [deg], elevation [deg],
        speed [m/s] of each droplet.
    event_alpha_deg : Mapping[int, float]
        Inclination of every event, including events without droplets.
    """

    event: np.ndarray
    alpha_deg: np.ndarray
    phi_deg: np.ndarray
    theta_deg: np.ndarray
    speed_m_s: np.ndarray
    event_alpha_deg: Mapping[int, float] = field(default_factory=dict)

    @property
    def n_droplets(self) -> int:
        return int(self.event.size)

    @property
    def n_events(self) -> int:
        return len(self.event_alpha_deg)

    def alphas_deg(self) -> np.ndarray:
        """The distinct inclinations of the events, sorted [deg]."""
        return np.unique(np.fromiter(self.event_alpha_deg.values(), float))

    @classmethod
    def from_arrays(
        cls, event, alpha_deg, phi_deg, theta_deg, speed_m_s, event_alpha_deg=None
    ) -> MeasurementRows:
        """Rows from arrays; ``event_alpha_deg`` defaults to the events that have droplets."""
        event = np.asarray(event, dtype=np.int64).reshape(-1)
        alpha = np.asarray(alpha_deg, float).reshape(-1)
        ea = {} if event_alpha_deg is None else {int(k): float(v) for k, v in event_alpha_deg.items()}
        for e, a in zip(event.tolist(), alpha.tolist(), strict=True):
            ea.setdefault(e, a)
        return cls(
            event=event,
            alpha_deg=alpha,
            phi_deg=np.asarray(phi_deg, float).reshape(-1),
            theta_deg=np.asarray(theta_deg, float).reshape(-1),
            speed_m_s=np.asarray(speed_m_s, float).reshape(-1),
            event_alpha_deg=ea,
        )


def concat_rows(parts: Sequence[MeasurementRows]) -> MeasurementRows:
    """Join row sets, renumbering events so that ids from different sets never collide."""
    events, alphas, phis, thetas, speeds = [], [], [], [], []
    ea: dict[int, float] = {}
    offset = 0
    for part in parts:
        ids = sorted(part.event_alpha_deg)
        remap = {e: offset + i for i, e in enumerate(ids)}
        for e in ids:
            ea[remap[e]] = part.event_alpha_deg[e]
        events.append(np.array([remap[e] for e in part.event.tolist()], dtype=np.int64))
        alphas.append(part.alpha_deg)
        phis.append(part.phi_deg)
        thetas.append(part.theta_deg)
        speeds.append(part.speed_m_s)
        offset += len(ids)

    def cat(xs, dt):
        return np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)

    return MeasurementRows(
        cat(events, np.int64),
        cat(alphas, float),
        cat(phis, float),
        cat(thetas, float),
        cat(speeds, float),
        ea,
    )


def _parse_number(text: str, path, row_no: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(path, f"row {row_no}: {column} is not a number ({text!r})") from None
    if not math.isfinite(value):
        raise InputError(path, f"row {row_no}: {column} is not a finite number ({text!r})")
    return value


def read_rows_csv(path: str | os.PathLike) -> MeasurementRows:
    """Read a measurement CSV (header row naming at least :data:`ROW_COLUMNS`).

    Extra columns are ignored. A row whose ``phi_deg``, ``theta_deg`` and ``speed_m_s`` are
    all empty marks an event without droplets. Azimuths outside ``[0°, 180°]`` are folded
    onto it by the mirror symmetry ``M(α, -φ) = M(α, φ)`` (docs/design.md §5). Row numbers in
    messages count the header as row 1, as a spreadsheet does.

    Raises
    ------
    InputError
        Missing/empty file, missing columns, a non-numeric or out-of-range value (naming
        the row), an event given two inclinations, or no droplet rows at all.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read: {exc}") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(path, f"is empty; expected a CSV header with {', '.join(ROW_COLUMNS)}")
    reader = csv.reader(io.StringIO("\n".join(lines)))
    header = [h.strip() for h in next(reader)]
    missing = [c for c in ROW_COLUMNS if c not in header]
    if missing:
        raise InputError(
            path,
            f"missing column(s) {', '.join(missing)}; the header must name "
            f"{', '.join(ROW_COLUMNS)} (got {', '.join(header) or 'nothing'})",
        )
    idx = {c: header.index(c) for c in ROW_COLUMNS}
    event, alpha, phi, theta, speed = [], [], [], [], []
    event_alpha: dict[int, float] = {}
    for row_no, row in enumerate(reader, start=2):
        if len(row) < len(header):
            raise InputError(path, f"row {row_no}: has {len(row)} fields, the header has {len(header)}")
        cells = {c: row[i].strip() for c, i in idx.items()}
        ev = _parse_number(cells["event"], path, row_no, "event")
        if ev != int(ev):
            raise InputError(path, f"row {row_no}: event must be an integer ({cells['event']!r})")
        ev = int(ev)
        a = _parse_number(cells["alpha_deg"], path, row_no, "alpha_deg")
        if not 0.0 <= a <= 90.0:
            raise InputError(path, f"row {row_no}: alpha_deg {a:g} is outside 0-90 degrees")
        if ev in event_alpha and event_alpha[ev] != a:
            raise InputError(
                path,
                f"row {row_no}: event {ev} has alpha_deg {a:g} but earlier rows gave {event_alpha[ev]:g}",
            )
        event_alpha[ev] = a
        droplet_cells = (cells["phi_deg"], cells["theta_deg"], cells["speed_m_s"])
        if all(c == "" for c in droplet_cells):
            continue  # marker of an event without droplets
        p = _parse_number(cells["phi_deg"], path, row_no, "phi_deg")
        t = _parse_number(cells["theta_deg"], path, row_no, "theta_deg")
        # The model's GEV can put an elevation past the vertical (θ > 90°: the droplet
        # leaves backwards), so sampled rows may hold it; a measurement never does.
        if not -90.0 <= t <= 180.0:
            raise InputError(path, f"row {row_no}: theta_deg {t:g} is outside -90-180 degrees")
        s = _parse_number(cells["speed_m_s"], path, row_no, "speed_m_s")
        if not s > 0.0:
            raise InputError(path, f"row {row_no}: speed_m_s must be > 0, got {s:g}")
        event.append(ev)
        alpha.append(a)
        phi.append(p)
        theta.append(t)
        speed.append(s)
    if not event:
        raise InputError(path, "has no droplet rows (only a header or empty-event markers)")
    phi_arr = np.abs(np.mod(np.asarray(phi) + 180.0, 360.0) - 180.0)
    return MeasurementRows(
        np.asarray(event, np.int64),
        np.asarray(alpha),
        phi_arr,
        np.asarray(theta),
        np.asarray(speed),
        event_alpha,
    )


def rows_to_csv_text(rows: MeasurementRows, extra: Mapping[str, np.ndarray] | None = None) -> str:
    """The CSV text of ``rows`` (header + one line per droplet + empty-event markers).

    Parameters
    ----------
    rows : MeasurementRows
    extra : Mapping[str, (M,) ndarray], optional
        Further per-droplet columns (e.g. ``rho_px``, ``frame``, ``flags``), written after
        the required ones.
    """
    extra = dict(extra or {})
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow([*ROW_COLUMNS, *extra])
    for i in range(rows.n_droplets):
        cells = [
            int(rows.event[i]),
            f"{rows.alpha_deg[i]:.10g}",
            f"{rows.phi_deg[i]:.10g}",
            f"{rows.theta_deg[i]:.10g}",
            f"{rows.speed_m_s[i]:.10g}",
        ]
        for col in extra.values():
            v = col[i]
            cells.append(f"{v:.10g}" if isinstance(v, (float, np.floating)) else v)
        w.writerow(cells)
    with_droplets = set(rows.event.tolist())
    for ev in sorted(rows.event_alpha_deg):
        if ev not in with_droplets:
            w.writerow([ev, f"{rows.event_alpha_deg[ev]:.10g}", "", "", "", *([""] * len(extra))])
    return out.getvalue()


def write_rows_csv(path, rows: MeasurementRows, extra=None) -> Path:
    """Write ``rows`` as CSV atomically (see :func:`rows_to_csv_text`)."""
    return atomic_write_text(path, rows_to_csv_text(rows, extra))


# ====================================================================== 1-D fits
def fit_rounded_gaussian(counts: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood Gaussian behind integer counts drawn as ``max(0, round(G))``.

    docs/design.md §5 draws a sector's count as ``round(Gaussian(μN, σN))`` clipped at 0, so the
    likelihood of a count k ≥ 1 is ``Φ((k+½-μ)/σ) - Φ((k-½-μ)/σ)`` and of 0 it is
    ``Φ((½-μ)/σ)``. Fitting this (rather than the sample mean and deviation) removes the bias
    that the clipping puts on sparse sectors (plastic: μN = 2.57, σN = 1.73 clips 7 %).

    Parameters
    ----------
    counts : (K,) array_like of int
        Droplets per event in one sector, K ≥ 2.

    Returns
    -------
    (mu, sigma) : tuple of float
        The Gaussian's mean and standard deviation [droplets per sector]. Degenerate data
        (all counts equal) give ``sigma`` = the rounding spread 1/√12 at that value, or for
        all-zero counts ``(0.0, 1/√12)``.
    """
    k = np.asarray(counts, float).reshape(-1)
    if k.size < MIN_EVENTS_COUNT:
        raise ValueError("need at least two counts")
    mean, sd = float(k.mean()), float(k.std(ddof=1))
    if sd == 0.0:
        return (mean, 1.0 / math.sqrt(12.0))
    values, multiplicity = np.unique(k, return_counts=True)
    upper = np.where(values >= 0, values + 0.5, -np.inf)
    lower = np.where(values > 0, values - 0.5, -np.inf)

    def nll(params):
        mu, log_sigma = params
        s = math.exp(log_sigma)
        prob = special.ndtr((upper - mu) / s) - special.ndtr((lower - mu) / s)
        return -float(np.sum(multiplicity * np.log(np.maximum(prob, 1e-300))))

    start = np.array([mean, math.log(max(sd, 0.3))])
    res = optimize.minimize(nll, start, method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-9})
    mu, sigma = float(res.x[0]), float(math.exp(res.x[1]))
    return mu, sigma


def fit_positive_gaussian(speed: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood Gaussian behind samples truncated to ``> 0``.

    Speeds are drawn from Gaussian(μv, σv) truncated to v > 0 (docs/design.md §5), and a real
    droplet's speed is positive too; where σv is a sizeable fraction of μv (large
    inclinations) the sample mean and deviation of such data are biased (up, down). The
    likelihood is ``φ((v-μ)/σ) / (σ Φ(μ/σ))``.

    Parameters
    ----------
    speed : (K,) array_like
        Positive samples (any unit), K ≥ 2.

    Returns
    -------
    (mu, sigma) : tuple of float
        Same unit as the samples.
    """
    v = np.asarray(speed, float).reshape(-1)
    mean, sd = float(v.mean()), float(v.std(ddof=1))
    if sd == 0.0 or mean / sd > 6.0:
        return mean, sd  # truncation below 1e-9: the plain estimate is the MLE
    n, sum_v, sum_v2 = v.size, float(v.sum()), float(np.sum(v * v))

    def nll(params):
        mu, log_sigma = params
        s = math.exp(log_sigma)
        quad = (sum_v2 - 2.0 * mu * sum_v + n * mu * mu) / (2.0 * s * s)
        return quad + n * log_sigma + n * float(special.log_ndtr(mu / s))

    res = optimize.minimize(
        nll,
        np.array([mean, math.log(sd)]),
        method="Nelder-Mead",
        options={"xatol": 1e-8, "fatol": 1e-10, "maxiter": 2000},
    )
    return float(res.x[0]), float(math.exp(res.x[1]))


def _gev_log_pdf_and_cdf(x, loc, scale, shape):
    """log f and F of the GEV (EGSR07 eq. 4) at x; -inf / 0 or 1 outside the support."""
    z = (x - loc) / scale
    if abs(shape) < 1e-7:
        log_t = -z  # Gumbel limit: t^(-1/shape) -> exp(-z)
        y = np.exp(np.minimum(-z, 700.0))
        return -math.log(scale) - z - y, np.exp(-y)
    t = 1.0 + shape * z
    ok = t > 0
    log_t = np.log(np.where(ok, t, 1.0))
    y = np.exp(np.minimum(-log_t / shape, 700.0))
    logpdf = np.where(ok, -math.log(scale) - (1.0 + 1.0 / shape) * log_t - y, -np.inf)
    # Outside the support the CDF is 0 below a lower bound (shape > 0), 1 above an upper one.
    cdf = np.where(ok, np.exp(-y), 0.0 if shape > 0 else 1.0)
    return logpdf, cdf


def gev_start(theta_deg: np.ndarray) -> tuple[float, float, float]:
    """Probability-weighted-moment estimate of (loc, scale, shape) (Hosking, Wallis & Wood 1985).

    Hosking's k is ``-shape``; ``k ≈ 7.8590 c + 2.9554 c²`` with
    ``c = (2 b1 - b0)/(3 b2 - b0) - ln 2 / ln 3``.
    """
    x = np.sort(np.asarray(theta_deg, float))
    n = x.size
    j = np.arange(n)
    b0 = x.mean()
    b1 = np.sum(j / (n - 1) * x) / n
    b2 = np.sum(j * (j - 1) / ((n - 1) * (n - 2)) * x) / n
    c = (2 * b1 - b0) / (3 * b2 - b0) - math.log(2) / math.log(3)
    k = float(np.clip(7.8590 * c + 2.9554 * c * c, -0.9, 0.9))
    if abs(k) < 1e-6:
        scale = (2 * b1 - b0) / math.log(2)
        loc = b0 - 0.5772156649 * scale
    else:
        g = math.gamma(1 + k)
        scale = (2 * b1 - b0) * k / (g * (1 - 2.0 ** (-k)))
        loc = b0 + scale * (g - 1) / k
    return float(loc), float(max(scale, 1e-6)), float(-k)


def fit_gev(theta_deg: np.ndarray, lower_bound_deg: np.ndarray | None = None) -> tuple[float, float, float]:
    """Maximum-likelihood generalised extreme value fit ``F(x; μ, σ, Σ)`` (EGSR07 appendix).

    The same distribution as scipy's ``genextreme(c = -Σ, loc = μ, scale = σ)`` (docs/design.md §5).
    Started from the probability-weighted moments (:func:`gev_start`); the shape is kept in
    [-0.95, 0.95], where the maximum-likelihood estimate exists (Smith 1985).

    On an inclined sample a droplet cannot leave into the surface, so the elevations seen
    in an up-slope sector are the model's GEV *truncated* below
    ``θ_min = atan(-tan α cos φ)`` (the direction ``cosθ(cosφ x̂ + sinφ ŷ) + sinθ(-d)``
    has ``· n > 0``; docs/design.md §5). ``lower_bound_deg`` gives each sample's bound; the
    likelihood is then ``f(θ) / (1 - F(θ_min))``, which recovers the untruncated surfaces
    the sampler draws from.

    Parameters
    ----------
    theta_deg : (K,) array_like
        Elevations [deg], K ≥ 3.
    lower_bound_deg : (K,) array_like, optional
        Truncation bound of each sample [deg]; None or -inf for none.

    Returns
    -------
    (mu, sigma, shape) : tuple of float
        Location [deg], scale [deg], shape factor Σ [1].
    """
    x = np.asarray(theta_deg, float).reshape(-1)
    if x.size < 3:
        raise ValueError("need at least three samples for a GEV fit")
    if float(x.std()) == 0.0:
        return float(x[0]), 0.0, 0.0
    lb = None
    if lower_bound_deg is not None:
        lb = np.asarray(lower_bound_deg, float).reshape(-1)
        if not np.any(np.isfinite(lb) & (lb > x.min() - 90.0)):
            lb = None
    loc0, scale0, shape0 = gev_start(x)

    def nll(params):
        loc, log_scale, shape = params
        if not -0.95 <= shape <= 0.95:
            return 1e300
        scale = math.exp(log_scale)
        logpdf, _ = _gev_log_pdf_and_cdf(x, loc, scale, shape)
        total = float(np.sum(logpdf))
        if not np.isfinite(total):
            return 1e300
        if lb is not None:
            fin = np.isfinite(lb)
            _, cdf_lb = _gev_log_pdf_and_cdf(lb[fin], loc, scale, shape)
            total -= float(np.sum(np.log(np.maximum(1.0 - cdf_lb, 1e-300))))
        return -total

    best = None
    for start_shape in (shape0, 0.0):
        start = np.array([loc0, math.log(scale0), start_shape])
        if nll(start) >= 1e300:
            start[2] = 0.0
            start[0] = x.mean() - 0.5772156649 * scale0
        res = optimize.minimize(
            nll,
            start,
            method="Nelder-Mead",
            options={"xatol": 1e-7, "fatol": 1e-9, "maxiter": 4000, "maxfev": 8000},
        )
        if best is None or res.fun < best.fun:
            best = res
    loc, log_scale, shape = best.x
    return float(loc), float(math.exp(log_scale)), float(shape)


# ====================================================================== sector table
@dataclass(frozen=True)
class SectorTable:
    """Per (alpha, 20° sector) estimates of the seven surface values and their errors.

    Attributes
    ----------
    alpha_deg, phi_deg : (S,) ndarray
        Inclination and sector-centre azimuth [deg] (centres 10°, 30°, ..., 170°).
    n_events, n_droplets : (S,) int ndarray
        Events at that inclination; droplets in the sector over all of them.
    values, stderr : dict[str, (S,) ndarray]
        Estimate and standard error of each surface, paper units; NaN where not fitted.
    excluded : dict[str, list[str]]
        Per surface, why sectors were left out (``"alpha=30 phi=170: 3 droplets"``).
    """

    alpha_deg: np.ndarray
    phi_deg: np.ndarray
    n_events: np.ndarray
    n_droplets: np.ndarray
    values: dict[str, np.ndarray]
    stderr: dict[str, np.ndarray]
    excluded: dict[str, list[str]]


def elevation_lower_bound_deg(alpha_deg: float, phi_deg: np.ndarray) -> np.ndarray:
    """Lowest elevation that leaves an inclined surface, ``atan(-tan α cos φ)`` [deg].

    The launch direction ``cosθ (cosφ x̂ + sinφ ŷ) + sinθ (-d)`` must have ``· n > 0`` with
    ``n = sinα x̂ + cosα (-d)`` (docs/design.md §4–5). -inf for a horizontal sample.
    """
    phi = np.asarray(phi_deg, float)
    if alpha_deg <= 0.0:
        return np.full(phi.shape, -np.inf)
    a = math.radians(min(float(alpha_deg), 89.999))
    return np.degrees(np.arctan(-math.tan(a) * np.cos(np.radians(phi))))


def sector_index(phi_deg: np.ndarray) -> np.ndarray:
    """The 20° sector (0 … 8) of azimuths on the measured half ``[0°, 180°]``."""
    k = np.floor(np.asarray(phi_deg, float) / SPLASH_SECTOR_DEG).astype(np.int64)
    return np.clip(k, 0, N_HALF_SECTORS - 1)


def sector_statistics(rows: MeasurementRows) -> SectorTable:
    """The per-(alpha, sector) fits of EGSR07 §5.2 (Gaussian N and v, GEV θ).

    Speeds are converted to mm/s (paper units). Standard errors: mean ``σ/√n``; standard
    deviation ``σ/√(2(n-1))``; GEV location and scale ``σθ/√n`` and shape ``1/√n`` (the
    leading order of the GEV Fisher information for |Σ| ≲ 0.3, Prescott & Walden 1980,
    used only as relative weights). The GEV fits allow for the truncation by the inclined
    surface (:func:`elevation_lower_bound_deg`, :func:`fit_gev`).
    """
    alphas = rows.alphas_deg()
    events_by_alpha = {a: sorted(e for e, ea in rows.event_alpha_deg.items() if ea == a) for a in alphas}
    sector = sector_index(rows.phi_deg)
    speed_mm_s = rows.speed_m_s * 1000.0
    out_a, out_p, out_ne, out_nd = [], [], [], []
    vals = {k: [] for k in _SURFACE_KEYS}
    errs = {k: [] for k in _SURFACE_KEYS}
    excluded = {k: [] for k in _SURFACE_KEYS}
    for a in alphas:
        evs = events_by_alpha[a]
        ev_pos = {e: i for i, e in enumerate(evs)}
        at_alpha = rows.alpha_deg == a
        for s in range(N_HALF_SECTORS):
            sel = at_alpha & (sector == s)
            phi_c = (s + 0.5) * SPLASH_SECTOR_DEG
            label = f"alpha={a:g} phi={phi_c:g}"
            n_d = int(sel.sum())
            out_a.append(a)
            out_p.append(phi_c)
            out_ne.append(len(evs))
            out_nd.append(n_d)
            counts = np.zeros(len(evs))
            for e in rows.event[sel].tolist():
                counts[ev_pos[e]] += 1
            if len(evs) >= MIN_EVENTS_COUNT:
                mu_n, sd_n = fit_rounded_gaussian(counts)
                vals["mu_N"].append(mu_n)
                vals["sigma_N"].append(sd_n)
                errs["mu_N"].append(sd_n / math.sqrt(len(evs)))
                errs["sigma_N"].append(sd_n / math.sqrt(2.0 * (len(evs) - 1)))
            else:
                for k in ("mu_N", "sigma_N"):
                    vals[k].append(np.nan)
                    errs[k].append(np.nan)
                    excluded[k].append(f"{label}: {len(evs)} event(s)")
            v = speed_mm_s[sel]
            if n_d >= MIN_DROPLETS_SPEED:
                m, sd = fit_positive_gaussian(v)
                vals["mu_v"].append(m)
                vals["sigma_v"].append(sd)
                errs["mu_v"].append(sd / math.sqrt(n_d))
                errs["sigma_v"].append(sd / math.sqrt(2.0 * (n_d - 1)))
            else:
                for k in ("mu_v", "sigma_v"):
                    vals[k].append(np.nan)
                    errs[k].append(np.nan)
                    excluded[k].append(f"{label}: {n_d} droplet(s)")
            cut = 0.0
            if n_d >= MIN_DROPLETS_GEV:
                bound = elevation_lower_bound_deg(a, rows.phi_deg[sel])
                mu_t, sd_t, shape = fit_gev(rows.theta_deg[sel], bound)
                fin = np.isfinite(bound)
                if fin.any() and sd_t > 0:
                    cut = float(np.mean(_gev_log_pdf_and_cdf(bound[fin], mu_t, sd_t, shape)[1]))
            if n_d >= MIN_DROPLETS_GEV and cut <= MAX_TRUNCATED_FRACTION:
                vals["mu_theta"].append(mu_t)
                vals["sigma_theta"].append(sd_t)
                vals["shape_theta"].append(shape)
                errs["mu_theta"].append(sd_t / math.sqrt(n_d))
                errs["sigma_theta"].append(sd_t / math.sqrt(n_d))
                errs["shape_theta"].append(1.0 / math.sqrt(n_d))
            else:
                why = (
                    f"{label}: {n_d} droplet(s)"
                    if n_d < MIN_DROPLETS_GEV
                    else f"{label}: {100 * cut:.0f} % of the elevations cut off by the surface"
                )
                for k in ("mu_theta", "sigma_theta", "shape_theta"):
                    vals[k].append(np.nan)
                    errs[k].append(np.nan)
                    excluded[k].append(why)
    return SectorTable(
        alpha_deg=np.asarray(out_a, float),
        phi_deg=np.asarray(out_p, float),
        n_events=np.asarray(out_ne, np.int64),
        n_droplets=np.asarray(out_nd, np.int64),
        values={k: np.asarray(v, float) for k, v in vals.items()},
        stderr={k: np.asarray(v, float) for k, v in errs.items()},
        excluded=excluded,
    )


# ====================================================================== surfaces
def _column_scales(order: int) -> np.ndarray:
    n = TERMS_PER_ORDER[order]
    return np.array([_ALPHA_SCALE_DEG**i * _PHI_SCALE_DEG**j for i, j in _TERM_POWERS[:n]])


def fit_surface(
    alpha_deg: np.ndarray,
    phi_deg: np.ndarray,
    values: np.ndarray,
    order: int,
    weights: np.ndarray | None = None,
    fixed_constant: float | None = None,
    isotropic_head_on: bool = False,
    positive_floor: float | None = None,
    fixed_points: Sequence[tuple[float, float, float]] = (),
) -> np.ndarray:
    """Weighted least-squares EGSR07 polynomial surface through (alpha, phi, value) points.

    Solved in the scaled variables (alpha/50°, phi/180°) for conditioning and returned in
    the paper's degree basis. Terms whose power of alpha is at least the number of distinct
    inclinations cannot be determined and are set to 0 (e.g. head-on data alone gives only
    the phi terms). ``fixed_constant`` pins the constant term (the head-on value at φ = 0).

    Parameters
    ----------
    alpha_deg, phi_deg, values : (S,) array_like
        The points [deg, deg, surface units]; non-finite values are ignored.
    order : {2, 3}
    weights : (S,) array_like, optional
        Least-squares weights (inverse variances); default 1.
    fixed_constant : float, optional
        Value of the constant coefficient, held fixed.
    isotropic_head_on : bool
        Hold the pure-phi terms (p, p², p³) at 0, so the surface does not depend on phi at
        alpha = 0 (a head-on splash is isotropic, EGSR07 §5.1).
    positive_floor : float, optional
        Keep the surface at or above this value over alpha ∈ [0°, 50°] × phi ∈ [0°, 180°]
        (for a spread or a mean speed, which must be > 0, docs/design.md §5). Only when the plain
        solution dips below it is the fit re-solved as a least-squares problem with those
        linear inequality constraints (SLSQP on a 2.5° × 5° grid); a noisy up-slope sector
        of a material whose counts nearly vanish there otherwise drives σN below 0.
    fixed_points : sequence of (alpha_deg, phi_deg, value)
        Points the surface must pass through exactly (equality constraints, e.g. a
        published value away from the head-on constant).

    Returns
    -------
    (6,) or (10,) ndarray
        The coefficients in EGSR07 order, degree basis.
    """
    a = np.asarray(alpha_deg, float)
    p = np.asarray(phi_deg, float)
    y = np.asarray(values, float)
    w = np.ones_like(y) if weights is None else np.asarray(weights, float)
    ok = np.isfinite(y) & np.isfinite(w) & (w > 0)
    a, p, y, w = a[ok], p[ok], y[ok], w[ok]
    n_terms = TERMS_PER_ORDER[order]
    coeffs = np.zeros(n_terms)
    if y.size == 0:
        if fixed_constant is not None:
            coeffs[0] = fixed_constant
        return coeffs
    scales = _column_scales(order)
    x = design_matrix(a / _ALPHA_SCALE_DEG, p / _PHI_SCALE_DEG, order)
    n_alpha = np.unique(a).size
    n_phi = np.unique(p).size
    free = np.array([i < n_alpha and j < n_phi for i, j in _TERM_POWERS[:n_terms]])
    if isotropic_head_on:
        free &= np.array([not (i == 0 and j > 0) for i, j in _TERM_POWERS[:n_terms]])
    if fixed_constant is not None:
        free[0] = False
        y = y - fixed_constant
    sqrt_w = np.sqrt(w)
    xw = x[:, free] * sqrt_w[:, None]
    yw = y * sqrt_w
    offset = fixed_constant if fixed_constant is not None else 0.0
    # Equality constraints (fixed points) by the null-space method: c = c_p + B z.
    n_free = int(free.sum())
    c_p, basis = np.zeros(n_free), np.eye(n_free)
    if fixed_points:
        fa = np.array([pt[0] for pt in fixed_points], float)
        fp = np.array([pt[1] for pt in fixed_points], float)
        fv = np.array([pt[2] for pt in fixed_points], float)
        e = design_matrix(fa / _ALPHA_SCALE_DEG, fp / _PHI_SCALE_DEG, order)[:, free]
        c_p = np.linalg.lstsq(e, fv - offset, rcond=None)[0]
        basis = linalg.null_space(e)
    xz, yz = xw @ basis, yw - xw @ c_p
    z = np.linalg.lstsq(xz, yz, rcond=None)[0] if basis.shape[1] else np.zeros(0)
    sol = c_p + basis @ z
    if positive_floor is not None and basis.shape[1]:
        ga, gp = surface_grid_deg(21, 37)
        g = design_matrix(ga.ravel() / _ALPHA_SCALE_DEG, gp.ravel() / _PHI_SCALE_DEG, order)[:, free]
        fine_a, fine_p = surface_grid_deg()
        fine = design_matrix(fine_a.ravel() / _ALPHA_SCALE_DEG, fine_p.ravel() / _PHI_SCALE_DEG, order)
        if np.min(fine[:, free] @ sol) + offset < positive_floor:
            # Constraints a little above the floor so that the fine grid clears it too.
            margin = 1.5 * positive_floor - offset
            gz, g0 = g @ basis, g @ c_p
            res = optimize.minimize(
                lambda zz: float(np.sum((xz @ zz - yz) ** 2)),
                z,
                jac=lambda zz: 2.0 * xz.T @ (xz @ zz - yz),
                constraints=[{"type": "ineq", "fun": lambda zz: gz @ zz + g0 - margin, "jac": lambda zz: gz}],
                method="SLSQP",
                options={"maxiter": 500, "ftol": 1e-12},
            )
            sol = c_p + basis @ res.x
    scaled = np.zeros(n_terms)
    scaled[free] = sol
    coeffs = scaled / scales
    if fixed_constant is not None:
        coeffs[0] = fixed_constant
    return coeffs


def relative_rms_percent(fitted: np.ndarray, reference: np.ndarray) -> float:
    """``100 · sqrt(mean((fitted - reference)²) / mean(reference²))`` over finite points.

    This is the relative RMS error used for ``fit_rms_percent`` (EGSR07 §5.2 quotes 3–6 %)
    and for the round-trip tests. It is meaningless for a surface that crosses zero (the GEV
    shape factor); compare those in absolute terms.
    """
    f = np.asarray(fitted, float)
    r = np.asarray(reference, float)
    ok = np.isfinite(f) & np.isfinite(r)
    den = float(np.mean(r[ok] ** 2))
    if den == 0.0:
        return math.inf
    return 100.0 * math.sqrt(float(np.mean((f[ok] - r[ok]) ** 2)) / den)


def surface_grid_deg(n_alpha: int = 51, n_phi: int = 181) -> tuple[np.ndarray, np.ndarray]:
    """(alpha, phi) grid over the measured range [0°, 50°] × [0°, 180°], ``ij`` indexing."""
    return np.meshgrid(
        np.linspace(0.0, SPLASH_MAX_MEASURED_INCLINATION_DEG, n_alpha),
        np.linspace(0.0, 180.0, n_phi),
        indexing="ij",
    )


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit_material` produced.

    Attributes
    ----------
    material : SplashMaterial
        The fitted material (54 coefficients, ``fit_rms_percent``).
    coefficients : dict[str, ndarray]
        The same coefficients, as plain arrays.
    table : SectorTable
        The per-sector estimates the surfaces were fitted to.
    rms_percent, rms_abs : dict[str, float]
        Relative RMS error [%] and absolute RMS error [surface units] of each surface
        against the sector estimates it was fitted to.
    fixed_constants : dict[str, float]
        Constant terms that were held fixed.
    n_events, n_droplets : int
    """

    material: object
    coefficients: dict[str, np.ndarray]
    table: SectorTable
    rms_percent: dict[str, float]
    rms_abs: dict[str, float]
    fixed_constants: dict[str, float]
    n_events: int
    n_droplets: int

    def summary_lines(self) -> list[str]:
        """A plain-text report: RMS per surface and the sectors left out."""
        lines = [f"fitted {self.n_droplets} droplets from {self.n_events} events"]
        n_alpha = np.unique(self.table.alpha_deg).size
        if n_alpha < 4:
            lines.append(
                f"  note: {n_alpha} inclination(s) only; terms in alpha^k with k >= {n_alpha} cannot "
                "be determined and are 0 (a 3rd-order surface needs 4 inclinations)"
            )
        for k in _SURFACE_KEYS:
            fixed = " (constant fixed)" if k in self.fixed_constants else ""
            lines.append(f"  {k:<12s} RMS {self.rms_percent[k]:6.2f} %  ({self.rms_abs[k]:.4g} abs){fixed}")
        groups: dict[tuple, list[str]] = {}
        for k in _SURFACE_KEYS:
            if self.table.excluded[k]:
                groups.setdefault(tuple(self.table.excluded[k]), []).append(k)
        for reasons, keys in groups.items():
            lines.append(f"  {'/'.join(keys)}: left out {len(reasons)} sector(s): " + "; ".join(reasons))
        return lines


#: The spread surface that sets the standard error of each surface's sector estimates.
_SPREAD_OF = {
    "mu_N": "sigma_N",
    "sigma_N": "sigma_N",
    "mu_v": "sigma_v",
    "sigma_v": "sigma_v",
    "mu_theta": "sigma_theta",
    "sigma_theta": "sigma_theta",
    "shape_theta": None,
}


#: Surfaces that must stay > 0 over the measured range (docs/design.md §5; SplashMaterial.validate).
_POSITIVE_KEYS = ("sigma_N", "mu_v", "sigma_v", "sigma_theta")

#: Floor of a positive surface, as a fraction of the largest of its sector estimates.
_POSITIVE_FLOOR_FRACTION = 0.01


def _positive_floor(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    if finite.size == 0 or finite.max() <= 0:
        return None
    return _POSITIVE_FLOOR_FRACTION * float(finite.max())


def _sample_sizes(table: SectorTable, key: str) -> np.ndarray:
    return (table.n_events if key in ("mu_N", "sigma_N") else table.n_droplets).astype(float)


def fit_coefficients(
    table: SectorTable,
    fixed_constants: Mapping[str, float] | None = None,
    isotropic_head_on: bool = False,
    fixed_points: Mapping[str, Sequence[tuple[float, float, float]]] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, float]]:
    """The seven weighted least-squares surfaces through a :class:`SectorTable`.

    Weights are inverse squared standard errors (``σ²/n`` for a mean, ``σ²/(2(n-1))`` for
    a spread, ``1/n`` for the GEV shape), with σ taken from a first, n-weighted fit of the
    spread surface rather than from each sector's own noisy σ̂: weighting by the noisy
    estimate would favour the sectors whose σ̂ came out low and bias the spreads downward.

    Returns
    -------
    coefficients : dict[str, ndarray]
    rms_percent, rms_abs : dict[str, float]
    """
    fixed_constants = dict(fixed_constants or {})
    fixed_points = dict(fixed_points or {})
    a, p = table.alpha_deg, table.phi_deg
    smooth_spread = {}
    for key in ("sigma_N", "sigma_v", "sigma_theta"):
        y = table.values[key]
        n = _sample_sizes(table, key)
        c = fit_surface(
            a,
            p,
            y,
            _SURFACE_ORDERS[key],
            n,
            fixed_constants.get(key),
            isotropic_head_on,
            fixed_points=fixed_points.get(key, ()),
        )
        s = design_matrix(a, p, _SURFACE_ORDERS[key]) @ c
        finite = np.isfinite(y)
        typical = float(np.sqrt(np.mean(y[finite] ** 2))) if finite.any() else 1.0
        smooth_spread[key] = np.maximum(s, 0.1 * typical)
    coeffs, rms_pct, rms_abs = {}, {}, {}
    for key in _SURFACE_KEYS:
        y = table.values[key]
        n = _sample_sizes(table, key)
        spread = smooth_spread[_SPREAD_OF[key]] if _SPREAD_OF[key] else np.ones_like(y)
        if key in ("mu_N", "sigma_N"):
            # Integer counts carry rounding noise 1/sqrt(12) however small σN is; without
            # it the nearly-empty up-slope sectors of a hydrophobic material (σN → 0)
            # would take all the weight.
            spread = np.sqrt(spread**2 + 1.0 / 12.0)
        dof = 2.0 * np.maximum(n - 1.0, 1.0) if key.startswith("sigma_") else n
        w = dof / spread**2
        c = fit_surface(
            a,
            p,
            y,
            _SURFACE_ORDERS[key],
            w,
            fixed_constants.get(key),
            isotropic_head_on,
            positive_floor=_positive_floor(y) if key in _POSITIVE_KEYS else None,
            fixed_points=fixed_points.get(key, ()),
        )
        coeffs[key] = c
        finite = np.isfinite(y)
        fitted = design_matrix(a, p, _SURFACE_ORDERS[key]) @ c
        rms_pct[key] = relative_rms_percent(fitted[finite], y[finite]) if finite.any() else math.nan
        rms_abs[key] = (
            float(np.sqrt(np.mean((fitted[finite] - y[finite]) ** 2))) if finite.any() else math.nan
        )
    return coeffs, rms_pct, rms_abs


def fit_material(
    rows: MeasurementRows,
    name: str,
    category: str = "misc",
    *,
    crown_height_mm: float = 0.0,
    crown_radius_mm: float = 0.0,
    forms_corona: bool = False,
    provenance: str | None = None,
    description: str = "",
    fixed_constants: Mapping[str, float] | None = None,
    isotropic_head_on: bool = False,
    fixed_points: Mapping[str, Sequence[tuple[float, float, float]]] | None = None,
    sampler_max_resample: int | None = None,
) -> FitResult:
    """Fit a :class:`~compositor.splash.model.SplashMaterial` to measurement rows.

    Parameters
    ----------
    rows : MeasurementRows
        At least two events; for the full α-dependence, at least four inclinations (a
        3rd-order surface in α needs four; with fewer the undeterminable α-powers are 0).
    name, category : str
        The material's name and EGSR07 Fig. 6 class.
    crown_height_mm, crown_radius_mm, forms_corona :
        Crown parameters, which a light-sheet measurement does not give (EGSR07 measures
        them from side views, §4.2); default: no crown.
    provenance : str, optional
        Default: "fitted by rainify fit (EGSR07 §5.2) to N droplets of K events at α = …".
    fixed_constants : Mapping[str, float], optional
        Constant coefficients to hold fixed (e.g. published head-on values).
    isotropic_head_on : bool
        Hold every surface's pure-phi terms at 0 (see :func:`fit_surface`).
    fixed_points : Mapping[str, sequence of (alpha_deg, phi_deg, value)], optional
        Per surface, points it must pass through exactly (:func:`fit_surface`).
    sampler_max_resample : int, optional
        For rows made by :func:`~compositor.splash.sampler.sample_splashes` (synthetic
        measurements): its ``max_resample``. The counts are then corrected for the droplets
        the sampler drops after that many redraws into the surface
        (:func:`correct_counts_for_sampler_drops`), so that the fitted material samples like
        the one the rows came from. Leave unset for real measurements.

    Returns
    -------
    FitResult

    Raises
    ------
    SettingsError
        Fewer than two events, or an inclination outside 0–90°.
    """
    from .model import SplashMaterial

    if rows.n_events < MIN_EVENTS_COUNT:
        raise SettingsError(f"fitting needs at least {MIN_EVENTS_COUNT} events, got {rows.n_events}")
    alphas = rows.alphas_deg()
    if alphas.size and (alphas.min() < 0.0 or alphas.max() > 90.0):
        raise SettingsError(f"inclinations must be within 0-90 degrees, got {alphas.tolist()}")
    table = sector_statistics(rows)
    coeffs, rms_pct, rms_abs = fit_coefficients(table, fixed_constants, isotropic_head_on, fixed_points)
    if sampler_max_resample is not None:
        table = correct_counts_for_sampler_drops(table, coeffs, int(sampler_max_resample))
        coeffs, rms_pct, rms_abs = fit_coefficients(table, fixed_constants, isotropic_head_on, fixed_points)
    if provenance is None:
        provenance = (
            f"fitted by rainify fit (EGSR07 §5.2: per-20°-sector Gaussian N and v, GEV θ, "
            f"weighted least-squares surfaces) to {rows.n_droplets} droplets of "
            f"{rows.n_events} events at alpha = {', '.join(f'{a:g}' for a in alphas)} deg"
        )
    material = SplashMaterial(
        name=name,
        category=category,
        coefficients=coeffs,
        crown_height_mm=crown_height_mm,
        crown_radius_mm=crown_radius_mm,
        forms_corona=forms_corona,
        provenance=provenance,
        description=description,
        fit_rms_percent={k: round(v, 3) for k, v in rms_pct.items()},
    )
    return FitResult(
        material=material,
        coefficients=coeffs,
        table=table,
        rms_percent=rms_pct,
        rms_abs=rms_abs,
        fixed_constants=dict(fixed_constants or {}),
        n_events=rows.n_events,
        n_droplets=rows.n_droplets,
    )


#: Smallest kept fraction for which a sector's counts are corrected for sampler drops; below
#: it the sector is left out of the count surfaces (most of its droplets never appear).
MIN_KEPT_FRACTION = 0.5


def sampler_kept_fraction(
    coefficients: Mapping[str, np.ndarray], alpha_deg: float, phi_lo_deg: float, max_resample: int
) -> float:
    """Fraction of a sector's droplets the sampler keeps on an inclined surface.

    :func:`~compositor.splash.sampler.sample_splashes` redraws a direction into the surface
    (θ below ``θ_min(φ) = atan(-tan α cos φ)``) up to ``max_resample`` times and then drops
    the droplet, so a droplet is lost with probability ``F(θ_min)^(max_resample + 1)``, F the
    GEV of the θ surfaces (evaluated at α clipped to 50°, as the sampler does). Averaged over
    φ uniform in the 20° sector starting at ``phi_lo_deg``.
    """
    from .._constants import SPLASH_MAX_MEASURED_INCLINATION_DEG as A_MAX

    if alpha_deg <= 0.0:
        return 1.0
    phi = phi_lo_deg + SPLASH_SECTOR_DEG * (np.arange(16) + 0.5) / 16
    a = min(float(alpha_deg), A_MAX)
    loc = design_matrix(a, phi, _SURFACE_ORDERS["mu_theta"]) @ coefficients["mu_theta"]
    scale = np.maximum(
        design_matrix(a, phi, _SURFACE_ORDERS["sigma_theta"]) @ coefficients["sigma_theta"], 1e-3
    )
    shape = design_matrix(a, phi, _SURFACE_ORDERS["shape_theta"]) @ coefficients["shape_theta"]
    bound = elevation_lower_bound_deg(float(alpha_deg), phi)
    cdf = np.array(
        [_gev_log_pdf_and_cdf(bound[i : i + 1], loc[i], scale[i], shape[i])[1][0] for i in range(phi.size)]
    )
    return float(np.mean(1.0 - cdf ** (max_resample + 1)))


def correct_counts_for_sampler_drops(
    table: SectorTable, coefficients: Mapping[str, np.ndarray], max_resample: int
) -> SectorTable:
    """Undo the sampler's droplet drops in the count estimates of a :class:`SectorTable`.

    A sector whose droplets are kept with probability k (:func:`sampler_kept_fraction`)
    shows binomially thinned counts, mean ``k μ`` and variance ``k² σ² + k (1 - k) μ``;
    this inverts that for (μN, σN). Sectors with ``k <`` :data:`MIN_KEPT_FRACTION` are left
    out of the count fits and listed.
    """
    values = {k: v.copy() for k, v in table.values.items()}
    excluded = {k: list(v) for k, v in table.excluded.items()}
    for s in range(table.alpha_deg.size):
        a, p = float(table.alpha_deg[s]), float(table.phi_deg[s])
        kept = sampler_kept_fraction(coefficients, a, p - 0.5 * SPLASH_SECTOR_DEG, max_resample)
        mu, sd = values["mu_N"][s], values["sigma_N"][s]
        if not np.isfinite(mu) or kept >= 1.0:
            continue
        if kept < MIN_KEPT_FRACTION:
            values["mu_N"][s] = values["sigma_N"][s] = np.nan
            for key in ("mu_N", "sigma_N"):
                excluded[key].append(
                    f"alpha={a:g} phi={p:g}: the sampler keeps only {100 * kept:.0f} % of its droplets"
                )
            continue
        mu_true = mu / kept
        var = max(sd * sd - kept * (1.0 - kept) * mu_true, 0.0) / (kept * kept)
        values["mu_N"][s] = mu_true
        values["sigma_N"][s] = math.sqrt(max(var, 1.0 / 12.0 / (kept * kept)))
    return dataclasses.replace(table, values=values, excluded=excluded)


# ====================================================================== report figure
def plot_fit_report(result: FitResult, path: str | os.PathLike) -> Path:
    """The report figure: measured sector values as dots over the fitted surfaces.

    Like EGSR07 Fig. 10–11: one 3-D panel per surface over (alpha, phi) in degrees, the
    fitted polynomial as a wireframe, the sector estimates as dots (hollow where left
    out of the fit), the RMS error in the title; a text panel lists the left-out sectors.
    Written atomically with matplotlib's Agg backend (format from the suffix).
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    path = Path(path)
    a_grid, p_grid = surface_grid_deg(26, 37)
    fig = plt.figure(figsize=(16, 9))
    titles = {
        "mu_N": "μN [droplets / 20°]",
        "sigma_N": "σN [droplets / 20°]",
        "mu_v": "μv [mm/s]",
        "sigma_v": "σv [mm/s]",
        "mu_theta": "μθ [deg]",
        "sigma_theta": "σθ [deg]",
        "shape_theta": "Σθ [1]",
    }
    t = result.table
    for i, key in enumerate(_SURFACE_KEYS):
        ax = fig.add_subplot(2, 4, i + 1, projection="3d")
        z = design_matrix(a_grid, p_grid, _SURFACE_ORDERS[key]) @ result.coefficients[key]
        ax.plot_wireframe(a_grid, p_grid, z, rstride=3, cstride=3, color="tab:red", linewidth=0.6)
        y = t.values[key]
        ok = np.isfinite(y)
        ax.scatter(t.alpha_deg[ok], t.phi_deg[ok], y[ok], color="black", s=8, depthshade=False)
        ax.set_xlabel("α [deg]")
        ax.set_ylabel("φ [deg]")
        ax.set_title(f"{titles[key]}  RMS {result.rms_percent[key]:.2f} %", fontsize=9)
        ax.tick_params(labelsize=7)
    ax = fig.add_subplot(2, 4, 8)
    ax.axis("off")
    lines = [f"material: {result.material.name}", *result.summary_lines()]
    wrapped = []
    for line in lines:
        while len(line) > 70:
            wrapped.append(line[:70])
            line = "    " + line[70:]
        wrapped.append(line)
    ax.text(0.0, 1.0, "\n".join(wrapped[:40]), va="top", family="monospace", fontsize=6)
    fig.tight_layout()
    from .plots import save_figure

    try:
        save_figure(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return path
