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
:mod:`compositor.impacts` (splashes in the scene), :mod:`compositor.gl` (moderngl),
:mod:`compositor.farm`.
"""

from importlib import import_module

# The public names and the modules that define them. They are imported on first use
# (PEP 562), so ``import compositor.splash`` stays the pure numpy/scipy splash model and
# does not load PyAV, OpenImageIO, OpenCV or moderngl.
_EXPORTS = {
    "InputError": ".errors",
    "RainifyError": ".errors",
    "SettingsError": ".errors",
    "open_sink": ".io",
    "open_source": ".io",
    "FrameRenderer": ".pipeline",
    "JobResult": ".pipeline",
    "RenderedFrame": ".pipeline",
    "Scene": ".pipeline",
    "list_rain_presets": ".pipeline",
    "load_rain_preset": ".pipeline",
    "render": ".pipeline",
    "render_preview": ".pipeline",
    "run_job": ".pipeline",
    "Intrinsics": ".scene.camera",
    "RenderJob": ".settings",
    "SplashMaterial": ".splash",
    "SplashSample": ".splash",
    "add_bias": ".splash",
    "azimuthal_scale": ".splash",
    "blend": ".splash",
    "list_materials": ".splash",
    "load_material": ".splash",
    "sample_splashes": ".splash",
}


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'compositor' has no attribute {name!r}")
    value = getattr(import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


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
