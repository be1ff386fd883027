"""Environment maps: reading lat-long HDRs, and estimating one from the frame itself.

Both use the direction convention of :mod:`compositor.optics.envmap` (row 0 = world up,
centre column = camera forward, azimuth growing to the camera's right).
"""

from __future__ import annotations

import math
import os

import cv2
import numpy as np

from ..errors import InputError, SettingsError
from ..optics.envmap import EnvironmentMap
from ..scene.camera import normalise_up
from ._images import image_info, read_image_raw
from ._sequence import rgb_of

#: Gaussian blur of the estimated environment [deg, standard deviation]. A falling
#: drop refracts light from a ~165° cone onto its few pixels (Garg & Nayar 2004,
#: astra-vision rain-rendering), so the drop's appearance depends on the smooth
#: structure of the scene, not its detail; a few degrees also hides the seams.
ESTIMATE_BLUR_DEG: float = 4.0

#: Half-width of the elevation band [deg] over which the unseen-direction fill
#: blends from the ground colour (below the horizon) to the sky colour (above).
ESTIMATE_HORIZON_BLEND_DEG: float = 15.0

#: Fraction of the frame's pixels, by elevation, averaged for the sky (highest) and
#: the ground (lowest) fill colours.
ESTIMATE_FILL_FRACTION: float = 0.25


def read_envmap(path: str | os.PathLike, up_cam) -> EnvironmentMap:
    """Read a lat-long HDR environment map.

    Parameters
    ----------
    path : str or PathLike
        OpenEXR, Radiance .hdr, or float TIFF; 2:1 (width = 2 x height), RGB (a grey
        map is repeated to RGB). Negative values (from filtering) are clipped to 0.
    up_cam : (3,) array_like
        World up in camera coordinates.

    Returns
    -------
    EnvironmentMap

    Raises
    ------
    InputError
        Unreadable, not HDR (integer pixels), not 2:1, or containing NaN/inf.
    """
    path = os.fspath(path)
    up = normalise_up(up_cam)
    info = image_info(path, what="environment map")
    if not info.is_float:
        raise InputError(
            path,
            f"is a {info.pixel_type} image; an environment map must be HDR (OpenEXR or Radiance .hdr)",
        )
    if info.width != 2 * info.height:
        raise InputError(
            path,
            f"is {info.width}x{info.height}; a lat-long environment map is 2:1 (width = 2 x height)",
        )
    raw = read_image_raw(path, what="environment map")
    rgb = rgb_of(raw, info.channels).astype(np.float32)
    bad = ~np.isfinite(rgb)
    if bad.any():
        raise InputError(path, f"has {int(bad.any(axis=2).sum())} NaN/inf pixels; fix or clamp them")
    rgb = _to_working_space(path, rgb)
    np.maximum(rgb, 0.0, out=rgb)
    return EnvironmentMap(np.ascontiguousarray(rgb), up)


def _to_working_space(path: str, rgb: np.ndarray) -> np.ndarray:
    """Convert a map tagged with another colour space (``oiio:ColorSpace``, e.g. ACEScg) of the
    active OCIO config to the working space (issue 18). Assumption: an untagged map, or one
    tagged with a name the config does not know, is already in the working space."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        return rgb
    try:
        tag = inp.spec().get_string_attribute("oiio:ColorSpace")
    finally:
        inp.close()
    if not tag:
        return rgb
    from ._colour import ColourProcessor, active_config, working_space

    cs = active_config().getColorSpace(tag)
    if cs is None or cs.getName() == working_space():
        return rgb
    return ColourProcessor(cs.getName(), working_space())(rgb)


def _smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _blur_latlong(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur wrapping in azimuth and clamping at the poles."""
    if sigma_px <= 0:
        return img
    # imported here: only an estimated environment needs it, and at the top it put ~0.2-0.4 s of
    # scipy.ndimage on every command's start-up (compositor.io is imported to check a job)
    from scipy import ndimage

    return ndimage.gaussian_filter(img, sigma=(sigma_px, sigma_px, 0), mode=("nearest", "wrap", "nearest"))


