"""Measuring splashes from a light-sheet video (EGSR07 §4.1–4.2, docs/design.md §6).

Pipeline, with scikit-image for the labelling and region properties and OpenCV for the
filtering (why each: docs/design.md §11):

1. background subtraction: the per-pixel median of (up to) 64 frames spread over the video
   (the dots are sparse, so the median is the empty sheet); the noise level is the robust
   (MAD) spread of the difference images;
2. sequential (connected-component) labelling of the pixels above
   ``max(threshold_sigma · noise, min_threshold)``, 8-connected;
3. sub-pixel centroids: background-subtracted-intensity-weighted means over each
   component (pixel centres at +0.5, :mod:`compositor.scene.camera`);
4. the impacts: from the rig file (``impact_frame``, ``impact_centre_px``) or detected as
   impact flashes — components of at least ``flash_min_area_px`` (see
   :mod:`compositor.splash.rig`); each dot belongs to the latest impact at or before it;
5. overlaps. *Merged* dots: a component with several intensity maxima is split between
   them (pixels to the nearest maximum); a single-peaked component at least
   ``merge_flux_ratio`` times brighter than the median dot is counted as
   ``round(flux / median)`` droplets at its centroid. *Split* dots: a droplet whose sheet
   crossing straddles a frame boundary shows in two consecutive frames at the same place;
   such pairs (closer than ``split_radius_px``) are one droplet at their flux-weighted
   centroid, timed at the boundary between the two frames (``n_f = n + ½``);
6. per droplet ``(ρ, φ, n_f)`` → ``D = z_l ρ / f``, ``t = (n_f - n_i)/ω``, ``v_x = D/t``,
   ``v_y = (½ g t² - h)/t`` → speed and elevation (:func:`~compositor.splash.rig.droplet_kinematics`).
   A dot in the impact frame itself (``n_f = n_i``) gets ``t = ½ / ω``, the middle of the
   only possible interval.

φ is measured from the image's +u axis (the sample's x_hat, down-slope) toward image-up
(y_hat); on a ``-y`` sheet it is folded onto [0°, 180°] by the splash's mirror symmetry.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, SettingsError
from .fit import MeasurementRows
from .rig import (
    DetectionSettings,
    LightSheetRig,
    droplet_kinematics,
)

#: Frames used for the median background.
BACKGROUND_FRAMES = 64


# ====================================================================== reading
def read_frames(path: str | os.PathLike) -> np.ndarray:
    """All frames of a video or image sequence as 8-bit grey.

    Parameters
    ----------
    path : str or os.PathLike
        A video file PyAV/FFmpeg reads, or a sequence pattern (``shot.####.png``,
        ``f.%04d.png``); colour is converted to luma. 16-bit images are scaled to 8 bits.

    Returns
    -------
    (F, H, W) uint8 ndarray

    Raises
    ------
    InputError
        Missing, unreadable, empty, or frames of different sizes.
    """
    import cv2

    from ..io import is_pattern, parse_pattern

    path = Path(path)
    if is_pattern(path):
        files = [Path(f) for f in parse_pattern(path).scan().values()]
        if not files:
            raise InputError(path, "no frames match this pattern")
        frames = []
        for f in files:
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise InputError(f, "cannot read this image")
            if img.ndim == 3:
                img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY)
            if img.dtype == np.uint16:
                img = (img.astype(np.float32) / 257.0).round().astype(np.uint8)
            elif img.dtype != np.uint8:
                raise InputError(f, f"unsupported pixel type {img.dtype}")
            if frames and img.shape != frames[0].shape:
                raise InputError(f, f"frame size {img.shape} differs from the first {frames[0].shape}")
            frames.append(img)
        return np.stack(frames)
    import av

    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise InputError(path, "has no video stream")
            frames = [f.to_ndarray(format="gray") for f in container.decode(video=0)]
    except av.error.FFmpegError as exc:
        raise InputError(path, f"cannot decode as video: {exc}") from None
    if not frames:
        raise InputError(path, "has no frames")
    return np.stack(frames)


# ====================================================================== dots
@dataclass(frozen=True)
class Dots:
    """Bright components found in the frames, after splitting merged ones.

    Attributes
    ----------
    frame : (K,) int ndarray
    u_px, v_px : (K,) float ndarray
        Sub-pixel centroid (continuous pixel coordinates).
    flux : (K,) float ndarray
        Summed background-subtracted intensity [grey levels × px].
    area_px : (K,) int ndarray
    n_peaks : (K,) int ndarray
        Intensity maxima of the component the dot came from (> 1: a resolved merge).
    noise_sigma : float
        Estimated temporal noise of the frames [grey levels].
    threshold : float
        Foreground threshold used [grey levels].
    """

    frame: np.ndarray
    u_px: np.ndarray
    v_px: np.ndarray
    flux: np.ndarray
    area_px: np.ndarray
    n_peaks: np.ndarray
    noise_sigma: float
    threshold: float


def background_median(frames: np.ndarray) -> np.ndarray:
    """Per-pixel median of up to :data:`BACKGROUND_FRAMES` frames spread over the video."""
    idx = np.unique(np.linspace(0, frames.shape[0] - 1, min(BACKGROUND_FRAMES, frames.shape[0])).astype(int))
    return np.median(frames[idx].astype(np.float32), axis=0)


def detect_dots(frames: np.ndarray, settings: DetectionSettings | None = None) -> Dots:
    """Background subtraction, connected components, sub-pixel centroids, merge splitting.

    Parameters
    ----------
    frames : (F, H, W) uint8 ndarray
    settings : DetectionSettings, optional

    Returns
    -------
    Dots
    """
    import cv2
    from skimage.measure import label, regionprops

    settings = settings or DetectionSettings()
    bg = background_median(frames)
    sample_idx = np.unique(np.linspace(0, frames.shape[0] - 1, min(16, frames.shape[0])).astype(int))
    diff_sample = frames[sample_idx].astype(np.float32) - bg[None]
    mad = float(np.median(np.abs(diff_sample - np.median(diff_sample))))
    noise = max(1.4826 * mad, 0.5)
    threshold = max(settings.threshold_sigma * noise, settings.min_threshold)
    out = {k: [] for k in ("frame", "u", "v", "flux", "area", "peaks")}
    kernel = np.ones((3, 3), np.uint8)
    for n in range(frames.shape[0]):
        diff = frames[n].astype(np.float32) - bg
        mask = (diff > threshold).astype(np.uint8)
        if not mask.any():
            continue
        smooth = cv2.GaussianBlur(diff, (0, 0), 1.0)
        local_max = (smooth >= cv2.dilate(smooth, kernel)) & (mask > 0)
        # 8-connected components (connectivity=2: edges and corners) in raster order
        for region in regionprops(label(mask, connectivity=2)):
            area = int(region.area)
            if area < settings.min_dot_area_px:
                continue
            y0, x0, y1, x1 = region.bbox
            sub_lab = region.image  # (h, w) bool: the component inside its bounding box
            weights = np.where(sub_lab, np.maximum(diff[y0:y1, x0:x1], 0.0), 0.0)
            rows, cols = np.nonzero(sub_lab)
            peaks = np.argwhere(local_max[y0:y1, x0:x1] & sub_lab)
            peaks = _distinct_peaks(peaks, smooth[y0:y1, x0:x1], min_separation_px=2.0)
            if area >= settings.flash_min_area_px or len(peaks) <= 1:
                groups = [(rows, cols)]
            else:
                d2 = (rows[:, None] - peaks[None, :, 0]) ** 2 + (cols[:, None] - peaks[None, :, 1]) ** 2
                nearest = np.argmin(d2, axis=1)
                groups = [(rows[nearest == k], cols[nearest == k]) for k in range(len(peaks))]
            for gr, gc in groups:
                wts = weights[gr, gc]
                total = float(wts.sum())
                if total <= 0:
                    continue
                out["frame"].append(n)
                out["u"].append(x0 + float(np.sum(wts * (gc + 0.5))) / total)
                out["v"].append(y0 + float(np.sum(wts * (gr + 0.5))) / total)
                out["flux"].append(total)
                out["area"].append(int(gr.size))
                out["peaks"].append(len(peaks) if len(groups) > 1 else 1)
    return Dots(
        frame=np.asarray(out["frame"], np.int64),
        u_px=np.asarray(out["u"], float),
        v_px=np.asarray(out["v"], float),
        flux=np.asarray(out["flux"], float),
        area_px=np.asarray(out["area"], np.int64),
        n_peaks=np.asarray(out["peaks"], np.int64),
        noise_sigma=noise,
        threshold=threshold,
    )


def _distinct_peaks(peaks: np.ndarray, smooth: np.ndarray, min_separation_px: float) -> np.ndarray:
    """Keep the brightest of maxima closer than ``min_separation_px`` (plateaus, noise)."""
    if len(peaks) <= 1:
        return peaks
    order = np.argsort(-smooth[peaks[:, 0], peaks[:, 1]])
    kept: list[np.ndarray] = []
    for p in peaks[order]:
        if all(np.hypot(*(p - q)) >= min_separation_px for q in kept):
            kept.append(p)
    return np.asarray(kept)


# ====================================================================== measurement
@dataclass(frozen=True)
class Measurement:
    """Droplets measured from one light-sheet video.

    Attributes
    ----------
    rows : MeasurementRows
        One row per droplet (φ on [0°, 180°]); every detected impact is an event.
    extra : dict[str, (M,) ndarray]
        Per-row ``rho_px``, ``frame`` (n_f: the dot's frame, n + ½ for a split),
        ``impact_frame``, ``u_px``, ``v_px`` and ``flags``
        (``""``, ``"split"``, ``"merged"`` or ``"merged_unresolved"``).
    impact_frame : (E,) int ndarray
    impact_centre_px : (E, 2) ndarray
    n_split, n_merged, n_merged_unresolved : int
        Droplets seen in two frames; droplets from resolved merged dots; droplets inferred
        from unresolved bright dots.
    n_before_impact : int
        Dots before the first impact (ignored).
    noise_sigma, threshold : float
    """

    rows: MeasurementRows
    extra: dict[str, np.ndarray]
    impact_frame: np.ndarray
    impact_centre_px: np.ndarray
    n_split: int
    n_merged: int
    n_merged_unresolved: int
    n_before_impact: int
    noise_sigma: float
    threshold: float
    notes: list[str] = field(default_factory=list)

    def summary_lines(self) -> list[str]:
        return [
            f"{self.impact_frame.size} impact(s) at frame(s) {self.impact_frame.tolist()}, "
            f"{self.rows.n_droplets} droplets",
            f"overlaps: {self.n_split} split (one droplet in two frames), {self.n_merged} from "
            f"resolved merged dots, {self.n_merged_unresolved} from unresolved bright dots",
            f"noise sigma {self.noise_sigma:.2f}, threshold {self.threshold:.1f} grey levels; "
            f"{self.n_before_impact} dot(s) before the first impact ignored",
            *self.notes,
        ]


def measure_frames(
    frames: np.ndarray, rig: LightSheetRig, alpha_deg: float, source: str | os.PathLike = "<frames>"
) -> Measurement:
    """Measure the splash droplets of a light-sheet video (module docstring, steps 1–6).

    Parameters
    ----------
    frames : (F, H, W) uint8 ndarray
    rig : LightSheetRig
    alpha_deg : float
        The sample's inclination [deg], in [0°, 90°]; copied to every row.
    source : str or os.PathLike
        Named in errors.

    Returns
    -------
    Measurement

    Raises
    ------
    InputError
        Frame size differs from the rig's, or no impact can be found.
    SettingsError
        Inclination outside 0–90°.
    """
    if not 0.0 <= float(alpha_deg) <= 90.0:
        raise SettingsError(f"--alpha must be within 0-90 degrees, got {alpha_deg:g}")
    if frames.ndim != 3 or frames.shape[1:] != (rig.height, rig.width):
        raise InputError(
            source,
            f"frames are {frames.shape[2]}x{frames.shape[1]} but the rig says {rig.width}x{rig.height}",
        )
    det = rig.detection
    dots = detect_dots(frames, det)
    is_flash = dots.area_px >= det.flash_min_area_px
    if rig.impact_frame is not None:
        impact_frame = np.asarray(rig.impact_frame, np.int64)
        if impact_frame.max() >= frames.shape[0]:
            raise InputError(
                source,
                f"rig impact_frame {impact_frame.max()} is beyond the video's {frames.shape[0]} frames",
            )
    else:
        impact_frame = np.unique(dots.frame[is_flash])
        if impact_frame.size == 0:
            raise InputError(
                source,
                f"no detectable impact: no impact flash (a bright blob of at least "
                f"{det.flash_min_area_px} px) in {frames.shape[0]} frames; give impact_frame "
                f"and impact_centre_px in the rig file",
            )
    centres = np.zeros((impact_frame.size, 2))
    for k, n in enumerate(impact_frame.tolist()):
        if rig.impact_centre_px is not None:
            centres[k] = rig.impact_centre_px
            continue
        cand = np.flatnonzero(is_flash & (dots.frame == n))
        if cand.size == 0:
            raise InputError(
                source,
                f"no detectable impact centre: no impact flash in frame {n}; give "
                f"impact_centre_px in the rig file",
            )
        j = cand[np.argmax(dots.flux[cand])]
        centres[k] = (dots.u_px[j], dots.v_px[j])

    keep = ~is_flash & (dots.frame >= impact_frame[0])
    n_before = int(np.sum(~is_flash & (dots.frame < impact_frame[0])))
    idx = np.flatnonzero(keep)
    frame, u, v, flux, n_peaks = (x[idx] for x in (dots.frame, dots.u_px, dots.v_px, dots.flux, dots.n_peaks))

    # Split dots: the same droplet in consecutive frames at the same place.
    alive = np.ones(idx.size, bool)
    split = np.zeros(idx.size, bool)
    order = np.argsort(frame, kind="stable")
    by_frame: dict[int, list[int]] = {}
    for i in order.tolist():
        by_frame.setdefault(int(frame[i]), []).append(i)
    for n, members in sorted(by_frame.items()):
        nxt = by_frame.get(n + 1)
        if not nxt:
            continue
        for i in members:
            if not alive[i]:
                continue
            cand = [j for j in nxt if alive[j] and not split[j]]
            if not cand:
                continue
            d = np.hypot(u[cand] - u[i], v[cand] - v[i])
            k = int(np.argmin(d))
            if d[k] < det.split_radius_px:
                j = cand[k]
                if n + 1 in impact_frame.tolist():
                    continue  # never merge across an impact
                total = flux[i] + flux[j]
                u[i] = (u[i] * flux[i] + u[j] * flux[j]) / total
                v[i] = (v[i] * flux[i] + v[j] * flux[j]) / total
                flux[i] = total
                alive[j] = False
                split[i] = True
    frame, u, v, flux, n_peaks, split = (x[alive] for x in (frame, u, v, flux, n_peaks, split))
    # A split droplet crossed the sheet at the boundary between its two frames: time it
    # by frame n + 1/2 (its error is then within ±1/2 frame plus the impact's phase).
    frame_time = frame + np.where(split, 0.5, 0.0)

    # Unresolved merges: single-peaked dots much brighter than the median dot.
    single = (n_peaks == 1) & ~split
    if single.any():
        median_flux = float(np.median(flux[single]))
    else:
        median_flux = float(np.median(flux)) if flux.size else 1.0
    multiplicity = np.ones(flux.size, np.int64)
    bright = (n_peaks == 1) & (flux >= det.merge_flux_ratio * median_flux)
    multiplicity[bright] = np.maximum(1, np.rint(flux[bright] / median_flux)).astype(np.int64)
    flags = np.where(split, "split", np.where(n_peaks > 1, "merged", ""))
    flags = np.where(multiplicity > 1, "merged_unresolved", flags)

    # Event of each droplet: the latest impact at or before its frame.
    event = np.searchsorted(impact_frame, frame, side="right") - 1
    rep = np.repeat(np.arange(frame.size), multiplicity)
    event, frame, frame_time, u, v, flags = (x[rep] for x in (event, frame, frame_time, u, v, flags))
    cu, cv = centres[event, 0], centres[event, 1]
    du, dv = u - cu, -(v - cv)
    rho = np.hypot(du, dv)
    phi = np.degrees(np.arctan2(dv, du))
    lit = phi >= 0 if rig.sheet_side == "+y" else phi <= 0
    notes = []
    n_wrong_side = int((~lit).sum())
    if n_wrong_side:
        notes.append(f"{n_wrong_side} dot(s) on the unlit side of the impact centre kept (folded)")
    phi = np.abs(phi)
    dn = frame_time - impact_frame[event]
    t = np.where(dn > 0, dn, 0.5) / rig.fps
    speed, theta = droplet_kinematics(rho, t, rig)
    n_events = impact_frame.size
    rows = MeasurementRows(
        event=event.astype(np.int64),
        alpha_deg=np.full(event.size, float(alpha_deg)),
        phi_deg=phi,
        theta_deg=theta,
        speed_m_s=speed,
        event_alpha_deg={e: float(alpha_deg) for e in range(n_events)},
    )
    extra = {
        "rho_px": rho,
        "frame": frame_time,
        "impact_frame": impact_frame[event].astype(np.int64),
        "u_px": u,
        "v_px": v,
        "flags": flags,
    }
    return Measurement(
        rows=rows,
        extra=extra,
        impact_frame=impact_frame,
        impact_centre_px=centres,
        n_split=int(np.sum(flags == "split")),
        n_merged=int(np.sum(flags == "merged")),
        n_merged_unresolved=int(np.sum(flags == "merged_unresolved")),
        n_before_impact=n_before,
        noise_sigma=dots.noise_sigma,
        threshold=dots.threshold,
        notes=notes,
    )


def measure_video(path: str | os.PathLike, rig: LightSheetRig, alpha_deg: float) -> Measurement:
    """Read a video or image sequence and :func:`measure_frames` it."""
    return measure_frames(read_frames(path), rig, alpha_deg, source=path)
