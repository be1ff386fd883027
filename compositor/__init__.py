"""rainify: physically based rain for real footage.

Rain streaks after Garg & Nayar, "Photorealistic Rendering of Rain Streaks" (SIGGRAPH
2006), and material-based splashes after Garg, Krishnan & Nayar, "Material Based
Splashing of Water Drops" (EGSR 2007). The few names a compositing script needs::

    import compositor
    job = compositor.RenderJob(input="plate.mp4", depth="depth.exr", mask="mask.png",
                               materials="materials.toml", output="rain.mp4", rain_rate=25.0)
    for frame in compositor.render(job):      # streaming RenderedFrame objects
        frame.beauty, frame.layers["rain"], frame.layers["splash"]
    compositor.run_job(job)                    # or render and write every output

The stages live in their own packages: :mod:`compositor.io`, :mod:`compositor.scene`,
:mod:`compositor.splash` (the EGSR07 model), :mod:`compositor.rain` (GN06 streaks),
:mod:`compositor.impacts` (splashes in the scene), :mod:`compositor.render` (moderngl),
:mod:`compositor.farm`.
"""

from .errors import InputError, RainifyError, SettingsError
from .io import open_sink, open_source
from .pipeline import (
    FrameRenderer,
    JobResult,
    RenderedFrame,
    Scene,
    list_rain_presets,
    load_rain_preset,
    render,
    render_preview,
    run_job,
)
from .scene.camera import Intrinsics
from .settings import RenderJob
from .splash import (
    SplashMaterial,
    SplashSample,
    add_bias,
    azimuthal_scale,
    blend,
    list_materials,
    load_material,
    sample_splashes,
)

__version__ = "0.1.0"

__all__ = [
    "FrameRenderer",
    "InputError",
    "Intrinsics",
    "JobResult",
    "RainifyError",
    "RenderJob",
    "RenderedFrame",
    "Scene",
    "SettingsError",
    "SplashMaterial",
    "SplashSample",
    "add_bias",
    "azimuthal_scale",
    "blend",
    "list_materials",
    "list_rain_presets",
    "load_material",
    "load_rain_preset",
    "open_sink",
    "open_source",
    "render",
    "render_preview",
    "run_job",
    "sample_splashes",
]
