"""The moderngl offscreen renderer: streaks, droplets, water sheets, compositing (docs/design.md §8).

Every pass draws into a float32 RGBA framebuffer of the camera's size with additive
blending and returns a **premultiplied, scene-linear** layer ``(H, W, 4)`` float32 (image
row 0 at the top, the pixel-centre convention of :mod:`compositor.scene.camera`). The
numpy module :mod:`compositor.gl.reference` computes the same images pixel by pixel;
the tests hold the two together.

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

Droplet sprites ("subframes", EGSR07 §6.2)
-------------------------------------------
Each droplet at each of the S sub-frame positions is a splat of weight ``w/S`` of the
sprite: the sprite's square ``[-1, 1]^2`` is mapped onto the droplet's projected disc
``(c_x ± r_x, c_y ± r_y)``, ``r_x = f_x r / z`` (row 0 of the sprite at the top), with the
same energy-preserving minimum size. The sprite is stored premultiplied (``A RGB``, ``A``)
and sampled bilinearly; each covered pixel gets ``w/S / k^2`` times that sample, unless the
droplet's depth is behind the scene. NaN positions are skipped.

"analytic" draws the droplet's path through its samples as segments with the coverage
above (see :func:`compositor.gl._prep.droplet_segments` for how the S time slots map to
segments) and the sprite's coverage-weighted mean radiance ``sum(A RGB) / sum(A)``. The two
agree when the sprite's A is the disc's coverage (mean A = pi/4). With ``merge_subpixel`` the
segments drawn below ``MIN_SPLAT_RADIUS_PX`` are deposited along their projected path into
the point-energy map instead (:mod:`compositor.gl._paths`): every droplet's exposure is a
continuous path, whatever its size (the pipeline's mode; "subframes" draws S dots).

Alpha clamp
-----------
After accumulation a streak or droplet pixel with ``a > 1`` (several drops covering it for
more than the whole exposure in total) is scaled by ``1/a``: rgb becomes the weighted mean
radiance of what covers it and the pixel is opaque. ``render_triangles`` returns the raw
additive sum (its caller averages sub-frames first); ``composite`` applies the same clamp to
every layer it is given, so an unclamped layer is never composited with a negative
``1 - a``.

Compositing
-----------
``layers[0]`` over ``layers[1]`` over ... over the background, premultiplied, in
scene-linear light: ``C = L0 + (1 - a0) (L1 + (1 - a1) (... + (1 - a_n) B))``.
``composite_encoded`` does the same on 8- or 16-bit encoded frames in one full-screen
shader pass: decode through the exact table of :mod:`compositor.io._transfer`, over,
encode, clip and round into an integer target.

Texture lookups (streak textures, sprite) use the GL's bilinear filter with clamp-to-edge
and texel centres at (i + 0.5) / n; software GL (llvmpipe) filters in float and matches the
numpy reference to float32 rounding, GPUs interpolate with 8-bit weights (an error of at most
1/512 of the difference between neighbouring texels).

Buffers, textures, programs and framebuffers are created once per renderer (the composite
shader once per configuration of layer count and transfer, on first use); instance data
goes into persistent buffers that are orphaned (grown when needed) each frame, and results
are read with ``Framebuffer.read_into`` (into ``out=`` when given).

Cost (``python -m compositor.gl.bench``; Mesa llvmpipe on 2 shared cores, 1080p): a
streak costs about 1 microsecond of set-up plus the shading of its quad, ``(L + 2 r_eff)
x 2 r_eff`` pixels; 100 000 drops spread through a 0.25-40 m frustum take ~0.5 s, the
sample scene's 250 000 (``max_drops``) at 640x360 ~1.3 s. The number of instances, i.e.
the drop field's level-of-detail budget, is what sets the time on software GL.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import moderngl
import numpy as np

from ..errors import SettingsError
from ..scene.camera import Intrinsics
from ._lens import ThinLens
from ._paths import deposit_paths
from ._prep import (
    MAX_SPREAD_ALPHA,
    MIN_SPLAT_RADIUS_PX,
    NEAR_PLANE_M,
    SEGMENT_ATTRIBUTES,
    SEGMENT_DTYPE,
    SEGMENT_FORMAT,
    SHEET_ATTRIBUTES,
    SHEET_DTYPE,
    SHEET_FORMAT,
    SPLAT_ATTRIBUTES,
    SPLAT_DTYPE,
    SPLAT_FORMAT,
    add_point_energies,
    droplet_segments,
    pack_segments,
    pack_sheets,
    pack_splats,
    split_splats,
)
from ._programs import build_program, set_uniform
from .batches import DropletBatch, StreakBatch
from .context import get_context

#: Scene depth stored for "no surface" (finite, so no GL implementation's NaN handling matters).
NO_SURFACE_DEPTH_M: float = 3.0e38

#: Droplet rendering modes (task brief E / EGSR07 §6.2).
DROPLET_MODES: tuple[str, ...] = ("subframes", "analytic")

#: Layers the composite shader takes at once (more are merged in numpy first).
MAX_GL_LAYERS: int = 4

_TRANSFER_CODES = {"linear": 0, "srgb": 1, "rec709": 2}
_INITIAL_INSTANCES = 1024


@dataclass(frozen=True)
class GpuLayer:
    """A premultiplied layer left on the GL side (no read-back) for :meth:`Renderer.composite`.

    Made by ``render_streaks(..., keep_on_gpu=True)``, ``render_droplets(..., keep_on_gpu=True)``
    and :meth:`Renderer.upload_layer`. It lives in the renderer's target of that name and is
    valid until the next pass into the same target: composite refuses a stale one. Its alpha
    is clamped by the composite shader (a > 1 normalised), as the read-back passes clamp it.

    Attributes
    ----------
    target : str
        Name of the renderer's target holding it.
    generation : int
        Which pass into the target made it.
    with_points : bool
        Whether the renderer's point-energy map of that pass belongs to it (sub-pixel
        droplets, added by the composite shader).
    """

    target: str
    generation: int
    with_points: bool = False


class Renderer:
    """Offscreen GL passes for one camera (see the module docstring for the exact semantics).

    Parameters
    ----------
    intrinsics : Intrinsics
        The camera; every pass renders ``(intrinsics.height, intrinsics.width)`` images.
    ctx : moderngl.Context, optional
        Defaults to the process context of :func:`compositor.gl.context.get_context`.
    """

    def __init__(self, intrinsics: Intrinsics, ctx: moderngl.Context | None = None):
        self.intrinsics = intrinsics
        self.ctx = ctx if ctx is not None else get_context()
        w, h = int(intrinsics.width), int(intrinsics.height)
        max_size = int(self.ctx.info["GL_MAX_TEXTURE_SIZE"])
        if not (0 < w <= max_size and 0 < h <= max_size):
            raise SettingsError(f"image size {w}x{h} is outside what OpenGL here allows (1..{max_size})")
        self.width, self.height = w, h
        self._released = False
        ctx = self.ctx
        self._objects: list = []

        def keep(obj):
            self._objects.append(obj)
            return obj

        self._capsule = keep(build_program(ctx, "capsule.vert", "capsule.frag"))
        self._sprite = keep(build_program(ctx, "sprite.vert", "sprite.frag"))
        self._sheet = keep(build_program(ctx, "sheet.vert", "sheet.frag"))
        self._composites: dict[tuple, tuple[moderngl.Program, moderngl.VertexArray]] = {}
        for prog in (self._capsule, self._sprite, self._sheet):
            set_uniform(prog, "u_focal_px", (float(intrinsics.fx), float(intrinsics.fy)))
            set_uniform(prog, "u_inv_focal_px", (1.0 / intrinsics.fx, 1.0 / intrinsics.fy))
            set_uniform(prog, "u_centre_px", (float(intrinsics.cx), float(intrinsics.cy)))
            set_uniform(prog, "u_size_px", (float(w), float(h)))
            set_uniform(prog, "u_min_radius_px", MIN_SPLAT_RADIUS_PX)
            set_uniform(prog, "u_max_spread_alpha", MAX_SPREAD_ALPHA)
            set_uniform(prog, "u_near_m", NEAR_PLANE_M)
            set_uniform(prog, "u_depth", 0)
            set_uniform(prog, "u_texture", 1)
            set_uniform(prog, "u_sprite", 1)

        def tex(components, dtype="f4", size=(w, h)):
            t = keep(ctx.texture(size, components, dtype=dtype))
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)
            t.repeat_x = t.repeat_y = False
            return t

        self._depth_tex = tex(1)
        self._scene_z = np.full((h, w), NO_SURFACE_DEPTH_M, np.float32)  # what _depth_tex holds
        self._depth_tex.write(self._scene_z)
        # integer-code background textures and targets, per code width, made on first use
        self._code_bg: dict[str, moderngl.Texture] = {}
        self._code_fbo: dict[str, moderngl.Framebuffer] = {}
        # layer textures (33 MB each at 1080p on llvmpipe) are made as composites first need them
        self._layer_texs: list[moderngl.Texture] = []
        # GL-side layers (GpuLayer): name -> (texture, framebuffer), made on first use
        self._targets: dict[str, tuple[moderngl.Texture, moderngl.Framebuffer]] = {}
        self._generations: dict[str, int] = {}
        self._points_tex: moderngl.Texture | None = None  # R32F point energies of a GpuLayer
        self._bg_float: moderngl.Texture | None = None  # float background of composite()
        self._luts: dict[tuple[str, int], moderngl.Texture] = {}
        self._tex = tex

        self._lens: ThinLens | None = None
        self._streak_tex: moderngl.TextureArray | None = None
        self._streak_layers = 0
        self._sprite_tex: moderngl.Texture | None = None
        self._sprite_mean_rgba = np.zeros(4)
        self._mean_tex = keep(ctx.texture_array((1, 1, 1), 3, dtype="f4"))
        self._mean_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)

        self._seg_buf = keep(ctx.buffer(reserve=_INITIAL_INSTANCES * SEGMENT_DTYPE.itemsize))
        self._seg_vao = keep(
            ctx.vertex_array(self._capsule, [(self._seg_buf, SEGMENT_FORMAT, *SEGMENT_ATTRIBUTES)])
        )
        self._splat_buf = keep(ctx.buffer(reserve=_INITIAL_INSTANCES * SPLAT_DTYPE.itemsize))
        self._splat_vao = keep(
            ctx.vertex_array(self._sprite, [(self._splat_buf, SPLAT_FORMAT, *SPLAT_ATTRIBUTES)])
        )
        self._sheet_buf = keep(ctx.buffer(reserve=_INITIAL_INSTANCES * 3 * SHEET_DTYPE.itemsize))
        self._sheet_vao = keep(
            ctx.vertex_array(self._sheet, [(self._sheet_buf, SHEET_FORMAT, *SHEET_ATTRIBUTES)])
        )

    # ------------------------------------------------------------------ scene inputs

    def set_scene_depth(self, depth_m: np.ndarray) -> None:
        """Scene planar depth used for occlusion.

        Parameters
        ----------
        depth_m : (H, W) ndarray
            Planar z [m]; NaN, inf and values <= 0 are "no surface" (never occlude).
        """
        self._check_alive()
        d = np.asarray(depth_m)
        if d.shape != (self.height, self.width):
            raise SettingsError(
                f"scene depth is {d.shape[::-1] if d.ndim == 2 else d.shape}, the camera is "
                f"{self.width}x{self.height}"
            )
        d = d.astype(np.float32, copy=False)
        z = np.where(np.isfinite(d) & (d > 0), d, np.float32(NO_SURFACE_DEPTH_M)).astype(np.float32)
        self._depth_tex.write(z)
        self._scene_z = z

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

    def set_droplet_sprite(self, sprite: np.ndarray) -> None:
        """The droplet sprite (one ray-traced transparent sphere, EGSR07 §6.2).

        Parameters
        ----------
        sprite : (s, s, 4) ndarray
            RGB: radiance of the droplet where it covers the texel (straight, not
            premultiplied); A: the fraction of the texel the disc covers. The square
            spans the disc's diameter ([-1, 1]^2 of its radius), row 0 at the top.
        """
        self._check_alive()
        s = np.asarray(sprite, np.float64)
        if s.ndim != 3 or s.shape[2] != 4 or s.shape[0] != s.shape[1] or s.shape[0] < 1:
            raise SettingsError(f"droplet sprite must be (s, s, 4), got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise SettingsError("droplet sprite contains non-finite values")
        premult = premultiplied_sprite(s)
        size = s.shape[0]
        if self._sprite_tex is None or self._sprite_tex.size != (size, size):
            if self._sprite_tex is not None:
                self._objects.remove(self._sprite_tex)
                self._sprite_tex.release()
            self._sprite_tex = self.ctx.texture((size, size), 4, dtype="f4")
            self._sprite_tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self._sprite_tex.repeat_x = self._sprite_tex.repeat_y = False
            self._objects.append(self._sprite_tex)
        self._sprite_tex.write(premult.astype(np.float32))
        # the mean of the texture as uploaded (float32), for the merged sub-pixel splats
        self._sprite_mean_rgba = premult.astype(np.float32).mean(axis=(0, 1), dtype=np.float64)
        self._mean_tex.write(sprite_mean_radiance(s).astype(np.float32).reshape(1, 1, 1, 3))

    def set_lens(self, lens: ThinLens | None) -> None:
        """Thin-lens defocus of every drop and droplet drawn from now on (None: a pinhole).

        Each drop is drawn with the radius ``r + R(z)`` and the weight ``w (r / (r + R))^2``
        of :meth:`ThinLens.defocused` (R the circle of confusion's radius in its plane, at its
        mid-exposure depth): the same energy, spread over the blur (``--defocus``).
        """
        self._check_alive()
        self._lens = lens

    # ------------------------------------------------------------------ passes

    def render_streaks(
        self, batch: StreakBatch, out: np.ndarray | None = None, *, keep_on_gpu: bool = False
    ) -> np.ndarray | GpuLayer:
        """GN06 streaks of one exposure.

        Parameters
        ----------
        batch : StreakBatch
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
        radius, weight = batch.radius_m, batch.weight
        if self._lens is not None and len(batch):
            z_mid = 0.5 * (batch.start_cam_m[:, 2].astype(np.float64) + batch.end_cam_m[:, 2])
            radius, weight = self._lens.defocused(radius, weight, z_mid)
        data = pack_segments(batch.start_cam_m, batch.end_cam_m, radius, weight, batch.layer)
        if data.shape[0] and (data["layer"].min() < 0 or data["layer"].max() >= self._streak_layers):
            raise SettingsError(
                f"streak layer {int(data['layer'].min())}..{int(data['layer'].max())} outside "
                f"the texture array's 0..{self._streak_layers - 1}"
            )
        self._begin_accumulation(self._target("rain") if keep_on_gpu else None)
        self._draw_segments(data, self._streak_tex)
        if keep_on_gpu:
            return self._made("rain")
        return self._resolve_into(out)

    def render_droplets(
        self,
        batch: DropletBatch,
        mode: str = "subframes",
        out: np.ndarray | None = None,
        *,
        merge_subpixel: bool = False,
        sheets: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        keep_on_gpu: bool = False,
    ) -> np.ndarray | GpuLayer:
        """Motion-blurred splash droplets of one exposure.

        Parameters
        ----------
        batch : DropletBatch
        mode : {"subframes", "analytic"}
            Average of S sprite splats (EGSR07 §6.2) or analytic capsules through them (the
            path's exposure is continuous).
        out : (H, W, 4) float32 ndarray, optional
        merge_subpixel : bool
            Droplets drawn smaller than ``MIN_SPLAT_RADIUS_PX`` go into a point-energy map
            instead of being drawn as enlarged sprites or capsules (far cheaper on software GL,
            where most splash droplets of a street scene are that small). "subframes": each
            splat's energy at the pixel holding its centre (``_prep.split_splats``: dotted
            trails, S points per droplet); "analytic": each path segment's energy deposited
            continuously along its projected path (``_paths.deposit_paths``), the other
            segments drawn as capsules: continuous motion blur, what the pipeline draws.
        sheets : (vertices, radiance, alpha), optional
            Thin sheets (crowns) drawn into the same layer, as :meth:`render_triangles` draws
            them, before the alpha clamp: one read-back for the whole splash layer.
        keep_on_gpu : bool
            Leave the layer in the target ``"splash"`` and return a :class:`GpuLayer`; the
            merged sub-pixel splats go with it as a point-energy map (uploaded, 4 bytes a
            pixel) that the composite shader adds before the alpha clamp.

        Returns
        -------
        (H, W, 4) float32 or GpuLayer
            Premultiplied scene-linear splash layer, alpha clamped.
        """
        self._check_alive()
        if mode not in DROPLET_MODES:
            raise SettingsError(f"droplet mode must be one of {', '.join(DROPLET_MODES)}, got {mode!r}")
        if self._sprite_tex is None:
            raise SettingsError("set_droplet_sprite() must be called before render_droplets()")
        self._begin_accumulation(self._target("splash") if keep_on_gpu else None)
        energy = None
        if self._lens is not None and len(batch) and batch.positions_cam_m.shape[0]:
            z = batch.positions_cam_m[..., 2].astype(np.float64)
            n_valid = np.isfinite(z).sum(0)
            z_mid = np.where(n_valid > 0, np.nansum(z, 0) / np.maximum(n_valid, 1), np.nan)
            radius, weight = self._lens.defocused(batch.radius_m, batch.weight, z_mid)
            batch = DropletBatch(batch.positions_cam_m, radius, weight, batch.splash_id)
        if len(batch) and batch.positions_cam_m.shape[0]:
            if mode == "subframes":
                if merge_subpixel:
                    k = self.intrinsics
                    data, energy = split_splats(
                        batch.positions_cam_m,
                        batch.radius_m,
                        batch.weight,
                        k.fx,
                        k.fy,
                        k.cx,
                        k.cy,
                        self._scene_z,
                    )
                else:
                    data = pack_splats(batch.positions_cam_m, batch.radius_m, batch.weight)
                if data.shape[0]:
                    _upload(self._splat_buf, data)
                    self._depth_tex.use(0)
                    self._sprite_tex.use(1)
                    self._splat_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=int(data.shape[0]))
            elif merge_subpixel:
                k = self.intrinsics
                (start, end, radius, weight), energy = deposit_paths(
                    batch.positions_cam_m,
                    batch.radius_m,
                    batch.weight,
                    k.fx,
                    k.fy,
                    k.cx,
                    k.cy,
                    self._scene_z,
                    splash_id=batch.splash_id,
                )
                if not energy.any():
                    energy = None
                self._draw_segments(pack_segments(start, end, radius, weight, 0), self._mean_tex)
            else:
                start, end, radius, weight = droplet_segments(
                    batch.positions_cam_m, batch.radius_m, batch.weight
                )
                self._draw_segments(pack_segments(start, end, radius, weight, 0), self._mean_tex)
        if sheets is not None:
            self._draw_sheets(*sheets)
        if keep_on_gpu:
            if energy is None:
                return self._made("splash")
            if self._points_tex is None:
                self._points_tex = self._tex(1)
            self._points_tex.write(energy)
            return self._made("splash", with_points=True)
        if energy is None:
            return self._resolve_into(out)
        out = self._read_rgba(self._accum_fbo, out)
        add_point_energies(energy, self._sprite_mean_rgba, out)
        clamp_alpha_inplace(out)
        return out

    def render_triangles(
        self,
        vertices_cam_m: np.ndarray,
        radiance: np.ndarray,
        alpha: np.ndarray,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Thin transparent water sheets (crowns), one sub-frame.

        A pixel whose centre is inside a triangle (GL rasterisation rule) and in front of
        the scene gets ``rgb += alpha radiance``, ``a += alpha`` from every such triangle
        (both walls of a crown add). Triangles are clipped at the near plane.

        Parameters
        ----------
        vertices_cam_m : (K, 3, 3) ndarray
            Triangle corners [m, camera frame].
        radiance : (K, 3) ndarray
            Scene-linear radiance of each sheet.
        alpha : (K,) ndarray
            Opacity of each sheet.
        out : (H, W, 4) float32 ndarray, optional

        Returns
        -------
        (H, W, 4) float32
            The raw additive premultiplied sum (not alpha-clamped; average sub-frames first).
        """
        self._check_alive()
        self._begin_accumulation()
        self._draw_sheets(vertices_cam_m, radiance, alpha)
        return self._read_rgba(self._accum_fbo, out)

    def _draw_sheets(self, vertices_cam_m, radiance, alpha) -> None:
        """Add thin sheets to the current accumulation (see :meth:`render_triangles`)."""
        v = np.asarray(vertices_cam_m)
        if v.ndim != 3 or v.shape[1:] != (3, 3):
            raise SettingsError(f"triangle vertices must be (K, 3, 3), got {v.shape}")
        if np.shape(radiance) != (v.shape[0], 3) or np.shape(alpha) != (v.shape[0],):
            raise SettingsError(
                f"triangle radiance must be ({v.shape[0]}, 3) and alpha ({v.shape[0]},), got "
                f"{np.shape(radiance)} and {np.shape(alpha)}"
            )
        data = pack_sheets(v, radiance, alpha)
        if data.shape[0]:
            _upload(self._sheet_buf, data)
            self._depth_tex.use(0)
            self._sheet_vao.render(moderngl.TRIANGLES, vertices=int(data.shape[0]))

    def upload_layer(self, name: str, layer: np.ndarray) -> GpuLayer:
        """Put a premultiplied (H, W, 4) layer into the target ``name`` (e.g. a static rain
        fog, uploaded once) and return it as a :class:`GpuLayer`."""
        self._check_alive()
        if name in ("rain", "splash") or name.startswith("_"):
            raise SettingsError(f"target {name!r} belongs to the render passes")
        a = self._check_image(layer, 4, f"layer {name!r}")
        tex, _ = self._target_pair(name)
        tex.write(np.ascontiguousarray(a, np.float32))
        return self._made(name)

    # ------------------------------------------------------------------ compositing

    def composite(
        self, background_linear: np.ndarray, layers: Sequence[np.ndarray], out: np.ndarray | None = None
    ) -> np.ndarray:
        """Premultiplied "over" in scene-linear light: layers[0] over layers[1] ... over background.

        One full-screen pass on the GL side (layers beyond the fourth are merged with
        ``over`` in numpy first, which is exact: "over" is associative).

        Parameters
        ----------
        background_linear : (H, W, 3) ndarray
            Scene-linear background.
        layers : sequence of (H, W, 4) ndarray
            Premultiplied layers, front first; a layer with a > 1 is normalised first.
        out : (H, W, 3) float32 ndarray, optional

        Returns
        -------
        (H, W, 3) float32
        """
        self._check_alive()
        bg = self._check_image(background_linear, 3, "background")
        gl_layers, points_layer = self._bind_layers(layers)
        if self._bg_float is None:
            self._bg_float = self._tex(3)
        self._bg_float.write(np.ascontiguousarray(bg, np.float32))
        self._bg_float.use(0)
        fbo = self._target("_composite")
        self._run_composite(gl_layers, encoded_in=False, transfer_out=-1, fbo=fbo, points_layer=points_layer)
        if out is None:
            out = np.empty((self.height, self.width, 3), np.float32)
        self._check_out(out, 3, np.float32)
        fbo.read_into(out, components=3, dtype="f4")
        return out

    def composite_encoded(
        self,
        background_codes: np.ndarray,
        layers: Sequence[np.ndarray],
        transfer: str = "srgb",
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Decode an 8- or 16-bit frame, composite in linear light, encode back: one shader pass.

        Equivalent to ``encode_integers(over(decode_integers(bg), layers), transfer,
        bg.dtype)`` of :mod:`compositor.io._transfer`: decoding uses the same table, so pixels
        no layer touches keep their code values exactly; encoding evaluates the curve in
        float32 (a code value off by one at most, rarely, at rounding boundaries).

        Parameters
        ----------
        background_codes : (H, W, 3) uint8 or uint16 ndarray
            Encoded frame.
        layers : sequence of (H, W, 4) ndarray
            Premultiplied scene-linear layers, front first.
        transfer : {"srgb", "rec709", "linear"}
        out : (H, W, 3) ndarray of the background's dtype, optional

        Returns
        -------
        (H, W, 3) ndarray, the background's dtype
        """
        from ..io._transfer import check_transfer

        self._check_alive()
        check_transfer(transfer)
        bg = np.asarray(background_codes)
        if bg.dtype not in (np.uint8, np.uint16):
            raise SettingsError(f"composite_encoded needs a uint8 or uint16 background, got {bg.dtype}")
        bg = self._check_image(bg, 3, "background")
        kind = "u1" if bg.dtype == np.uint8 else "u2"
        bits = 8 if kind == "u1" else 16
        gl_layers, points_layer = self._bind_layers(layers)
        if kind not in self._code_bg:
            self._code_bg[kind] = self._tex(3, kind)
            self._code_fbo[kind] = self.ctx.framebuffer([self._tex(4, kind)])
            self._objects.append(self._code_fbo[kind])
        self._code_bg[kind].write(np.ascontiguousarray(bg))
        self._code_bg[kind].use(0)
        self._lut(transfer, bits).use(1)
        fbo = self._code_fbo[kind]
        self._run_composite(
            gl_layers,
            encoded_in=True,
            transfer_out=_TRANSFER_CODES[transfer],
            fbo=fbo,
            code_max=(1 << bits) - 1,
            points_layer=points_layer,
        )
        if out is None:
            out = np.empty((self.height, self.width, 3), bg.dtype)
        self._check_out(out, 3, bg.dtype)
        fbo.read_into(out, components=3, dtype=kind, alignment=1)
        return out

    def release(self) -> None:
        """Free every GL object of this renderer (the shared context stays)."""
        if self._released:
            return
        for obj in reversed(self._objects):
            obj.release()
        for lut in self._luts.values():
            lut.release()
        for prog, vao in self._composites.values():
            vao.release()
            prog.release()
        self._objects.clear()
        self._luts.clear()
        self._composites.clear()
        self._released = True

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    # ------------------------------------------------------------------ internals

    def _check_alive(self) -> None:
        if self._released:
            raise RuntimeError("this Renderer has been released")

    def _target_pair(self, name: str) -> tuple[moderngl.Texture, moderngl.Framebuffer]:
        """The RGBA32F texture and framebuffer named ``name``, made on first use ("rain" and
        "splash" for the passes, "_accum" for the read-back passes, "_composite" for the
        float composite, others for :meth:`upload_layer`)."""
        if name not in self._targets:
            tex = self._tex(4)
            fbo = self.ctx.framebuffer([tex])
            self._objects.append(fbo)
            self._targets[name] = (tex, fbo)
        return self._targets[name]

    def _target(self, name: str) -> moderngl.Framebuffer:
        return self._target_pair(name)[1]

    @property
    def _accum_fbo(self) -> moderngl.Framebuffer:
        """Where the passes that are read back accumulate (made on first use: a render that
        keeps every pass on the GL side never needs it)."""
        return self._target_pair("_accum")[1]

    def _made(self, name: str, with_points: bool = False) -> GpuLayer:
        """A new GpuLayer for what was just drawn into target ``name`` (older ones go stale)."""
        self._generations[name] = self._generations.get(name, 0) + 1
        return GpuLayer(name, self._generations[name], with_points)

    def _begin_accumulation(self, fbo: moderngl.Framebuffer | None = None) -> None:
        fbo = self._accum_fbo if fbo is None else fbo  # the read-back passes' target
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.ctx.enable_only(moderngl.BLEND)
        self.ctx.blend_equation = moderngl.FUNC_ADD
        self.ctx.blend_func = moderngl.ONE, moderngl.ONE

    def _draw_segments(self, data: np.ndarray, texture) -> None:
        if not data.shape[0]:
            return
        _upload(self._seg_buf, data)
        self._depth_tex.use(0)
        texture.use(1)
        self._seg_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=int(data.shape[0]))

    def _resolve_into(self, out: np.ndarray | None) -> np.ndarray:
        # the alpha clamp touches few pixels: a sparse numpy pass after read-back is far
        # cheaper than another full-screen GL pass over an RGBA32F target
        out = self._read_rgba(self._accum_fbo, out)
        clamp_alpha_inplace(out)
        return out

    def _read_rgba(self, fbo: moderngl.Framebuffer, out: np.ndarray | None) -> np.ndarray:
        if out is None:
            out = np.empty((self.height, self.width, 4), np.float32)
        self._check_out(out, 4, np.float32)
        fbo.read_into(out, components=4, dtype="f4")
        return out

    def _bind_layers(self, layers: Sequence[np.ndarray | GpuLayer]) -> tuple[int, int]:
        """Bind the composite's layers to texture units 2.. (arrays are uploaded, GpuLayers
        used where they are); returns (number of layers, index of the layer with point
        energies or -1)."""
        layers = list(layers)
        if len(layers) > MAX_GL_LAYERS:
            if any(isinstance(layer, GpuLayer) for layer in layers):
                raise SettingsError(f"composite takes at most {MAX_GL_LAYERS} layers when some are GpuLayers")
            checked = [self._check_image(layer, 4, f"layer {i}") for i, layer in enumerate(layers)]
            layers = checked[: MAX_GL_LAYERS - 1] + [merge_over(checked[MAX_GL_LAYERS - 1 :])]
        uploads = sum(not isinstance(layer, GpuLayer) for layer in layers)
        while len(self._layer_texs) < uploads:
            self._layer_texs.append(self._tex(4))
        points_layer, free = -1, iter(self._layer_texs)
        for i, layer in enumerate(layers):
            if isinstance(layer, GpuLayer):
                if self._generations.get(layer.target) != layer.generation:
                    raise SettingsError(
                        f"GpuLayer {layer.target!r} #{layer.generation} is stale: its target was drawn "
                        "into again (composite a GpuLayer before the next pass into its target)"
                    )
                self._targets[layer.target][0].use(2 + i)
                if layer.with_points:
                    if points_layer >= 0:
                        raise SettingsError("only one layer of a composite can carry point energies")
                    points_layer = i
            else:
                tex = next(free)
                tex.write(np.ascontiguousarray(self._check_image(layer, 4, f"layer {i}"), np.float32))
                tex.use(2 + i)
        if points_layer >= 0:
            self._points_tex.use(2 + MAX_GL_LAYERS)
        return len(layers), points_layer

    def _run_composite(
        self,
        n_layers: int,
        encoded_in: bool,
        transfer_out: int,
        fbo: moderngl.Framebuffer,
        code_max: int = 255,
        points_layer: int = -1,
    ) -> None:
        prog, vao = self._composite_program(n_layers, int(encoded_in), transfer_out, code_max, points_layer)
        if points_layer >= 0:
            mean = self._sprite_mean_rgba.astype(np.float32)
            set_uniform(prog, "u_point_rgba", tuple(float(x) for x in mean))
        fbo.use()
        self.ctx.enable_only(moderngl.NOTHING)
        vao.render(moderngl.TRIANGLES, vertices=3)

    def _composite_program(
        self, n_layers: int, encoded_in: int, transfer_out: int, code_max: int, points_layer: int = -1
    ):
        """The composite shader specialised for one configuration (compiled on first use)."""
        key = (n_layers, encoded_in, transfer_out, code_max, points_layer)
        if key not in self._composites:
            from ..io import _transfer as tf

            prog = build_program(
                self.ctx,
                "fullscreen.vert",
                "composite.frag",
                {
                    "N_LAYERS": n_layers,
                    "ENCODED_IN": encoded_in,
                    "TRANSFER_OUT": transfer_out,
                    "CODE_MAX": code_max,
                    "POINTS_LAYER": points_layer,
                },
            )
            set_uniform(prog, "u_points", 2 + MAX_GL_LAYERS)
            set_uniform(prog, "u_background", 0)
            set_uniform(prog, "u_lut", 1)
            for i in range(MAX_GL_LAYERS):
                set_uniform(prog, f"u_layer{i}", 2 + i)
            for name, value in (
                ("u_srgb_linear_break", tf.SRGB_LINEAR_BREAK),
                ("u_srgb_slope", tf.SRGB_SLOPE),
                ("u_srgb_offset", tf.SRGB_OFFSET),
                ("u_srgb_gamma", tf.SRGB_GAMMA),
                ("u_rec709_linear_break", tf.REC709_LINEAR_BREAK),
                ("u_rec709_slope", tf.REC709_SLOPE),
                ("u_rec709_alpha", tf.REC709_ALPHA),
                ("u_rec709_exponent", tf.REC709_EXPONENT),
            ):
                set_uniform(prog, name, float(value))
            self._composites[key] = (prog, self.ctx.vertex_array(prog, []))
        return self._composites[key]

    def _check_image(self, image: np.ndarray, channels: int, what: str) -> np.ndarray:
        a = np.asarray(image)
        if a.shape != (self.height, self.width, channels):
            raise SettingsError(
                f"{what} must be ({self.height}, {self.width}, {channels}) for this camera, got {a.shape}"
            )
        return a

    def _check_out(self, out: np.ndarray, channels: int, dtype) -> None:
        if (
            out.shape != (self.height, self.width, channels)
            or out.dtype != dtype
            or not out.flags.c_contiguous
        ):
            raise SettingsError(
                f"out must be a C-contiguous ({self.height}, {self.width}, {channels}) "
                f"{np.dtype(dtype).name} array, got {out.shape} {out.dtype}"
            )

    def _lut(self, transfer: str, bits: int) -> moderngl.Texture:
        """Decode table of ``bits``-bit codes: texel (code & 255, code >> 8) = linear value."""
        key = (transfer, bits)
        if key not in self._luts:
            from ..io._transfer import decode_integers

            dtype = np.uint8 if bits == 8 else np.uint16
            codes = np.arange(1 << bits, dtype=np.int64).astype(dtype)
            table = decode_integers(codes, transfer).astype(np.float32)
            lut = self.ctx.texture((256, (1 << bits) // 256), 1, dtype="f4")
            lut.filter = (moderngl.NEAREST, moderngl.NEAREST)
            lut.write(table)
            self._luts[key] = lut
        return self._luts[key]


def premultiplied_sprite(sprite: np.ndarray) -> np.ndarray:
    """``(A RGB, A)`` of a straight-colour sprite ``(s, s, 4)`` (float64)."""
    s = np.asarray(sprite, np.float64)
    out = s.copy()
    out[..., :3] *= s[..., 3:4]
    return out


def sprite_mean_radiance(sprite: np.ndarray) -> np.ndarray:
    """Coverage-weighted mean radiance ``sum(A RGB) / sum(A)`` of a sprite, shape (3,)."""
    s = np.asarray(sprite, np.float64)
    total = float(s[..., 3].sum())
    if total <= 0.0:
        return np.zeros(3)
    return (s[..., :3] * s[..., 3:4]).sum((0, 1)) / total


def clamp_alpha_inplace(layer: np.ndarray) -> None:
    """Scale the pixels of a premultiplied (H, W, 4) layer with a > 1 by 1/a, in place."""
    alpha = layer[..., 3]
    if alpha.size and float(alpha.max()) > 1.0:
        hot = alpha > 1.0
        layer[hot] /= alpha[hot][:, None]


def merge_over(layers: Sequence[np.ndarray]) -> np.ndarray:
    """One premultiplied layer equal to ``layers[0] over layers[1] over ...`` (float32).

    Each layer is normalised first where a > 1, as the composite shader does.
    """
    merged = None
    for layer in reversed(list(layers)):
        lay = np.array(layer, np.float32)
        clamp_alpha_inplace(lay)
        merged = lay if merged is None else lay + (1.0 - lay[..., 3:4]) * merged
    return merged


def _upload(buffer: moderngl.Buffer, data: np.ndarray) -> None:
    """Orphan the persistent buffer (growing it to a power of two if needed) and fill it."""
    nbytes = int(data.nbytes)
    if nbytes > buffer.size:
        buffer.orphan(1 << (nbytes - 1).bit_length())
    else:
        buffer.orphan()
    buffer.write(data)
