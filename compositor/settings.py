"""Every setting of a render job, in one flat, validated dataclass.

The fields map one-to-one to the long options of the main command
(``--rain-rate`` -> ``rain_rate``) and to the keys of a job file (``rainify render
JOB.toml``), so a job file is exactly a saved command line. Units are in the names
where they are not obvious; vectors are 3-tuples in the camera frame (docs/design.md §3).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, fields
from typing import Any

from .errors import SettingsError

Vec3 = tuple[float, float, float]
#: Two numbers (e.g. ``--depth-range NEAR,FAR``).
Pair = tuple[float, float]

#: Which settings change pixels; the rest (output paths, progress) do not enter the hash.
_NON_PIXEL_FIELDS = frozenset(
    {
        "output",
        "aov",
        "export_particles",
        "progress",
        "frames",
        "preview",
        "export_splashes",
        "particle_frame",
        "aov_parts",
        "aov_precision",
    }
)


@dataclass(frozen=True)
class RenderJob:
    """All inputs and settings of one render (docs/design.md §10).

    Attributes
    ----------
    input : str
        Video file or image-sequence pattern (``shot.####.exr``, ``%04d.png``).
    depth : str
        Depth map (one EXR/PNG/.npy for a static camera, or a per-frame pattern).
    mask : str or None
        Material label mask (PNG; one image, or a per-frame pattern, which a moving camera
        needs); None = no splashes anywhere.
    output : str
        Video file or image-sequence pattern; the kind follows the path.
    materials : str or None
        Material map TOML (label -> material); None = every non-zero label is concrete.
    env : str or None
        Lat-long environment map; None = estimated from the first frame.
    rain : str or None
        Rain preset name (presets/rain/*.toml); sets rain_rate and wind unless given.
    rain_rate : float
        Rain rate [mm/h].
    wind : (3,) float
        Wind velocity [m/s], camera frame.
    fov : float
        Horizontal field of view [deg] (ignored when focal_px is given).
    focal_px : float or None
        Focal length [px].
    up : (3,) float or None
        World up in camera coordinates (default level camera (0, -1, 0)).
    pitch : float or None
        Camera pitch [deg], positive looking down (alternative to ``up``).
    shutter : float
        Shutter angle [deg]; exposure = shutter / 360 / fps.
    exposure : float or None
        Exposure time [s]; overrides ``shutter``.
    frames : str or None
        Frame spec (``1-48``, ``1001-1100x2``, ``1-10,20-30``) in output numbering.
    start_frame : int
        Number of the input's first frame.
    seed : int
        Seed of every random choice; frame k is a pure function of (inputs, settings, seed, k).
    camera : str or None
        Camera track (Nuke .chan, USD, JSON or CSV of world-from-camera matrices; see
        :mod:`compositor.scene.tracks`). A static track gives the up vector and focal length;
        a moving one makes the rain world-locked (then ``wind`` is in the track's world frame).
    units_per_metre : float
        Scene units per metre of the camera track's translations.
    colorspace : str or None
        The plate's colour space in the active OpenColorIO config (``$OCIO``, else the built-in
        ACES studio config); srgb / rec709 / linear are aliases. Instead of ``transfer``.
    output_colorspace : str or None
        The output's colour space (default: the plate's, so untouched pixels round-trip).
    aov_parts : {"single", "multi"}
        The AOV EXR as one part with every layer (default) or one part per layer.
    aov_precision : {"half", "float"}
        Pixel type of the AOV beauty and passes (depth.Z is always float).
    splash_lod : bool
        Level of detail of the splashes (``--splash-lod on|off``); off draws (and exports)
        every splash droplet with weight 1.
    export_particles : str or None
        The drawn splash droplets: a per-frame ``.ply``/``.csv`` pattern, or one ``.csv`` /
        ``.usd``/``.usdc``/``.usda`` file for the shot (``compositor.impacts._export``).
    export_splashes : str or None
        One row per splash event at its impact: a ``.csv`` file or per-frame pattern.
    particle_frame : {"camera", "world"} or None
        Axes of the exported positions, velocities and normals; None: camera for a static
        camera, world (the track's world frame) for a moving one.
    """

    input: str
    depth: str
    output: str
    mask: str | None = None
    materials: str | None = None
    env: str | None = None
    aov: str | None = None
    aov_parts: str = "single"
    aov_precision: str = "half"
    rain: str | None = None
    rain_rate: float | None = None
    wind: Vec3 | None = None
    fov: float = 60.0
    focal_px: float | None = None
    up: Vec3 | None = None
    pitch: float | None = None
    camera: str | None = None
    units_per_metre: float = 1.0
    shutter: float = 180.0
    exposure: float | None = None
    frames: str | None = None
    start_frame: int = 1
    seed: int = 0
    streaks: bool = True
    splashes: bool = True
    splash_density: float = 1.0
    splash_lod: bool = True
    depth_channel: str | None = None
    depth_scale: float | None = None
    depth_kind: str = "planar"
    depth_range: Pair | None = None
    depth_shift: float | None = None
    baseline_m: float | None = None
    holes: str = "fill"
    resize_depth: bool = False
    near: float = 0.25
    far: float = 40.0
    max_drops: int | None = None
    max_splashes: int | None = None
    fog: bool = True
    defocus: bool = False
    focus_m: float = 10.0
    f_number: float = 2.8
    sensor_width_mm: float = 36.0
    codec: str = "libx264"
    crf: int = 18
    transfer: str | None = None
    colorspace: str | None = None
    output_colorspace: str | None = None
    drips: str | None = None
    surface_velocity: Vec3 | None = None
    export_particles: str | None = None
    export_splashes: str | None = None
    particle_frame: str | None = None
    preview: int | None = None
    progress: bool = True

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Raise SettingsError for values out of their physical or practical range."""

        def finite(name, value, lo=None, hi=None, *, lo_open=False):
            if value is None:
                return
            if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
                raise SettingsError(f"{_flag(name)} must be a finite number, got {value!r}")
            if lo is not None and (value < lo or (lo_open and value == lo)):
                raise SettingsError(f"{_flag(name)} must be {'>' if lo_open else '>='} {lo}, got {value}")
            if hi is not None and value > hi:
                raise SettingsError(f"{_flag(name)} must be <= {hi}, got {value}")

        finite("rain_rate", self.rain_rate, 0.0, 500.0)
        finite("fov", self.fov, 0.0, 179.0, lo_open=True)
        finite("focal_px", self.focal_px, 0.0, 1e6, lo_open=True)
        finite("pitch", self.pitch, -90.0, 90.0)
        finite("units_per_metre", self.units_per_metre, 0.0, None, lo_open=True)
        finite("shutter", self.shutter, 0.0, 360.0, lo_open=True)
        finite("exposure", self.exposure, 0.0, 10.0, lo_open=True)
        finite("splash_density", self.splash_density, 0.0, 100.0)
        finite("near", self.near, 0.01, 100.0)
        finite("far", self.far, 0.1, 10_000.0)
        finite("depth_scale", self.depth_scale, 0.0, None, lo_open=True)
        finite("crf", self.crf, 0, 63)
        finite("focus_m", self.focus_m, 0.0, 1e6, lo_open=True)
        finite("f_number", self.f_number, 0.5, 128.0)
        finite("sensor_width_mm", self.sensor_width_mm, 1.0, 100.0)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise SettingsError(f"--seed must be a non-negative integer, got {self.seed!r}")
        if not isinstance(self.start_frame, int) or isinstance(self.start_frame, bool):
            raise SettingsError(f"--start-frame must be an integer, got {self.start_frame!r}")
        if self.max_drops is not None and (not isinstance(self.max_drops, int) or self.max_drops < 1):
            raise SettingsError(f"--max-drops must be a positive integer, got {self.max_drops!r}")
        if self.max_splashes is not None and (
            not isinstance(self.max_splashes, int)
            or isinstance(self.max_splashes, bool)
            or self.max_splashes < 1
        ):
            raise SettingsError(f"--max-splashes must be a positive integer, got {self.max_splashes!r}")
        if self.far <= self.near:
            raise SettingsError(f"--far ({self.far}) must be larger than --near ({self.near})")
        from .io._depth import DEPTH_KINDS, HOLE_MODES, check_depth_kind_settings

        if self.depth_kind not in DEPTH_KINDS:
            raise SettingsError(
                f"--depth-kind must be one of {', '.join(DEPTH_KINDS)}, got {self.depth_kind!r}"
            )
        if self.holes not in HOLE_MODES:
            raise SettingsError(f"--holes must be one of {', '.join(HOLE_MODES)}, got {self.holes!r}")
        finite("depth_shift", self.depth_shift)
        finite("baseline_m", self.baseline_m, 0.0, None, lo_open=True)
        if self.depth_range is not None:
            v = self.depth_range
            if len(v) != 2 or not all(isinstance(c, int | float) and math.isfinite(c) for c in v):
                raise SettingsError(f"--depth-range must be two finite numbers NEAR,FAR in metres, got {v!r}")
            if not 0.0 < v[0] < v[1]:
                raise SettingsError(f"--depth-range must be 0 < NEAR < FAR (metres), got {v[0]:g},{v[1]:g}")
        check_depth_kind_settings(
            self.depth_kind,
            self.depth_scale,
            self.depth_range,
            self.depth_shift,
            self.baseline_m,
            self.focal_px,
            need_focal=True,
        )
        if self.aov_parts not in ("single", "multi"):
            raise SettingsError(f"--aov-parts must be 'single' or 'multi', got {self.aov_parts!r}")
        if self.aov_precision not in ("half", "float"):
            raise SettingsError(f"--aov-precision must be 'half' or 'float', got {self.aov_precision!r}")
        if self.particle_frame not in (None, "camera", "world"):
            raise SettingsError(f"--particle-frame must be 'camera' or 'world', got {self.particle_frame!r}")
        if self.transfer is not None and self.colorspace is not None:
            raise SettingsError("give either --transfer or --colorspace, not both")
        for name in ("colorspace", "output_colorspace"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, str) or not value.strip()):
                raise SettingsError(f"{_flag(name)} must be a colour space name, got {value!r}")
        if self.transfer not in (None, "srgb", "rec709", "linear"):
            raise SettingsError(f"--transfer must be srgb, rec709 or linear, got {self.transfer!r}")
        for name in ("wind", "up", "surface_velocity"):
            v = getattr(self, name)
            if v is None:
                continue
            if len(v) != 3 or not all(isinstance(c, int | float) and math.isfinite(c) for c in v):
                raise SettingsError(f"{_flag(name)} must be three finite numbers X,Y,Z, got {v!r}")
        if self.wind is not None and math.hypot(*self.wind) > 60.0:
            raise SettingsError(
                f"--wind of {math.hypot(*self.wind):.1f} m/s is beyond a hurricane (max 60 m/s)"
            )
        if self.up is not None and self.pitch is not None:
            raise SettingsError("give either --up or --pitch, not both")
        if self.camera is not None and (self.up is not None or self.pitch is not None):
            raise SettingsError("--camera gives the camera's orientation: drop --up / --pitch")
        if self.up is not None and math.hypot(*self.up) == 0.0:
            raise SettingsError("--up must be a non-zero vector")
        for name in ("input", "depth", "output"):
            if not getattr(self, name):
                raise SettingsError(f"{_flag(name)} is required")

    # ------------------------------------------------------------------ helpers
    def replace(self, **changes) -> RenderJob:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every setting (tuples as lists), for job files and manifests."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<job>") -> RenderJob:
        """Build from a job-file mapping; unknown keys and wrong types are errors naming ``source``."""
        known = {f.name: f for f in fields(cls)}
        kwargs = {}
        for key, value in data.items():
            name = key.replace("-", "_")
            if name == "no_streaks":
                name, value = "streaks", not value
            elif name == "no_splashes":
                name, value = "splashes", not value
            if name not in known:
                import difflib

                near = difflib.get_close_matches(name, list(known), n=1)
                hint = f" (did you mean '{near[0]}'?)" if near else ""
                raise SettingsError(f"{source}: unknown key '{key}'{hint}")
            kwargs[name] = _coerce(name, value, known[name].type, source)
        for required in ("input", "depth", "output"):
            if required not in kwargs:
                raise SettingsError(f"{source}: missing required key '{required}'")
        return cls(**kwargs)

    def pixel_hash(self) -> str:
        """Hash of every setting that changes pixels, and of the contents of every input file:
        plate, depth, mask, env, drips, the material map with the material files and presets
        it names, the rain preset (``compositor._inputhash``; cached by size and mtime, and
        independent of where the files are)."""
        from ._inputhash import job_input_digests

        d = {k: v for k, v in self.to_dict().items() if k not in _NON_PIXEL_FIELDS}
        d.update(job_input_digests(self))
        blob = json.dumps(d, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _coerce(name: str, value: Any, annotation: str, source: str) -> Any:
    """Check a job-file value against the field's annotation (given as a string)."""
    ann = str(annotation)
    where = f"{source}: key '{name}'"
    if value is None:
        return None
    if "Pair" in ann:
        if isinstance(value, str):
            try:
                value = [float(v) for v in value.split(",")]
            except ValueError:
                raise SettingsError(f"{where} must be two numbers, got {value!r}") from None
        if not isinstance(value, list | tuple) or len(value) != 2:
            raise SettingsError(f"{where} must be two numbers [a, b], got {value!r}")
        try:
            return tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise SettingsError(f"{where} must be two numbers, got {value!r}") from None
    if "Vec3" in ann:
        if isinstance(value, str):
            try:
                value = [float(v) for v in value.split(",")]
            except ValueError:
                raise SettingsError(f"{where} must be three numbers, got {value!r}") from None
        if not isinstance(value, list | tuple) or len(value) != 3:
            raise SettingsError(f"{where} must be three numbers [x, y, z], got {value!r}")
        try:
            return tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise SettingsError(f"{where} must be three numbers, got {value!r}") from None
    if ann.startswith("bool"):
        if not isinstance(value, bool):
            raise SettingsError(f"{where} must be true or false, got {value!r}")
        return value
    if ann.startswith("int"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise SettingsError(f"{where} must be an integer, got {value!r}")
        return value
    if ann.startswith("float"):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SettingsError(f"{where} must be a number, got {value!r}")
        return float(value)
    if ann.startswith("str"):
        if isinstance(value, int) and not isinstance(value, bool) and name == "frames":
            return str(value)
        if not isinstance(value, str):
            raise SettingsError(f"{where} must be a string, got {value!r}")
        return value
    return value
