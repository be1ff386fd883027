"""The streak pass: GN06 rain streaks as instanced capsules of exact time coverage.

:class:`StreakPass` (a mixin of :class:`~compositor.gl.renderer.Renderer`) holds the capsule
program (``shaders/capsule.*``), its instance buffer and the streak-appearance texture
array, and draws :class:`~compositor.gl.batches.StreakBatch` es; the droplet pass's
"analytic" mode draws its path segments through the same program
(:meth:`StreakPass._draw_segments`). The numpy reference is
:func:`compositor.gl.reference.streaks_numpy`.

Coverage of a moving drop (streaks, analytic droplets)
------------------------------------------------------
A drop of radius r [m] moves in a straight line from ``P(0)`` (shutter open) to ``P(1)``
(shutter close), t the fraction of the exposure T. Its image is the fronto-parallel disc of
radius r in its own z-plane (projected radius ``r_px = f r / z``). The pixel centre
``q`` sees the ray ``d_q = ((q_x - c_x)/f_x, (q_y - c_y)/f_y, 1)``; the disc covers it while

    |P_xy(t) - z(t) d_q| <= r,

and since the left side is linear in t this is a quadratic inequality whose solution is an
interval of t. **tau/T** is the length of that interval inside [0, 1]: the exact fraction
of the exposure during which the drop covers the pixel centre. For a drop at constant
depth this is the brief's "length of the projected segment inside the disc of radius
r_px around the pixel centre, divided by the segment length"; when z changes during the
exposure it is still the fraction of *time* (the image of the drop does not move at a
uniform speed under perspective, and its radius changes), which is what GN06 photometry
needs. A drop whose segment is shorter than about 1e-4 r is static: tau/T = 1 inside its
disc, 0 outside.

Each covered pixel gets ``rgb += w' tau/T E(u, v)``, ``a += w' tau/T`` with

* ``E`` the streak texture of the drop's layer, bilinear with clamp-to-edge
  (``textures[layer]`` has rows along the streak, columns across it);
* ``t*`` the time of closest approach of the disc centre to the pixel ray (the vertex of
  the quadratic, clamped to the covered part of the exposure; 0.5 for a static drop);
* ``v = t*`` (v = 0 at shutter open, row 0 of the texture; v = 1 at shutter close, the
  last row): the texture's rows are the drop's appearance over the exposure (oscillation);
* ``u`` in [-1, 1] across the streak: the signed distance of the pixel centre from the
  disc centre at ``t*``, along ``n = (s_y, -s_x)`` (``s`` the unit image direction of the
  projected segment, ``(1, 0)`` for a static drop), divided by the projected radius at
  ``t*``; u = -1 is texture column 0. For a streak falling down the image, u = +1 is on
  the image's right;
* ``w' = w / k^2`` where ``k = max(1, r_min / r_px,min)``: a disc whose smallest
  projected radius over the exposure (``min(f_x, f_y) r / max(z(0), z(1))``) is below
  ``r_min`` = :data:`MIN_SPLAT_RADIUS_PX` is drawn with radius ``k r``, so pixel-centre
  sampling does not lose it, and weighted by ``1/k^2``, which keeps its on-screen energy
  ``sum_pixels a = w pi r_px^2`` (exact for the continuous image, and on average over
  sub-pixel positions for the sampled one).

Occlusion: the drop's planar depth at ``t*`` is compared with the scene depth of the pixel;
the contribution is dropped where the drop is behind the surface. Non-finite or
non-positive scene depth is "no surface" and never occludes. Segments are clipped in time
at the near plane ``z = NEAR_PLANE_M``; a drop entirely in front of it is not drawn.

Cost (``python -m compositor.gl.bench``; Mesa llvmpipe on 2 shared cores, 1080p): a
streak costs about 1 microsecond of set-up plus the shading of its quad, ``(L + 2 r_eff)
x 2 r_eff`` pixels; 100 000 drops spread through a 0.25-40 m frustum take ~0.5 s, the
sample scene's 250 000 (``max_drops``) at 640x360 ~1.3 s. The number of instances, i.e.
the drop field's level-of-detail budget, is what sets the time on software GL.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from ..errors import SettingsError
from ._copies import streak_copies
from ._occlusion import cull_hidden_segments
from ._prep import SEGMENT_ATTRIBUTES, SEGMENT_DTYPE, SEGMENT_FORMAT, pack_segments
from ._programs import camera_program
from ._raster import raster_segments
from .batches import StreakBatch
from .context import is_software_renderer
from .targets import INITIAL_INSTANCES, GpuLayer, clamp_alpha_inplace, upload_instances

#: How :class:`StreakPass` rasterises the streak capsules: ``"gl"`` through the capsule
#: shaders, ``"cpu"`` through :func:`~compositor.gl._raster.raster_segments` (the same image to
#: float32 rounding), ``"auto"`` the CPU on software GL (llvmpipe: bound by its per-capsule
#: set-up, ~4 microseconds a capsule on 2 cores against ~2 on one core on the CPU) and GL on a GPU.
STREAK_RASTERS = ("auto", "gl", "cpu")


@dataclass
class StreakSegments:
    """One exposure's streaks as the capsule instances drawn (:func:`split_streaks`).

    Attributes
    ----------
    data : (M,) ndarray of SEGMENT_DTYPE
    layer : (H, W, 4) float32 ndarray or None
        ``data`` already rasterised on the CPU (:func:`~compositor.gl._raster.raster_segments`,
        unclamped) against the occlusion depth ``layer_depth``, for a renderer that draws its
        streaks on the CPU (``FrameRenderer.prepare`` makes it on its streak thread); the
        renderer uses it instead of rasterising ``data`` again when it draws against that
        same depth array, or an equal one.
    layer_depth : (H, W) float32 ndarray or None
    """

    data: np.ndarray
    layer: np.ndarray | None = None
    layer_depth: np.ndarray | None = None


def split_streaks(batch: StreakBatch, intrinsics, lens=None, depth_tiles=None) -> StreakSegments:
    """The CPU half of the streak pass: the drops through ``lens`` (a
    :class:`~compositor.gl._lens.ThinLens` or None; each drop at its mid-exposure depth),
    near-clipped and packed (:func:`~compositor.gl._prep.pack_segments`), the thinned far
    drops as several thin copies, not one widened disc (issue 15 §1,
    :func:`~compositor.gl._prep.streak_copies`, compiled in :mod:`compositor.gl._copies`),
    and, given ``depth_tiles`` (the
    :func:`~compositor.gl._occlusion.depth_tile_maxima` of the occlusion depth drawn
    against), without the segments hidden behind the scene wherever they could be drawn
    (:func:`~compositor.gl._occlusion.cull_hidden_segments`: the same image, fewer
    instances). No GL: the pipeline runs it on its prepare thread (``FrameRenderer.prepare``)."""
    radius, weight = batch.radius_m, batch.weight
    if lens is not None and len(batch):
        z_mid = 0.5 * (batch.start_cam_m[:, 2].astype(np.float64) + batch.end_cam_m[:, 2])
        radius, weight = lens.defocused(radius, weight, z_mid)
    data = pack_segments(batch.start_cam_m, batch.end_cam_m, radius, weight, batch.layer)
    k = intrinsics
    data = streak_copies(data, k.fx, k.fy, (k.cx, k.cy, k.width, k.height))
    if depth_tiles is not None:
        data = cull_hidden_segments(data, k.fx, k.fy, k.cx, k.cy, k.width, k.height, depth_tiles)
    return StreakSegments(data)


def _same_depth(a: np.ndarray | None, b: np.ndarray) -> bool:
    """Whether a layer rasterised against occlusion depth ``a`` is drawn against ``b``: the
    same array, or (a depth sequence's map read again after the births of earlier frames
    read theirs) an equal one (~3 ms at 1080p)."""
    return a is b or (a is not None and a.shape == b.shape and np.array_equal(a, b))


class StreakPass:
    """The streak pass of :class:`Renderer` (a mixin; see the module docstring).

    Uses the renderer's targets (:class:`~compositor.gl.targets.Targets`) and its lens
    (``self._lens``, :meth:`Renderer.set_lens`).
    """

    def _init_streaks(self, streak_raster: str = "auto") -> None:
        """Build the capsule program and its instance buffer (no streak textures yet) and
        choose where streaks are rasterised (:data:`STREAK_RASTERS`)."""
        if streak_raster not in STREAK_RASTERS:
            raise SettingsError(f"streak_raster must be one of {STREAK_RASTERS}, got {streak_raster!r}")
        if streak_raster == "auto":
            streak_raster = "cpu" if is_software_renderer(self.ctx) else "gl"
        #: "gl" or "cpu": where :meth:`render_streaks` rasterises (the droplets' capsules are
        #: always drawn by GL: a frame has few).
        self.streak_raster = streak_raster
        self._streak_textures: np.ndarray | None = None  # the CPU raster's copy
        self._capsule = self._keep(camera_program(self.ctx, "capsule.vert", "capsule.frag", self.intrinsics))
        self._streak_tex: moderngl.TextureArray | None = None
        self._streak_layers = 0
        self._seg_buf = self._keep(self.ctx.buffer(reserve=INITIAL_INSTANCES * SEGMENT_DTYPE.itemsize))
        self._seg_vao = self._keep(
            self.ctx.vertex_array(self._capsule, [(self._seg_buf, SEGMENT_FORMAT, *SEGMENT_ATTRIBUTES)])
        )

    def set_streak_textures(self, textures: np.ndarray) -> None:
        """The streak-appearance texture array.

        Parameters
        ----------
        textures : (L, h, w, 3) ndarray
            Scene-linear radiance E; rows run along the streak (row 0 = shutter open),
            columns across it (column 0 = u = -1), one layer per appearance.
        """
        self._check_alive()
        t = np.asarray(textures)
        if t.ndim != 4 or t.shape[3] != 3 or min(t.shape[:3]) < 1:
            raise SettingsError(f"streak textures must be (L, h, w, 3), got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise SettingsError("streak textures contain non-finite values")
        t = np.ascontiguousarray(t, np.float32)
        n_layers, rows, cols = t.shape[:3]
        if self._streak_tex is None or self._streak_tex.size != (cols, rows, n_layers):
            if self._streak_tex is not None:
                self._objects.remove(self._streak_tex)
                self._streak_tex.release()
            self._streak_tex = self.ctx.texture_array((cols, rows, n_layers), 3, dtype="f4")
            self._streak_tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self._streak_tex.repeat_x = self._streak_tex.repeat_y = False
            self._objects.append(self._streak_tex)
        self._streak_tex.write(t)
        self._streak_layers = n_layers
        self._streak_textures = t if self.streak_raster == "cpu" else None

    def render_streaks(
        self, batch: StreakBatch | StreakSegments, out: np.ndarray | None = None, *, keep_on_gpu: bool = False
    ) -> np.ndarray | GpuLayer:
        """GN06 streaks of one exposure.

        Parameters
        ----------
        batch : StreakBatch or StreakSegments
            The drops, or their segments already made on the CPU (:func:`split_streaks`, with
            this renderer's intrinsics and lens).
        out : (H, W, 4) float32 ndarray, optional
            Written in place and returned.
        keep_on_gpu : bool
            Leave the layer in the target ``"rain"`` and return a :class:`GpuLayer` (no
            read-back, for :meth:`composite`).

        Returns
        -------
        (H, W, 4) float32 or GpuLayer
            Premultiplied scene-linear rain layer, alpha clamped.
        """
        self._check_alive()
        if self._streak_tex is None:
            raise SettingsError("set_streak_textures() must be called before render_streaks()")
        if not isinstance(batch, StreakSegments):
            batch = split_streaks(batch, self.intrinsics, self._lens, self._depth_tiles)
        data = batch.data
        if data.shape[0] and (data["layer"].min() < 0 or data["layer"].max() >= self._streak_layers):
            raise SettingsError(
                f"streak layer {int(data['layer'].min())}..{int(data['layer'].max())} outside "
                f"the texture array's 0..{self._streak_layers - 1}"
            )
        if self.streak_raster == "cpu":
            return self._streaks_from_cpu(batch, out, keep_on_gpu)
        self._begin_accumulation(self._target("rain") if keep_on_gpu else None)
        self._draw_segments(data, self._streak_tex)
        if keep_on_gpu:
            return self._made("rain")
        return self._resolve_into(out)

    def _streaks_from_cpu(self, segments: StreakSegments, out, keep_on_gpu: bool):
        """:meth:`render_streaks` with the capsules rasterised on the CPU (``segments.layer``
        when it was made against this renderer's scene depth, else now), then uploaded into
        the target "rain" or returned, alpha clamped."""
        layer = segments.layer
        if layer is None or not _same_depth(segments.layer_depth, self._scene_z):
            layer = raster_segments(segments.data, self._streak_textures, self._scene_z, self.intrinsics)
        if keep_on_gpu:
            if self.composite_on == "cpu":  # composited from the CPU array itself
                return self._made("rain", host=layer)
            self._target_pair("rain")[0].write(layer)
            return self._made("rain")
        if out is None:
            out = np.empty((self.height, self.width, 4), np.float32)
        self._check_out(out, 4, np.float32)
        np.copyto(out, layer)
        clamp_alpha_inplace(out)
        return out

    def _draw_segments(self, data: np.ndarray, texture) -> None:
        """Add packed segments (``_prep.pack_segments``) to the current accumulation as
        capsules textured by ``texture`` (the streak array, or the droplets' mean radiance)."""
        if not data.shape[0]:
            return
        upload_instances(self._seg_buf, data)
        self._depth_tex.use(0)
        texture.use(1)
        self._seg_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=int(data.shape[0]))
