"""The light-sheet rig of EGSR07 §4.1 (Fig. 3–4): its geometry, its file, and a virtual copy.

Geometry (docs/design.md §6). A camera looks straight down at the sample; a horizontal sheet of
light lies ``h = sheet_depth_m`` below the impact point, at ``z_l = sheet_distance_m`` from
the camera, on one side of the sample only (EGSR07 footnote ¶: ``y > 0``). A splash droplet
leaving the impact point with velocity ``(v_x, v_y, v_z)`` in the sample's local frame
``(x_hat, y_hat, -d)`` (x_hat down-slope, EGSR07 φ = 0; -d up) follows the drag-free
parabola of EGSR07 eq. 1 and crosses the sheet at

    t = (v_z + sqrt(v_z² + 2 g h)) / g,   (X, Y) = (v_x, v_y) t.

The camera images the sheet plane with a uniform scale ``f / z_l`` px/m around the *impact
centre*, the image of the point of the sheet straight below the impact:

    u = u_c + (f / z_l) X,   v = v_c - (f / z_l) Y,

(image rows grow downward, so ``y_hat`` points up the image). This is the model behind the
paper's ``D = z_l ρ / f``; the camera's parallax between the impact point and the sheet
(``h ≪ z_l``) is neglected, as the paper does.

Marking the impact. The measurement needs the impact frame ``n_i`` and the impact centre.
A rig file may give them (``impact_frame``, ``impact_centre_px``). Otherwise they are
detected from an *impact flash*: the drop generator's trigger fires a short strobe (an LED
aimed at the impact point, or the impacting drop's own glint in it) in the frame of the
impact, which shows as one large bright blob centred on the impact centre — much larger
than a droplet's dot. The virtual rig draws exactly this marker; a real rig needs the
same kind of trigger (EGSR07 does not say how they found ``n_i``).

The virtual rig (:func:`simulate_lightsheet`) is the forward model of the apparatus: model
droplets → parabolas → sheet crossings → frames at the rig's resolution and rate (default
640×480 at 60 fps, the paper's camera) with Gaussian dots, a static background, sensor
noise, the one-sided sheet, a finite sheet thickness (a crossing that straddles a frame
boundary leaves a dot in both frames: a *split*) and dots that overlap (*merges*). The
sample itself is assumed small: trajectories are not intersected with it.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import special

from .._atomic import atomic_target, atomic_write_bytes, atomic_write_text
from .._constants import GRAVITY_M_S2
from ..errors import InputError, SettingsError
from .fit import MeasurementRows

#: Rig fields a rig file must give (EGSR07 §4.2: f, z_l, h, ω; plus the frame size and
#: which side of the sample the sheet lies on).
REQUIRED_RIG_FIELDS = (
    "focal_px",
    "sheet_distance_m",
    "sheet_depth_m",
    "fps",
    "width",
    "height",
    "sheet_side",
)

#: Optional detection settings of a rig file's ``[detection]`` table.
DETECTION_FIELDS = (
    "threshold_sigma",
    "min_threshold",
    "min_dot_area_px",
    "flash_min_area_px",
    "split_radius_px",
    "merge_flux_ratio",
)

#: Sheet sides: the sheet lies on the ``y > 0`` or ``y < 0`` half of the sample's frame.
SHEET_SIDES = ("+y", "-y")


@dataclass(frozen=True)
class DetectionSettings:
    """Thresholds of the dot detector (:mod:`compositor.splash.measure`).

    Attributes
    ----------
    threshold_sigma : float
        A pixel is foreground when it exceeds the background by this many noise sigmas...
    min_threshold : float
        ...and by at least this many grey levels (8-bit scale).
    min_dot_area_px : int
        Components smaller than this are noise.
    flash_min_area_px : int
        A component at least this large is an impact flash, not a droplet.
    split_radius_px : float
        Dots in consecutive frames closer than this are one droplet seen twice (split).
    merge_flux_ratio : float
        A single-peaked dot this many times brighter than the median dot holds
        ``round(flux / median)`` unresolved droplets.
    """

    threshold_sigma: float = 6.0
    min_threshold: float = 8.0
    min_dot_area_px: int = 2
    flash_min_area_px: int = 120
    split_radius_px: float = 2.0
    merge_flux_ratio: float = 1.75


@dataclass(frozen=True)
class LightSheetRig:
    """Geometry and timing of a light-sheet rig (EGSR07 §4.1–4.2).

    Attributes
    ----------
    focal_px : float
        Camera focal length f [px].
    sheet_distance_m : float
        Distance z_l from the camera to the light sheet [m].
    sheet_depth_m : float
        Vertical distance h of the sheet below the impact point [m].
    fps : float
        Frame rate ω [1/s].
    width, height : int
        Frame size [px].
    sheet_side : {"+y", "-y"}
        Half of the sample's frame the sheet lights.
    impact_frame : tuple of int, optional
        Frame index of each impact (one per event), when known; else detected.
    impact_centre_px : (float, float), optional
        Impact centre (u, v) in continuous pixel coordinates (pixel centres at +0.5),
        when known; else detected.
    detection : DetectionSettings
    """

    focal_px: float = 400.0
    sheet_distance_m: float = 1.0
    sheet_depth_m: float = 0.02
    fps: float = 60.0
    width: int = 640
    height: int = 480
    sheet_side: str = "+y"
    impact_frame: tuple[int, ...] | None = None
    impact_centre_px: tuple[float, float] | None = None
    detection: DetectionSettings = field(default_factory=DetectionSettings)

    def __post_init__(self) -> None:
        for name in ("focal_px", "sheet_distance_m", "sheet_depth_m", "fps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise SettingsError(f"rig {name} must be a positive number, got {v!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 16):
                raise SettingsError(f"rig {name} must be an integer >= 16, got {v!r}")
        if self.sheet_side not in SHEET_SIDES:
            raise SettingsError(f"rig sheet_side must be '+y' or '-y', got {self.sheet_side!r}")

    @property
    def metres_per_px(self) -> float:
        """Size of one pixel on the sheet plane, z_l / f [m/px]."""
        return self.sheet_distance_m / self.focal_px

    def default_impact_centre_px(self) -> tuple[float, float]:
        """Where the virtual rig puts the impact: centred in x, 20 px from the unlit edge."""
        v = self.height - 20.0 if self.sheet_side == "+y" else 20.0
        return (self.width / 2.0, v)

    def to_dict(self) -> dict:
        d = {
            "focal_px": float(self.focal_px),
            "sheet_distance_m": float(self.sheet_distance_m),
            "sheet_depth_m": float(self.sheet_depth_m),
            "fps": float(self.fps),
            "width": int(self.width),
            "height": int(self.height),
            "sheet_side": self.sheet_side,
        }
        if self.impact_frame is not None:
            d["impact_frame"] = [int(n) for n in self.impact_frame]
        if self.impact_centre_px is not None:
            d["impact_centre_px"] = [float(x) for x in self.impact_centre_px]
        d["detection"] = {k: getattr(self.detection, k) for k in DETECTION_FIELDS}
        return d

    def to_toml(self) -> str:
        import tomli_w

        header = (
            "# rainify light-sheet rig (EGSR07 §4.1-4.2). focal_px: f [px]; sheet_distance_m: z_l;\n"
            "# sheet_depth_m: h below the impact; fps: omega; sheet_side: '+y' or '-y'.\n"
            "# Optional: impact_frame (int or list, one per event), impact_centre_px = [u, v];\n"
            "# without them the impact flash is detected.\n"
        )
        return header + tomli_w.dumps(self.to_dict())

    def save(self, path) -> Path:
        return atomic_write_text(path, self.to_toml())


def _number(data: Mapping, key: str, path, *, integer: bool = False):
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(path, f"{key}: must be a number, got {v!r}")
    if integer:
        if v != int(v):
            raise InputError(path, f"{key}: must be an integer, got {v!r}")
        return int(v)
    return float(v)


def rig_from_dict(data: Mapping, path: str | os.PathLike = "<rig>") -> LightSheetRig:
    """A :class:`LightSheetRig` from the rig-file layout, naming ``path`` in every error."""
    missing = [k for k in REQUIRED_RIG_FIELDS if k not in data]
    if missing:
        raise InputError(
            path, f"missing field(s) {', '.join(missing)} (a rig file needs {', '.join(REQUIRED_RIG_FIELDS)})"
        )
    allowed = set(REQUIRED_RIG_FIELDS) | {"impact_frame", "impact_centre_px", "detection"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise InputError(path, f"unknown field(s) {', '.join(unknown)}")
    kw: dict = {}
    for key in ("focal_px", "sheet_distance_m", "sheet_depth_m", "fps"):
        kw[key] = _number(data, key, path)
        if not (math.isfinite(kw[key]) and kw[key] > 0):
            raise InputError(path, f"{key}: must be > 0, got {kw[key]:g}")
    for key in ("width", "height"):
        kw[key] = _number(data, key, path, integer=True)
        if kw[key] < 16:
            raise InputError(path, f"{key}: must be at least 16 px, got {kw[key]}")
    if data["sheet_side"] not in SHEET_SIDES:
        raise InputError(path, f"sheet_side: must be '+y' or '-y', got {data['sheet_side']!r}")
    kw["sheet_side"] = data["sheet_side"]
    if "impact_frame" in data:
        frames = data["impact_frame"]
        frames = frames if isinstance(frames, list) else [frames]
        if not frames or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in frames):
            raise InputError(path, "impact_frame: must be a frame index >= 0 or a list of them")
        if any(b <= a for a, b in zip(frames, frames[1:], strict=False)):
            raise InputError(path, "impact_frame: the frames must increase")
        kw["impact_frame"] = tuple(frames)
    if "impact_centre_px" in data:
        c = data["impact_centre_px"]
        if not (
            isinstance(c, list)
            and len(c) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in c)
        ):
            raise InputError(path, "impact_centre_px: must be a list [u, v] of two numbers")
        kw["impact_centre_px"] = (float(c[0]), float(c[1]))
    det = data.get("detection", {})
    if not isinstance(det, Mapping):
        raise InputError(path, "detection: must be a table")
    bad = sorted(set(det) - set(DETECTION_FIELDS))
    if bad:
        raise InputError(path, f"detection: unknown field(s) {', '.join(bad)}")
    det_kw = {}
    defaults = DetectionSettings()
    for key in det:
        integer = isinstance(getattr(defaults, key), int)
        det_kw[key] = _number(det, key, path, integer=integer)
        if not det_kw[key] > 0:
            raise InputError(path, f"detection.{key}: must be > 0")
    kw["detection"] = DetectionSettings(**det_kw)
    try:
        return LightSheetRig(**kw)
    except SettingsError as exc:
        raise InputError(path, str(exc)) from None


def load_rig(path: str | os.PathLike) -> LightSheetRig:
    """Read a rig TOML file (fields: :data:`REQUIRED_RIG_FIELDS`, optional impact fields).

    Raises
    ------
    InputError
        Missing file, bad TOML, a missing or wrong field (named).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"not valid TOML: {exc}") from None
    return rig_from_dict(data, path)


