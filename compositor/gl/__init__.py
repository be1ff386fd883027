"""render stage: moderngl offscreen passes (streaks, droplets, water sheets) and compositing.

``Renderer`` draws the batches of :mod:`compositor.gl.batches`; the numpy references of
every pass live in :mod:`compositor.gl.reference`.
"""

from .batches import DropletBatch, StreakBatch
from .context import get_context, gl_renderer_name
from .renderer import GpuLayer, Renderer

__all__ = ["DropletBatch", "GpuLayer", "Renderer", "StreakBatch", "get_context", "gl_renderer_name"]
