"""What the simulation stages hand to the renderer: plain arrays, no GL.

Both batches are in the camera frame (OpenCV: x right, y down, z forward), metres.
Radiance values are scene-linear, in the units of the environment map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StreakBatch:
    """Rain drops to draw as GN06 streaks over one exposure.

    A drop moves in a straight line from ``start_cam_m`` (shutter open) to ``end_cam_m``
    (shutter close). A pixel covered by the drop for a time tau of the exposure T gets
    ``C = C_bg (1 - w tau/T) + w E tau/T`` (Garg & Nayar 2004/2006), with ``E`` the drop's
    radiance from the appearance texture and ``w`` the level-of-detail weight.

    Attributes
    ----------
    start_cam_m, end_cam_m : (N, 3) float32
        Drop centre at shutter open and close.
    radius_m : (N,) float32
        Equivalent-sphere radius of the drop.
    layer : (N,) int32
        Layer of the streak-appearance texture array (view angle x oscillation phase).
    weight : (N,) float32
        Level-of-detail weight (1 = one physical drop; a thinned far drop carries 1/p).
    """

    start_cam_m: np.ndarray
    end_cam_m: np.ndarray
    radius_m: np.ndarray
    layer: np.ndarray
    weight: np.ndarray

    def __len__(self) -> int:
        return int(self.radius_m.shape[0])

    @classmethod
    def empty(cls) -> StreakBatch:
        z3 = np.zeros((0, 3), np.float32)
        z1 = np.zeros(0, np.float32)
        return cls(z3, z3.copy(), z1, np.zeros(0, np.int32), z1.copy())


@dataclass(frozen=True)
class DropletBatch:
    """Splash droplets (or crowns' sample points) to draw as sprites over one exposure.

    Each droplet's path inside the exposure is sampled at ``S`` sub-frame times; the
    renderer either averages the ``S`` sprite images (EGSR07 §6.2) or draws the analytic
    path segments between them.

    Attributes
    ----------
    positions_cam_m : (S, N, 3) float32
        Droplet centre at each of the S sub-frame times; NaN where the droplet does not
        exist at that time (not yet born, or landed).
    radius_m : (N,) float32
        Droplet radius.
    weight : (N,) float32
        Level-of-detail weight (1 = one physical droplet).
    splash_id : (N,) int64 or None
        The splash each droplet belongs to (its birth frame and index there), the same in every
        exposure it is drawn in.
    droplet_number : (N,) int64 or None
        The droplet's number in its splash.
    """

    positions_cam_m: np.ndarray
    radius_m: np.ndarray
    weight: np.ndarray
    splash_id: np.ndarray | None = None
    droplet_number: np.ndarray | None = None

    def scatter_keys(self) -> np.ndarray | None:
        """(N,) int64 key of each droplet, the same in every exposure it is drawn in: its splash
        and its number there, mixed (wrapping uint64 arithmetic). The renderer hashes it to
        scatter a thinned droplet (:mod:`compositor.gl._paths`), so a droplet flying over
        several frames keeps its place in the scatter (keyed by its index in the batch, it
        jumped every frame: a flicker). None without splash ids (then the batch index); without
        droplet numbers the batch index stands for them."""
        if self.splash_id is None:
            return None
        number = np.arange(len(self)) if self.droplet_number is None else self.droplet_number
        with np.errstate(over="ignore"):
            splash = np.asarray(self.splash_id, np.int64).view(np.uint64)
            key = splash * np.uint64(1_000_003) + np.asarray(number, np.int64).view(np.uint64)
        return key.view(np.int64)

    def __len__(self) -> int:
        return int(self.radius_m.shape[0])