# ====================================================================== pure geometry
def sheet_crossing(
    velocity_local_m_s: np.ndarray, sheet_depth_m: float, gravity_m_s2: float = GRAVITY_M_S2
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where and when drag-free droplets from the impact point cross the sheet (EGSR07 eq. 1).

    Parameters
    ----------
    velocity_local_m_s : (M, 3) ndarray
        Initial velocities in (x_hat, y_hat, up) coordinates [m/s].
    sheet_depth_m : float
        h, the sheet's depth below the impact point [m].
    gravity_m_s2 : float

    Returns
    -------
    time_s : (M,) ndarray
        Flight time to the sheet [s] (the positive root of ½ g t² - v_z t - h = 0).
    x_m, y_m : (M,) ndarray
        Crossing point relative to the impact point's plumb line [m].
    vz_cross_m_s : (M,) ndarray
        Vertical velocity at the crossing [m/s] (negative: downward).
    """
    v = np.asarray(velocity_local_m_s, float)
    vz = v[:, 2]
    t = (vz + np.sqrt(vz * vz + 2.0 * gravity_m_s2 * sheet_depth_m)) / gravity_m_s2
    return t, v[:, 0] * t, v[:, 1] * t, vz - gravity_m_s2 * t


def sheet_to_pixel(rig: LightSheetRig, x_m, y_m, centre_px) -> tuple[np.ndarray, np.ndarray]:
    """Image coordinates (u, v) [px] of sheet points (x, y) [m] around the impact centre."""
    s = 1.0 / rig.metres_per_px
    return centre_px[0] + s * np.asarray(x_m, float), centre_px[1] - s * np.asarray(y_m, float)


def droplet_kinematics(
    rho_px: np.ndarray,
    flight_time_s: np.ndarray,
    rig: LightSheetRig,
    gravity_m_s2: float = GRAVITY_M_S2,
) -> tuple[np.ndarray, np.ndarray]:
    """Speed and elevation from a sheet crossing (EGSR07 §4.2, docs/design.md §6).

    ``D = z_l ρ / f``, ``v_x = D / t``, ``v_y = (½ g t² - h) / t``, ``v = |(v_x, v_y)|``,
    ``θ = atan2(v_y, v_x)``.

    Parameters
    ----------
    rho_px : (M,) array_like
        Radial distance of the crossing from the impact centre [px].
    flight_time_s : (M,) array_like
        Time from impact to crossing [s], > 0.
    rig : LightSheetRig

    Returns
    -------
    speed_m_s, theta_deg : (M,) ndarray
    """
    t = np.asarray(flight_time_s, float)
    d_m = rig.metres_per_px * np.asarray(rho_px, float)
    vx = d_m / t
    vy = (0.5 * gravity_m_s2 * t * t - rig.sheet_depth_m) / t
    return np.hypot(vx, vy), np.degrees(np.arctan2(vy, vx))


# ====================================================================== virtual rig
@dataclass(frozen=True)
class RigRendering:
    """How the virtual rig draws frames (8-bit grey levels).

    Attributes
    ----------
    dot_sigma_px : float
        Standard deviation of a droplet's Gaussian dot [px] (a sub-millimetre droplet is
        smaller than a pixel at 2.5 mm/px; the dot is the optics' blur).
    dot_peak : float
        Peak grey level of a full, in-focus dot above the background.
    dot_brightness_spread : float
        Dot brightness is ``dot_peak × U(1 - s, 1 + s)`` (droplet size varies).
    background_level, background_gradient, background_pattern_sigma : float
        Static background: a level, a left-to-right ramp and fixed-pattern noise [grey].
    noise_sigma : float
        Temporal sensor noise [grey levels].
    flash_sigma_px, flash_peak : float
        The impact flash's blob (see the module docstring).
    sheet_thickness_m : float
        Thickness of the light sheet; a droplet is lit for ``thickness / |v_z|``.
    exposure_fraction : float
        Shutter open time as a fraction of the frame interval (1 = open all the time).
    lead_frames, gap_frames : int
        Frames before the first impact; frames between the last crossing of an event and
        the next impact (and after the last event).
    """

    dot_sigma_px: float = 1.2
    dot_peak: float = 160.0
    dot_brightness_spread: float = 0.2
    background_level: float = 12.0
    background_gradient: float = 6.0
    background_pattern_sigma: float = 1.0
    noise_sigma: float = 2.0
    flash_sigma_px: float = 4.0
    flash_peak: float = 240.0
    sheet_thickness_m: float = 2.0e-3
    exposure_fraction: float = 1.0
    lead_frames: int = 3
    gap_frames: int = 3


@dataclass(frozen=True)
class LightSheetVideo:
    """A simulated light-sheet video and its ground truth.

    Attributes
    ----------
    frames : (F, H, W) uint8 ndarray
        The video.
    rig : LightSheetRig
        The rig (impact fields unset: a measurement detects them).
    impact_frame : (E,) int ndarray
        Frame of each impact.
    impact_centre_px : (float, float)
    alpha_deg : float
    truth : dict[str, ndarray]
        One entry per droplet visible in the video (lit side, inside the frame): ``event``,
        ``phi_deg``, ``theta_deg``, ``speed_m_s``, ``flight_time_s``, ``u_px``, ``v_px``,
        ``frame`` (the frame holding the middle of the crossing), ``n_frames`` (frames it
        shows in: 2 for a split), ``rho_px``.
    n_sampled, n_unlit, n_outside, n_unexposed : int
        Droplets sampled; on the unlit side; crossing outside the frame; lit only while the
        shutter was closed.
    n_dropped : int
        Droplets the sampler dropped (directions into the surface).
    """

    frames: np.ndarray
    rig: LightSheetRig
    impact_frame: np.ndarray
    impact_centre_px: tuple[float, float]
    alpha_deg: float
    truth: dict[str, np.ndarray]
    n_sampled: int
    n_unlit: int
    n_outside: int
    n_unexposed: int
    n_dropped: int


def _pixel_gaussian_1d(edges_lo: np.ndarray, centre: float, sigma: float) -> np.ndarray:
    """Integral of a unit Gaussian over pixels [lo, lo + 1)."""
    s = sigma * math.sqrt(2.0)
    return 0.5 * (special.erf((edges_lo + 1.0 - centre) / s) - special.erf((edges_lo - centre) / s))


def draw_gaussian(image: np.ndarray, u_px: float, v_px: float, sigma_px: float, flux: float) -> None:
    """Add a pixel-integrated Gaussian of total ``flux`` (grey levels × px) at (u, v), in place.

    Pixel (col, row) covers ``[col, col+1) × [row, row+1)`` (rainify's pixel-centre
    convention, :mod:`compositor.scene.camera`).
    """
    r = int(math.ceil(4.0 * sigma_px)) + 1
    h, w = image.shape
    c0, c1 = max(int(math.floor(u_px)) - r, 0), min(int(math.floor(u_px)) + r + 1, w)
    r0, r1 = max(int(math.floor(v_px)) - r, 0), min(int(math.floor(v_px)) + r + 1, h)
    if c0 >= c1 or r0 >= r1:
        return
    gx = _pixel_gaussian_1d(np.arange(c0, c1, dtype=float), u_px, sigma_px)
    gy = _pixel_gaussian_1d(np.arange(r0, r1, dtype=float), v_px, sigma_px)
    image[r0:r1, c0:c1] += flux * np.outer(gy, gx)


def simulate_lightsheet(
    material,
    alpha_deg: float,
    n_events: int,
    rng: np.random.Generator,
    rig: LightSheetRig | None = None,
    rendering: RigRendering | None = None,
) -> LightSheetVideo:
    """Film ``n_events`` splashes with the virtual light-sheet rig.

    The events follow one another in one video; each impact is marked by the impact flash
    (module docstring) and the next impact comes ``gap_frames`` after the last crossing of
    the previous splash, so every crossing belongs to the latest flash before it. Impact
    times are uniform inside their frame (the camera is not synchronised with the drops).

    Parameters
    ----------
    material : SplashMaterial
    alpha_deg : float
        Inclination of the sample [deg].
    n_events : int
        Number of splashes, ≥ 1.
    rng : numpy.random.Generator
        The only randomness (droplets, impact phases, dot brightness, noise).
    rig : LightSheetRig, optional
        Default :class:`LightSheetRig` () (640×480, 60 fps, f = 400 px, z_l = 1 m, h = 2 cm).
    rendering : RigRendering, optional

    Returns
    -------
    LightSheetVideo
    """
    from .sampler import sample_splashes

    rig = rig or LightSheetRig()
    rendering = rendering or RigRendering()
    if int(n_events) < 1:
        raise SettingsError(f"--events must be at least 1, got {n_events}")
    if not 0.0 <= float(alpha_deg) <= 90.0:
        raise SettingsError(f"--alpha must be within 0-90 degrees, got {alpha_deg:g}")
    n_events = int(n_events)
    omega = rig.fps
    centre = rig.impact_centre_px or rig.default_impact_centre_px()
    sample = sample_splashes(material, float(alpha_deg), rng, n_events=n_events)
    t_fly, x_m, y_m, vz_cross = sheet_crossing(sample.velocity_local_m_s, rig.sheet_depth_m)
    u, v = sheet_to_pixel(rig, x_m, y_m, centre)
    lit = y_m > 0 if rig.sheet_side == "+y" else y_m < 0
    inside = (u >= 2.0) & (u <= rig.width - 2.0) & (v >= 2.0) & (v <= rig.height - 2.0)
    # Impact schedule: each event after the previous one's last crossing.
    impact_frame = np.zeros(n_events, np.int64)
    impact_time = np.zeros(n_events)
    next_free = rendering.lead_frames
    for e in range(n_events):
        impact_frame[e] = next_free
        impact_time[e] = (next_free + rng.random()) / omega
        sel = (sample.event == e) & lit & inside  # only what the camera can see matters
        last = impact_time[e] + (float(t_fly[sel].max()) if sel.any() else 0.0)
        next_free = int(math.floor(last * omega)) + 1 + rendering.gap_frames
    n_frames = next_free
    t_cross = impact_time[sample.event] + t_fly
    dwell = rendering.sheet_thickness_m / np.maximum(np.abs(vz_cross), 1e-3)
    brightness = rendering.dot_brightness_spread * (2.0 * rng.random(sample.n_droplets) - 1.0) + 1.0

    # Background and flashes.
    h, w = rig.height, rig.width
    ramp = rendering.background_gradient * (np.arange(w) + 0.5) / w
    background = (
        rendering.background_level
        + ramp[None, :]
        + rendering.background_pattern_sigma * (rng.standard_normal((h, w)))
    )
    # What each frame shows, as (u, v, sigma, flux) blobs; frames are then drawn one by one
    # so memory stays at one float frame plus the uint8 video.
    blobs: dict[int, list[tuple[float, float, float, float]]] = {}
    flash_flux = rendering.flash_peak * 2.0 * math.pi * rendering.flash_sigma_px**2
    for e in range(n_events):
        blobs.setdefault(int(impact_frame[e]), []).append(
            (centre[0], centre[1], rendering.flash_sigma_px, flash_flux)
        )
    dot_flux = rendering.dot_peak * 2.0 * math.pi * rendering.dot_sigma_px**2
    candidates = np.flatnonzero(lit & inside)
    visible = np.zeros(sample.n_droplets, bool)
    n_frames_shown = np.zeros(sample.n_droplets, np.int64)
    expo = rendering.exposure_fraction / omega
    for i in candidates.tolist():
        t0, t1 = t_cross[i] - 0.5 * dwell[i], t_cross[i] + 0.5 * dwell[i]
        for n in range(int(math.floor(t0 * omega)), int(math.floor(t1 * omega)) + 1):
            overlap = min(t1, n / omega + expo) - max(t0, n / omega)
            if overlap <= 0 or not 0 <= n < n_frames:
                continue
            flux = dot_flux * brightness[i] * overlap / dwell[i]
            blobs.setdefault(n, []).append((u[i], v[i], rendering.dot_sigma_px, flux))
            visible[i] = True
            n_frames_shown[i] += 1
    frames = np.empty((n_frames, h, w), np.uint8)
    background = background.astype(np.float32)
    for n in range(n_frames):
        image = rng.standard_normal((h, w), dtype=np.float32) * np.float32(rendering.noise_sigma)
        image += background
        for bu, bv, bs, bf in blobs.get(n, ()):
            draw_gaussian(image, bu, bv, bs, bf)
        np.clip(np.rint(image), 0, 255, out=image)
        frames[n] = image.astype(np.uint8)

    rho = np.hypot(u - centre[0], v - centre[1])
    truth = {
        "event": sample.event[visible],
        "phi_deg": sample.phi_deg[visible],
        "theta_deg": sample.theta_deg[visible],
        "speed_m_s": sample.speed_m_s[visible],
        "flight_time_s": t_fly[visible],
        "u_px": u[visible],
        "v_px": v[visible],
        "rho_px": rho[visible],
        "frame": np.floor(t_cross[visible] * omega).astype(np.int64),
        "n_frames": n_frames_shown[visible],
    }
    return LightSheetVideo(
        frames=frames,
        rig=replace(rig, impact_frame=None, impact_centre_px=None),
        impact_frame=impact_frame,
        impact_centre_px=(float(centre[0]), float(centre[1])),
        alpha_deg=float(alpha_deg),
        truth=truth,
        n_sampled=sample.n_droplets,
        n_unlit=int((~lit).sum()),
        n_outside=int((lit & ~inside).sum()),
        n_unexposed=int((lit & inside & ~visible).sum()),
        n_dropped=sample.n_dropped,
    )


# ====================================================================== rows from the model
def sample_rows(material, alphas_deg, n_events: int, rng: np.random.Generator) -> MeasurementRows:
    """Synthetic measurement rows straight from the model, measured half only.

    For each inclination, ``n_events`` splashes are sampled (:func:`sample_splashes`) and
    the droplets with φ ∈ [0°, 180°] (the lit ``y ≥ 0`` half, EGSR07 footnote ¶) are kept,
    exactly as an ideal rig (no pixel or frame quantisation, nothing outside the frame)
    would measure them. Event ids run over all inclinations; events whose half has no
    droplet are kept in ``event_alpha_deg``.

    Parameters
    ----------
    material : SplashMaterial
    alphas_deg : sequence of float
        Inclinations [deg], each in [0°, 90°].
    n_events : int
        Splashes per inclination, ≥ 1.
    rng : numpy.random.Generator

    Returns
    -------
    MeasurementRows
    """
    from .sampler import sample_splashes

    alphas = [float(a) for a in alphas_deg]
    if not alphas:
        raise SettingsError("give at least one inclination")
    for a in alphas:
        if not 0.0 <= a <= 90.0:
            raise SettingsError(f"inclinations must be within 0-90 degrees, got {a:g}")
    if int(n_events) < 1:
        raise SettingsError(f"--events must be at least 1, got {n_events}")
    parts = {k: [] for k in ("event", "alpha", "phi", "theta", "speed")}
    event_alpha: dict[int, float] = {}
    offset = 0
    for a in alphas:
        s = sample_splashes(material, a, rng, n_events=int(n_events))
        keep = (s.phi_deg >= 0.0) & (s.phi_deg <= 180.0)
        parts["event"].append(s.event[keep] + offset)
        parts["alpha"].append(np.full(int(keep.sum()), a))
        parts["phi"].append(s.phi_deg[keep])
        parts["theta"].append(s.theta_deg[keep])
        parts["speed"].append(s.speed_m_s[keep])
        for e in range(int(n_events)):
            event_alpha[offset + e] = a
        offset += int(n_events)
    return MeasurementRows(
        np.concatenate(parts["event"]).astype(np.int64),
        np.concatenate(parts["alpha"]),
        np.concatenate(parts["phi"]),
        np.concatenate(parts["theta"]),
        np.concatenate(parts["speed"]),
        event_alpha,
    )


# ====================================================================== writing frames
def write_frames(frames: np.ndarray, path: str | os.PathLike, fps: float) -> list[Path]:
    """Write grey frames as a lossless video or an image sequence, atomically.

    A path with a frame token (``lightsheet.####.png``, ``%04d``, ``@``; read by
    :func:`compositor.io.parse_pattern`) gives an image sequence (PNG/TIFF, lossless, first
    frame 0); anything else a video through PyAV: H.264 with
    ``qp = 0`` in full-range 4:4:4 (bit-exact luma) for ``.mp4``/``.mov``/``.mkv``.
    Everything is written to temporary files first and renamed into place, so a failure
    leaves nothing behind.

    Parameters
    ----------
    frames : (F, H, W) uint8 ndarray
    path : str or os.PathLike
    fps : float

    Returns
    -------
    list of Path
        The files written.
    """
    import av

    from ..io import is_pattern, parse_pattern

    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(path, f"output folder {folder} does not exist")
    frames = np.ascontiguousarray(frames, np.uint8)
    if is_pattern(path):
        import cv2

        pattern = parse_pattern(path)
        written = []
        for n, frame in enumerate(frames):
            target = Path(pattern.format(n))
            try:
                ok, encoded = cv2.imencode(target.suffix, frame)
            except cv2.error:
                ok = False
            if not ok:
                raise InputError(path, f"cannot write image {target.name} (unknown format?)")
            written.append(atomic_write_bytes(target, encoded.tobytes()))
        return written
    if path.suffix.lower() not in (".mp4", ".mov", ".mkv"):
        raise InputError(
            path,
            "video output must end in .mp4, .mov or .mkv (or use a "
            "frame pattern such as lightsheet.####.png)",
        )
    from fractions import Fraction

    with atomic_target(path) as tmp, av.open(tmp, "w") as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
        stream.width = frames.shape[2]
        stream.height = frames.shape[1]
        stream.pix_fmt = "yuvj444p"
        stream.options = {"qp": "0", "preset": "ultrafast"}
        for frame in frames:
            vf = av.VideoFrame.from_ndarray(frame, format="gray").reformat(format="yuvj444p")
            for packet in stream.encode(vf):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return [path]
