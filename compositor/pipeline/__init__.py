"""The main job: inputs in, rain composited, outputs out (docs/design.md §1, §8, §9).

The files follow the data:

* :mod:`.rain_settings` - what the job's settings mean for the rain: presets, rate and
  wind, exposure, the up vector, the streak and splash budgets;
* :mod:`.scene` - ``Scene``: every input opened and checked once;
* :mod:`.frame` - ``FrameRenderer``: one frame number and its plate to the composite and
  its passes (``RenderedFrame``); frame k is a pure function of (inputs, settings, seed, k);
* :mod:`.job` - ``render`` streams frames, ``run_job`` writes every output,
  ``render_preview`` one still;
* :mod:`.outputs` - the outputs beside the frames: output colour, particle and splash exports.
"""

from .frame import FrameInputs, FrameRenderer, RenderedFrame
from .job import JobResult, render, render_preview, run_job
from .rain_settings import (
    DEFAULT_RAIN_RATE_MM_H,
    MIN_SPLASH_BUDGET,
    SPLASH_LOD_MIN_RADIUS_PX,
    SPLASHES_PER_MEGAPIXEL,
    STREAKS_PER_PIXEL,
    RainPreset,
    exposure_seconds,
    list_rain_presets,
    load_rain_preset,
    rain_parameters,
    splash_budget,
    streak_budget,
    up_vector,
)
from .scene import Scene

__all__ = [
    "DEFAULT_RAIN_RATE_MM_H",
    "MIN_SPLASH_BUDGET",
    "SPLASHES_PER_MEGAPIXEL",
    "SPLASH_LOD_MIN_RADIUS_PX",
    "STREAKS_PER_PIXEL",
    "FrameInputs",
    "FrameRenderer",
    "JobResult",
    "RainPreset",
    "RenderedFrame",
    "Scene",
    "exposure_seconds",
    "list_rain_presets",
    "load_rain_preset",
    "rain_parameters",
    "render",
    "render_preview",
    "run_job",
    "splash_budget",
    "streak_budget",
    "up_vector",
]