def estimate_envmap(
    frame_linear: np.ndarray,
    intrinsics,
    up_cam,
    height_px: int = 64,
    *,
    blur_deg: float = ESTIMATE_BLUR_DEG,
) -> EnvironmentMap:
    """Estimate a lat-long environment map from one frame, for when no ``--env`` is given.

    Method (in the spirit of astra-vision rain-rendering, which lights drops with the
    solid-angle-weighted scene seen from the camera):

    1. The frame is area-averaged down so one pixel spans about one texel
       (π / ``height_px`` rad), which avoids aliasing when it is resampled.
    2. Every texel whose direction the camera sees (in front of it and inside the
       frame) takes the frame's radiance along that direction (bilinear): the scene
       is projected onto the sphere exactly where the pinhole sees it.
    3. Unseen directions get a fill: the mean colour of the frame's highest pixels
       (by elevation, the top ``ESTIMATE_FILL_FRACTION`` — for a level camera the
       upper rows) above the horizon, the mean of its lowest pixels below, blended
       by a smoothstep over ±``ESTIMATE_HORIZON_BLEND_DEG`` of elevation. This is
       what the drop sees behind and around the camera: more of the same sky and
       ground.
    4. Seen and filled parts are joined by normalised convolution (a soft edge of
       about ``blur_deg``), and the whole map is blurred by ``blur_deg`` (wrapping
       in azimuth).

    Parameters
    ----------
    frame_linear : (H, W, 3) float32
        The frame in scene-linear light.
    intrinsics : compositor.scene.camera.Intrinsics
        Camera (scaled to the frame's size if it has another).
    up_cam : (3,) array_like
        World up in camera coordinates.
    height_px : int
        Height of the map (width is twice this).
    blur_deg : float
        Standard deviation of the final blur [deg].

    Returns
    -------
    EnvironmentMap
        Radiance in the frame's linear units.
    """
    frame = np.asarray(frame_linear, dtype=np.float32)
    if frame.ndim != 3 or frame.shape[2] < 3:
        raise ValueError(f"frame must be (H, W, 3), got {frame.shape}")
    frame = np.nan_to_num(frame[:, :, :3], nan=0.0, posinf=0.0, neginf=0.0)
    if int(height_px) < 4:
        raise SettingsError(f"the environment map height must be >= 4 px, got {height_px}")
    he = int(height_px)
    we = 2 * he
    up = normalise_up(up_cam)
    h, w = frame.shape[:2]
    if (intrinsics.width, intrinsics.height) != (w, h):
        intrinsics = intrinsics.scaled(w, h)

    # 1. pixel footprint ~ texel footprint
    texel_rad = math.pi / he
    factor = max(1.0, texel_rad * intrinsics.fx)
    sw, sh = max(1, round(w / factor)), max(1, round(h / factor))
    small = frame
    if (sw, sh) != (w, h):
        small = cv2.resize(frame, (sw, sh), interpolation=cv2.INTER_AREA)
    small = small.reshape(sh, sw, 3)
    k = intrinsics.scaled(sw, sh)

    # 2. project texel directions into the frame
    env = EnvironmentMap(np.zeros((he, we, 3), np.float32), up)
    cols, rows = np.meshgrid(np.arange(we) + 0.5, np.arange(he) + 0.5)
    d = env.uv_to_directions(cols, rows)
    z = d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x_px = np.where(z > 1e-6, k.fx * d[..., 0] / z + k.cx, -1.0)
        y_px = np.where(z > 1e-6, k.fy * d[..., 1] / z + k.cy, -1.0)
    seen = (z > 1e-6) & (x_px >= 0) & (x_px <= sw) & (y_px >= 0) & (y_px <= sh)
    map_x = np.where(seen, x_px - 0.5, 0).astype(np.float32)
    map_y = np.where(seen, y_px - 0.5, 0).astype(np.float32)
    sampled = cv2.remap(small, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    sampled = sampled.reshape(he, we, 3)

    # 3. fill colours from the highest / lowest pixels of the frame
    rays = k.rays()
    rays /= np.linalg.norm(rays, axis=2, keepdims=True)
    elevation_px = (rays @ up).ravel()
    order = np.argsort(elevation_px)
    n_fill = max(1, int(round(ESTIMATE_FILL_FRACTION * order.size)))
    flat = small.reshape(-1, 3)
    ground = flat[order[:n_fill]].mean(axis=0)
    sky = flat[order[-n_fill:]].mean(axis=0)
    elevation_deg = np.degrees(np.arcsin(np.clip(d @ up, -1.0, 1.0)))
    s = _smoothstep(-ESTIMATE_HORIZON_BLEND_DEG, ESTIMATE_HORIZON_BLEND_DEG, elevation_deg)
    fill = ground[None, None, :] + (sky - ground)[None, None, :] * s[..., None]

    # 4. soft join and blur
    sigma_px = blur_deg / math.degrees(texel_rad)
    weight = seen.astype(np.float32)[..., None]
    if sigma_px > 0:
        num = _blur_latlong(sampled * weight, sigma_px)
        den = _blur_latlong(weight, sigma_px)
        with np.errstate(divide="ignore", invalid="ignore"):
            seen_colour = np.where(den > 1e-6, num / den, 0.0)
        weight = np.clip(den, 0.0, 1.0)
    else:
        seen_colour = sampled
    latlong = weight * seen_colour + (1.0 - weight) * fill
    latlong = _blur_latlong(latlong, sigma_px)
    return EnvironmentMap(np.ascontiguousarray(latlong, dtype=np.float32), up)
