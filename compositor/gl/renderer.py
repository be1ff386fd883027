"""The moderngl offscreen renderer: streaks, droplets, water sheets, compositing (docs/design.md §8).

Every pass draws into a float32 RGBA framebuffer of the camera's size with additive
blending and returns a **premultiplied, scene-linear** layer ``(H, W, 4)`` float32 (image
row 0 at the top, the pixel-centre convention of :mod:`compositor.scene.camera`). The
numpy module :mod:`compositor.gl.reference` computes the same images pixel by pixel;
the tests hold the two together.

:class:`Renderer` owns the context and is put together from one mixin per part, each in
the module of its data, with the shader programs it builds and the exact semantics in its
docstring: :class:`~compositor.gl.targets.Targets` (scene depth, targets, read-back, the
alpha clamp; :mod:`compositor.gl.targets`), :class:`~compositor.gl.streaks.StreakPass`
(the coverage of a moving drop; :mod:`compositor.gl.streaks`),
:class:`~compositor.gl.droplets.DropletPass` (sprites, paths, point energy;
:mod:`compositor.gl.droplets`), :class:`~compositor.gl.sheets.SheetPass` (crown triangles;
:mod:`compositor.gl.sheets`) and :class:`~compositor.gl.composite.CompositePass` (float and
encoded composite; :mod:`compositor.gl.composite`). Mixins rather than pass objects
because the passes share their state rather than hand it over: one accumulation target and
scene-depth texture, one lens, the capsule program that both streaks and analytic droplet
paths draw with, the sheets drawn into the splash layer, the sprite mean that the composite
adds for point energies. With one ``self`` each public method keeps its code and numpydoc
in its pass's module and ``Renderer``'s methods and attributes are the same as before the
split; each mixin's docstring says what it uses of the others.

Texture lookups (streak textures, sprite) use the GL's bilinear filter with clamp-to-edge
and texel centres at (i + 0.5) / n; software GL (llvmpipe) filters in float and matches the
numpy reference to float32 rounding, GPUs interpolate with 8-bit weights (an error of at most
1/512 of the difference between neighbouring texels).

Buffers, textures, programs and framebuffers are created once per renderer (the composite
shader once per configuration of layer count and transfer, on first use); instance data
goes into persistent buffers that are orphaned (grown when needed) each frame, and results
are read with ``Framebuffer.read_into`` (into ``out=`` when given).

The names this module held before the split stay importable from it.
"""

from __future__ import annotations

import moderngl

from ..scene.camera import Intrinsics
from ._lens import ThinLens
from .composite import MAX_GL_LAYERS, CompositePass, merge_over
from .context import get_context
from .droplets import DROPLET_MODES, DropletPass, premultiplied_sprite, sprite_mean_radiance
from .sheets import SheetPass
from .streaks import StreakPass
from .targets import NO_SURFACE_DEPTH_M, GpuLayer, Targets, clamp_alpha_inplace

__all__ = [
    "DROPLET_MODES",
    "MAX_GL_LAYERS",
    "NO_SURFACE_DEPTH_M",
    "GpuLayer",
    "Renderer",
    "clamp_alpha_inplace",
    "merge_over",
    "premultiplied_sprite",
    "sprite_mean_radiance",
]


class Renderer(StreakPass, DropletPass, SheetPass, CompositePass, Targets):
    """Offscreen GL passes for one camera (see the module docstring for the exact semantics).

    Parameters
    ----------
    intrinsics : Intrinsics
        The camera; every pass renders ``(intrinsics.height, intrinsics.width)`` images.
    ctx : moderngl.Context, optional
        Defaults to the process context of :func:`compositor.gl.context.get_context`.
    streak_raster : {"auto", "gl", "cpu"}
        Where the streak capsules are rasterised (:data:`~compositor.gl.streaks.STREAK_RASTERS`):
        "auto" on the CPU under software GL, by GL on a GPU; the same image to float32
        rounding either way.
    composite_on : {"auto", "gl", "cpu"}
        Where :meth:`composite` and :meth:`composite_encoded` (8-bit plates) composite
        (:data:`~compositor.gl.composite.COMPOSITE_DEVICES`): "auto" on the CPU under software
        GL, by GL on a GPU; the CPU kernel gives the numpy reference's floats and codes, GL's
        shader differs from them by float32 rounding and by a code, rarely.
    """

    def __init__(
        self,
        intrinsics: Intrinsics,
        ctx: moderngl.Context | None = None,
        *,
        streak_raster: str = "auto",
        composite_on: str = "auto",
    ):
        self.intrinsics = intrinsics
        self.ctx = ctx if ctx is not None else get_context()
        self._init_composite(composite_on)
        self._init_targets()
        self._init_streaks(streak_raster)
        self._init_droplets()
        self._init_sheets()
        self._lens: ThinLens | None = None

    def set_lens(self, lens: ThinLens | None) -> None:
        """Thin-lens defocus of every drop and droplet drawn from now on (None: a pinhole).

        Each drop is drawn with the radius ``r + R(z)`` and the weight ``w (r / (r + R))^2``
        of :meth:`ThinLens.defocused` (R the circle of confusion's radius in its plane, at its
        mid-exposure depth): the same energy, spread over the blur (``--defocus``).
        """
        self._check_alive()
        self._lens = lens

    def release(self) -> None:
        """Free every GL object of this renderer (the shared context stays)."""
        if self._released:
            return
        self._release_objects()
        self._release_composite()
        self._released = True

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
