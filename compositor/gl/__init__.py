"""render stage: moderngl offscreen passes (streaks, droplets, water sheets) and compositing.

``Renderer`` (:mod:`compositor.gl.renderer`) draws the batches of :mod:`compositor.gl.batches`
through its passes, one module each: :mod:`~compositor.gl.targets` (GL-side images, read-back,
``GpuLayer``), :mod:`~compositor.gl.streaks`, :mod:`~compositor.gl.droplets`,
:mod:`~compositor.gl.sheets` and :mod:`~compositor.gl.composite`; the numpy references of
every pass live in :mod:`compositor.gl.reference`.
"""

from .batches import DropletBatch, StreakBatch
from .context import get_context, gl_renderer_name
from .renderer import Renderer
from .targets import GpuLayer

__all__ = ["DropletBatch", "GpuLayer", "Renderer", "StreakBatch", "get_context", "gl_renderer_name"]
