"""The water-sheet pass: thin transparent triangles (the crowns' walls) added to a layer.

:class:`SheetPass` (a mixin of :class:`~compositor.gl.renderer.Renderer`) holds the sheet
program (``shaders/sheet.*``) and its vertex buffer; it draws triangles of one radiance and
opacity each, on their own (:meth:`SheetPass.render_triangles`, one sub-frame, the raw
additive sum) or into the droplet pass's splash layer (``render_droplets(..., sheets=)``).
The numpy reference is :func:`compositor.gl.reference.triangles_numpy`.
"""

from __future__ import annotations

import moderngl
import numpy as np

from ..errors import SettingsError
from ._prep import SHEET_ATTRIBUTES, SHEET_DTYPE, SHEET_FORMAT, pack_sheets
from ._programs import camera_program
from .targets import INITIAL_INSTANCES, upload_instances


class SheetPass:
    """The water-sheet pass of :class:`Renderer` (a mixin; see the module docstring).

    Uses the renderer's targets (:class:`~compositor.gl.targets.Targets`).
    """

    def _init_sheets(self) -> None:
        """Build the sheet program and its vertex buffer."""
        self._sheet = self._keep(camera_program(self.ctx, "sheet.vert", "sheet.frag", self.intrinsics))
        self._sheet_buf = self._keep(self.ctx.buffer(reserve=INITIAL_INSTANCES * 3 * SHEET_DTYPE.itemsize))
        self._sheet_vao = self._keep(
            self.ctx.vertex_array(self._sheet, [(self._sheet_buf, SHEET_FORMAT, *SHEET_ATTRIBUTES)])
        )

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
        self._draw_sheet_vertices(checked_sheets(vertices_cam_m, radiance, alpha))

    def _draw_sheet_vertices(self, data: np.ndarray) -> None:
        """Add packed sheet vertices (:func:`checked_sheets`) to the current accumulation."""
        if data.shape[0]:
            upload_instances(self._sheet_buf, data)
            self._depth_tex.use(0)
            self._sheet_vao.render(moderngl.TRIANGLES, vertices=int(data.shape[0]))


def checked_sheets(vertices_cam_m, radiance, alpha) -> np.ndarray:
    """The sheets' vertices as the sheet pass draws them (:func:`~compositor.gl._prep.pack_sheets`),
    after checking the shapes (one line naming what is wrong). Pure numpy: the pipeline packs a
    frame's crowns on its prepare thread (``FrameRenderer.prepare``).

    Returns
    -------
    (3 K',) ndarray of SHEET_DTYPE
    """
    v = np.asarray(vertices_cam_m)
    if v.ndim != 3 or v.shape[1:] != (3, 3):
        raise SettingsError(f"triangle vertices must be (K, 3, 3), got {v.shape}")
    if np.shape(radiance) != (v.shape[0], 3) or np.shape(alpha) != (v.shape[0],):
        raise SettingsError(
            f"triangle radiance must be ({v.shape[0]}, 3) and alpha ({v.shape[0]},), got "
            f"{np.shape(radiance)} and {np.shape(alpha)}"
        )
    return pack_sheets(v, radiance, alpha)
