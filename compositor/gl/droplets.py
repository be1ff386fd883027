"""The droplet pass: motion-blurred splash droplets as sprite splats, analytic paths and point energy.

:class:`DropletPass` (a mixin of :class:`~compositor.gl.renderer.Renderer`) holds the sprite
program (``shaders/sprite.*``) and its instance buffer, the droplet sprite and its
coverage-weighted mean radiance, and draws :class:`~compositor.gl.batches.DropletBatch` es:
sprite splats, path segments through the streak pass's capsules, the sub-pixel ones merged
into a point-energy map (:mod:`compositor.gl._paths`), and optionally the crowns' sheets into
the same layer. :func:`premultiplied_sprite` and :func:`sprite_mean_radiance` are the
sprite's two forms the pass uses. The numpy reference is
:func:`compositor.gl.reference.droplets_numpy`.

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
"""

from __future__ import annotations

import moderngl
import numpy as np

from ..errors import SettingsError
from ._paths import DropletPaths, defocused_batch, split_droplet_paths
from ._prep import (
    SPLAT_ATTRIBUTES,
    SPLAT_DTYPE,
    SPLAT_FORMAT,
    add_point_energies,
    droplet_segments,
    pack_segments,
    pack_splats,
    split_splats,
)
from ._programs import camera_program
from .batches import DropletBatch
from .targets import INITIAL_INSTANCES, GpuLayer, clamp_alpha_inplace, upload_instances

#: Droplet rendering modes (task brief E / EGSR07 §6.2).
DROPLET_MODES: tuple[str, ...] = ("subframes", "analytic")


class DropletPass:
    """The droplet pass of :class:`Renderer` (a mixin; see the module docstring).

    Uses the renderer's targets (:class:`~compositor.gl.targets.Targets`), its lens
    (``self._lens``), the streak pass's capsules (:meth:`StreakPass._draw_segments`) for the
    analytic paths and the sheet pass (:meth:`SheetPass._draw_sheets`) for ``sheets``.
    """

    def _init_droplets(self) -> None:
        """Build the sprite program and its instance buffer (no sprite yet)."""
        self._sprite = self._keep(camera_program(self.ctx, "sprite.vert", "sprite.frag", self.intrinsics))
        self._sprite_tex: moderngl.Texture | None = None
        self._sprite_mean_rgba = np.zeros(4)
        self._mean_tex = self._keep(self.ctx.texture_array((1, 1, 1), 3, dtype="f4"))
        self._mean_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._splat_buf = self._keep(self.ctx.buffer(reserve=INITIAL_INSTANCES * SPLAT_DTYPE.itemsize))
        self._splat_vao = self._keep(
            self.ctx.vertex_array(self._sprite, [(self._splat_buf, SPLAT_FORMAT, *SPLAT_ATTRIBUTES)])
        )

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

    def render_droplets(
        self,
        batch: DropletBatch | DropletPaths,
        mode: str = "subframes",
        out: np.ndarray | None = None,
        *,
        merge_subpixel: bool = False,
        sheets: tuple[np.ndarray, np.ndarray, np.ndarray] | np.ndarray | None = None,
        keep_on_gpu: bool = False,
    ) -> np.ndarray | GpuLayer:
        """Motion-blurred splash droplets of one exposure.

        Parameters
        ----------
        batch : DropletBatch or DropletPaths
            The droplets, or their analytic split already made on the CPU
            (:func:`~compositor.gl._paths.split_droplet_paths`, with this renderer's lens and
            scene depth; drawn with ``mode="analytic"``, ``merge_subpixel=True`` only).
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
        sheets : (vertices, radiance, alpha) or (3 K,) ndarray of SHEET_DTYPE, optional
            Thin sheets (crowns) drawn into the same layer, as :meth:`render_triangles` draws
            them, before the alpha clamp: one read-back for the whole splash layer; or those
            triangles packed already (:func:`compositor.gl.sheets.checked_sheets`).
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
        if isinstance(batch, DropletPaths):
            if mode != "analytic" or not merge_subpixel:
                raise SettingsError("split droplet paths are drawn with mode='analytic', merge_subpixel=True")
            energy = self._draw_paths(batch)
        elif mode == "analytic" and merge_subpixel:
            energy = self._draw_paths(split_droplet_paths(batch, self.intrinsics, self._scene_z, self._lens))
        else:
            batch = defocused_batch(batch, self._lens)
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
                        upload_instances(self._splat_buf, data)
                        self._depth_tex.use(0)
                        self._sprite_tex.use(1)
                        n_splats = int(data.shape[0])
                        self._splat_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=n_splats)
                else:
                    start, end, radius, weight = droplet_segments(
                        batch.positions_cam_m, batch.radius_m, batch.weight
                    )
                    self._draw_segments(pack_segments(start, end, radius, weight, 0), self._mean_tex)
        if isinstance(sheets, np.ndarray):  # packed already (gl.sheets.checked_sheets)
            self._draw_sheet_vertices(sheets)
        elif sheets is not None:
            self._draw_sheets(*sheets)
        if keep_on_gpu:
            if energy is None:
                return self._made("splash")
            # uploaded when a GL composite needs it (Targets._point_energies)
            self._points_energy, self._points_uploaded = energy, False
            return self._made("splash", with_points=True)
        if energy is None:
            return self._resolve_into(out)
        out = self._read_rgba(self._accum_fbo, out)
        add_point_energies(energy, self._sprite_mean_rgba, out)
        clamp_alpha_inplace(out)
        return out

    def _draw_paths(self, paths: DropletPaths) -> np.ndarray | None:
        """Draw the capsules of a split exposure; returns its point energy (or None)."""
        self._draw_segments(pack_segments(*paths.segments, 0), self._mean_tex)
        return paths.energy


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
