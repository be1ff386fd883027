"""The main job: inputs in, rain composited, outputs out (DESIGN §1, §8, §9).

``Scene`` loads and checks every input once; ``FrameRenderer`` owns the per-process
state (one GL context, the drop field, the streak appearance, the splash simulator) and
renders any frame number alone — frame k is a pure function of (inputs, settings, seed,
k); ``run_job`` streams frames from the source through the renderer into the sinks.

Time: frame number k is exposed from ``t_open = k / fps`` for ``exposure_s`` seconds, so
the same frame number gets the same rain in every chunk of a farm job.
"""

from __future__ import annotations

import os
import signal
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._resources import presets_dir
from ._tomlfile import read_toml
from .errors import InputError, RainifyError, RainifyWarning, SettingsError
from .scene.camera import Intrinsics, normalise_up, up_from_pitch
from .scene.geometry import SceneGeometry, build_scene_geometry
from .scene.materials import MaterialMap, default_material_map, load_material_map
from .settings import RenderJob

#: Rain rate used when neither --rain nor --rain-rate is given [mm/h] ("moderate").
DEFAULT_RAIN_RATE_MM_H = 10.0


@dataclass(frozen=True)
class RainPreset:
    """A named rain (presets/rain/*.toml)."""

    name: str
    description: str
    rain_rate_mm_h: float
    wind_m_s: tuple[float, float, float]


def list_rain_presets() -> list[RainPreset]:
    """Every shipped rain preset, sorted by rate."""
    out = [load_rain_preset(p.stem) for p in sorted(presets_dir("rain").glob("*.toml"))]
    return sorted(out, key=lambda p: p.rain_rate_mm_h)


def load_rain_preset(name: str) -> RainPreset:
    """A rain preset by name (``drizzle``, ``moderate``, ``heavy``, ``downpour``, ``storm``) or path."""
    path = Path(name) if name.endswith(".toml") else presets_dir("rain") / f"{name}.toml"
    if not path.is_file():
        import difflib

        names = [p.stem for p in presets_dir("rain").glob("*.toml")]
        near = difflib.get_close_matches(name, names, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else f"; known: {', '.join(sorted(names))}"
        raise SettingsError(f"--rain: unknown rain preset '{name}'{hint}")
    data = read_toml(path, "rain preset")
    try:
        wind = tuple(float(v) for v in data.get("wind_m_s", (0.0, 0.0, 0.0)))
        return RainPreset(
            data.get("name", path.stem), data.get("description", ""), float(data["rain_rate_mm_h"]), wind
        )  # type: ignore[arg-type]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"is not a valid rain preset ({exc})") from None


#: Streaks drawn per pixel of the frame when --max-drops is not given. On software GL the
#: streak pass costs about linearly in the instance count; the drop field's thinning keeps
#: the expected coverage whatever the budget, so the budget only trades noise in the far,
#: faint rain for speed. 0.05/px gives ~100k streaks at 1080p.
STREAKS_PER_PIXEL = 0.05


#: Projected droplet radius [px] from which every splash is drawn (compositor.impacts LOD:
#: smaller splashes are kept with probability (r/r_min)^2 and weight 1/p, energy-preserving).
#: Rain splash droplets (median radius 0.1 mm) are ~0.03 px at 5 m in 1080p; at 0.2 px about
#: 0.05 droplets per pixel are drawn at 25 mm/h on the sample street, whatever the resolution.
SPLASH_LOD_MIN_RADIUS_PX = 0.2


#: Splashes drawn per frame and megapixel when --max-splashes is not given, and the least
#: budget. The level of detail keeps ~90 splashes per megapixel and frame on the sample street
#: at 25 mm/h with SPLASH_LOD_MIN_RADIUS_PX (their drawing is most of a frame's cost on
#: software GL); with the budget, heavier rain thins its far splashes more instead of costing
#: in proportion to the rain rate (energy-preserving either way, see compositor.impacts).
SPLASHES_PER_MEGAPIXEL = 50
MIN_SPLASH_BUDGET = 100


def splash_budget(intrinsics: Intrinsics) -> int:
    """Default splash budget per frame for an image of this size."""
    return max(MIN_SPLASH_BUDGET, int(SPLASHES_PER_MEGAPIXEL * intrinsics.width * intrinsics.height / 1e6))


def streak_budget(intrinsics: Intrinsics) -> int:
    """Default number of streaks per frame for an image of this size."""
    return max(5_000, int(STREAKS_PER_PIXEL * intrinsics.width * intrinsics.height))


def exposure_seconds(job: RenderJob, fps: float) -> float:
    """Exposure time: ``--exposure`` or shutter angle / 360 / fps (DESIGN §7)."""
    if job.exposure is not None:
        return float(job.exposure)
    return float(job.shutter) / 360.0 / float(fps)


def rain_parameters(job: RenderJob) -> tuple[float, np.ndarray]:
    """(rain rate [mm/h], wind [m/s]) from the preset and explicit flags (flags win)."""
    preset = load_rain_preset(job.rain) if job.rain else None
    rate = (
        job.rain_rate
        if job.rain_rate is not None
        else (preset.rain_rate_mm_h if preset else DEFAULT_RAIN_RATE_MM_H)
    )
    wind = job.wind if job.wind is not None else (preset.wind_m_s if preset else (0.0, 0.0, 0.0))
    return float(rate), np.asarray(wind, np.float64)


def up_vector(job: RenderJob) -> np.ndarray:
    """World up in camera coordinates from ``--up`` or ``--pitch`` (default level camera)."""
    if job.up is not None:
        return normalise_up(job.up)
    if job.pitch is not None:
        return up_from_pitch(job.pitch)
    return np.array([0.0, -1.0, 0.0])


@dataclass
class Scene:
    """Every input of a job, opened and checked (DESIGN §1).

    Attributes
    ----------
    job : RenderJob
    source : compositor.io.FrameSource
    depth : compositor.io.DepthSource
    labels : (H, W) int32 ndarray or None
    material_map : MaterialMap
    intrinsics : Intrinsics
    up_cam : (3,) ndarray
    envmap : compositor.optics.envmap.EnvironmentMap
    frame_numbers : list[int]
        Output number of every input frame.
    notices : list[str]
        Warnings about the inputs (e.g. holes in the depth), issued as RainifyWarning when
        rendering starts, so that a job that fails on a later check prints only its error.
    """

    job: RenderJob
    source: object
    depth: object
    labels: np.ndarray | None
    material_map: MaterialMap
    intrinsics: Intrinsics
    up_cam: np.ndarray
    envmap: object
    frame_numbers: list[int]
    notices: list[str] = field(default_factory=list)
    _geometry_cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def load(cls, job: RenderJob) -> Scene:
        """Open and validate every input of ``job``; raises RainifyError with one clear line."""
        from . import io

        source = io.open_source(job.input, transfer=job.transfer)
        w, h = source.width, source.height
        if job.focal_px is not None:
            intrinsics = Intrinsics.from_focal(w, h, job.focal_px)
        else:
            intrinsics = Intrinsics.from_fov(w, h, job.fov)
        up = up_vector(job)
        depth = io.read_depth(
            job.depth,
            channel=job.depth_channel,
            scale=job.depth_scale,
            kind=job.depth_kind,
            intrinsics=intrinsics,
            resize_to=(w, h) if job.resize_depth else None,
        )
        notices = []
        holes = float(depth.hole_fraction(0))
        if holes > 0.0:
            notices.append(
                f"{job.depth}: {100 * holes:.1f} % of the pixels have no surface (NaN, inf or <= 0):"
                " no splashes and no occlusion there"
            )
        if (depth.width, depth.height) != (w, h):
            if not job.resize_depth:
                raise InputError(
                    job.depth,
                    f"is {depth.width}x{depth.height} but the video is {w}x{h} "
                    "(pass --resize-depth to resample it)",
                )
        labels = None
        material_map: MaterialMap
        if job.mask is not None:
            if job.materials is not None:
                material_map = load_material_map(job.materials)
            labels = _read_labels(job.mask, job.materials and material_map)
            if labels.shape != (h, w):
                raise InputError(job.mask, f"is {labels.shape[1]}x{labels.shape[0]} but the video is {w}x{h}")
            if job.materials is None:
                material_map = default_material_map(labels)
            material_map.check_labels(labels, job.mask)
        else:
            material_map = MaterialMap({}, source="<no mask>")
        if job.env is not None:
            envmap = io.read_envmap(job.env, up)
        else:
            first = source.read(0)
            envmap = io.estimate_envmap(first, intrinsics, up)
        numbers = (
            list(source.frame_numbers)
            if source.frame_numbers
            else [job.start_frame + i for i in range(source.n_frames)]
        )
        return cls(job, source, depth, labels, material_map, intrinsics, up, envmap, numbers, notices)

    @property
    def fps(self) -> float:
        return float(self.source.fps)

    def index_of(self, frame_number: int) -> int:
        try:
            return self.frame_numbers.index(frame_number)
        except ValueError:
            raise SettingsError(
                f"frame {frame_number} is outside the input's frames "
                f"{self.frame_numbers[0]}-{self.frame_numbers[-1]}"
            ) from None

    def geometry(self, index: int) -> SceneGeometry:
        """Scene geometry for input frame ``index`` (cached; a static depth is built once)."""
        depth = self.depth.for_index(index)
        key = id(depth)
        if key not in self._geometry_cache:
            self._geometry_cache.clear()
            materials = self.material_map.materials
            labels = self.labels
            if labels is None:
                labels = np.full(depth.shape, -1, np.int32)
            geometry = build_scene_geometry(
                depth,
                self.intrinsics,
                self.up_cam,
                labels=labels,
                materials=materials,
                surface_velocity_m_s=self._velocities(),
            )
            self._geometry_cache[key] = (depth, geometry)
        return self._geometry_cache[key][1]

    def _velocities(self) -> dict[int, np.ndarray]:
        vel = dict(self.material_map.velocities_m_s)
        if self.job.surface_velocity is not None:
            for label in self.material_map.materials:
                vel.setdefault(label, np.asarray(self.job.surface_velocity, np.float64))
        return vel


def _read_labels(mask_path: str, material_map: MaterialMap | None) -> np.ndarray:
    from . import io

    if material_map is not None and material_map.colors:
        return material_map.labels_from_rgb(io.read_mask_rgb(mask_path), mask_path)
    return io.read_mask_labels(mask_path)


@dataclass
class RenderedFrame:
    """One rendered frame.

    Attributes
    ----------
    number : int
        Output frame number.
    beauty : (H, W, 3) float32
        Scene-linear composite.
    layers : dict[str, (H, W, 4) float32]
        Premultiplied passes: ``"rain"`` (streaks and the rain fog) and ``"splash"``
        (droplets and crowns); empty when rendered with ``layers=False``.
    particles : object or None
        The splash stage's particle table for this frame (for --export-particles).
    """

    number: int
    beauty: np.ndarray
    layers: dict[str, np.ndarray]
    particles: object = None


@dataclass
class FrameInputs:
    """What :meth:`FrameRenderer.prepare` computes for one frame, before any GL.

    Attributes
    ----------
    frame_number : int
    streaks : StreakBatch or None
        The drops of the exposure (None without streaks).
    droplets : DropletBatch or None
        Splash droplets at the sub-frame times (None without splashes).
    crowns : tuple or None
        ``(vertices, radiance, alpha)`` of the crown sheets.
    particles : object or None
        The frame's particle table (for --export-particles).
    """

    frame_number: int
    streaks: object
    droplets: object
    crowns: object
    particles: object = None


class FrameRenderer:
    """Per-process rendering state for one scene; ``render(k)`` renders frame number k alone."""

    def __init__(self, scene: Scene):
        from .gl import Renderer

        self.scene = scene
        job = scene.job
        self.rain_rate_mm_h, self.wind_m_s = rain_parameters(job)
        self.exposure_s = exposure_seconds(job, scene.fps)
        self.renderer = Renderer(scene.intrinsics)
        if job.defocus:
            from .gl._lens import ThinLens

            k = scene.intrinsics
            self.renderer.set_lens(
                ThinLens.from_camera(k.fx, k.width, job.focus_m, job.f_number, job.sensor_width_mm)
            )
        self.fall_dir_cam = self._fall_direction()
        self._field = None
        self._appearance = None
        self._fog_radiance = None
        # (depth map, its fog): the map itself is held, so the key cannot be a reused id
        self._fog_cache: tuple[np.ndarray, np.ndarray] | None = None
        self._fog_gpu: tuple[np.ndarray, object] | None = None
        self._depth_uploaded: np.ndarray | None = None
        self._splash = None
        self._splash_geometry = None
        if job.streaks and self.rain_rate_mm_h > 0:
            from .rain.appearance import build_streak_appearance, view_azimuths_deg
            from .rain.field import DropField

            self._field = DropField(
                scene.intrinsics,
                scene.up_cam,
                self.rain_rate_mm_h,
                seed=job.seed,
                wind_m_s=tuple(self.wind_m_s),
                near_m=job.near,
                far_m=job.far,
                max_drops=job.max_drops or streak_budget(scene.intrinsics),
            )
            # streaks lit per view direction: the database spans the azimuths of the image's rays
            k = scene.intrinsics
            border_px = [(x, y) for x in (0, k.width / 2, k.width) for y in (0, k.height / 2, k.height)]
            border_rays = [((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0) for x, y in border_px]
            self._appearance = build_streak_appearance(
                scene.envmap,
                self.fall_dir_cam,
                self.exposure_s,
                cache_dir=_cache_dir(),
                azimuths_deg=view_azimuths_deg(np.array(border_rays), self.fall_dir_cam),
            )
            self.renderer.set_streak_textures(self._appearance.textures)
            if job.fog:
                from .rain.fog import fog_radiance

                self._fog_radiance = fog_radiance(self._appearance).astype(np.float32)
        self._crown_radiance_rgb = None
        if job.splashes and scene.labels is not None and self.rain_rate_mm_h > 0:
            from .gl.renderer import sprite_mean_radiance
            from .optics import sphere_sprite

            sprite = sphere_sprite(scene.envmap)
            self.renderer.set_droplet_sprite(sprite)
            # a crown's water sheet transmits and reflects the environment as a droplet does:
            # its radiance is the droplet sprite's coverage-weighted mean (issue 15 §2)
            self._crown_radiance_rgb = sprite_mean_radiance(sprite)

    def _fall_direction(self) -> np.ndarray:
        from .rain.drops import terminal_speed_m_s

        # the typical drop (2 mm) sets the mean fall direction used to orient the streak database
        v = -self.scene.up_cam * float(terminal_speed_m_s(2.0)) + self.wind_m_s
        return v / np.linalg.norm(v)

    def _splash_simulator(self, index: int):
        from .impacts import SplashSettings, SplashSimulator, load_drips

        geometry = self.scene.geometry(index)
        if self._splash is None or self._splash_geometry is not geometry:
            job = self.scene.job
            drips = load_drips(job.drips) if job.drips else ()
            self._splash = SplashSimulator(
                geometry,
                self.rain_rate_mm_h,
                self.scene.fps,
                self.exposure_s,
                seed=job.seed,
                wind_m_s=self.wind_m_s,
                settings=SplashSettings(
                    density_scale=job.splash_density,
                    lod_min_radius_px=SPLASH_LOD_MIN_RADIUS_PX,
                    max_splashes_per_frame=job.max_splashes or splash_budget(self.scene.intrinsics),
                ),
                drips=drips,
                crown_radiance_rgb=self._crown_radiance_rgb,
            )
            self._splash_geometry = geometry
        return self._splash

    def prepare(self, frame_number: int) -> FrameInputs:
        """The CPU work of frame ``frame_number``: streak geometry, splash droplets and crowns.

        No GL and no state the GL side uses, so :func:`render` runs it for the next frame on a
        worker thread while this one is drawn, composited and encoded (numpy releases the GIL
        in its array loops). Deterministic: the same frame gives the same inputs in any order.
        """
        scene = self.scene
        streaks = None
        if self._field is not None:
            streaks = self._field.batch(frame_number / scene.fps, self.exposure_s, self._appearance)
        droplets = crowns = particles = None
        if scene.job.splashes and scene.labels is not None and self.rain_rate_mm_h > 0:
            sim = self._splash_simulator(scene.index_of(frame_number))
            droplets, particles = sim.droplets_for_exposure(frame_number)
            crowns = sim.crowns_for_exposure(frame_number)
        return FrameInputs(frame_number, streaks, droplets, crowns, particles)

    def render(
        self,
        frame_number: int,
        background_linear: np.ndarray,
        inputs: FrameInputs | None = None,
        *,
        layers: bool = True,
    ) -> RenderedFrame:
        """Render frame ``frame_number`` over ``background_linear`` (H, W, 3) scene-linear.

        ``inputs`` is :meth:`prepare`'s result for this frame (computed here when None).
        With ``layers=False`` the rain and splash passes stay on the GL side and only the
        beauty is read back (``RenderedFrame.layers`` is empty): the same beauty, to float32
        rounding, for less memory and time.
        """
        inputs, depth = self._begin(frame_number, inputs)
        if not layers:
            beauty = self.renderer.composite(background_linear, self._gpu_passes(inputs, depth))
            return RenderedFrame(frame_number, beauty, {}, inputs.particles)
        h, w = depth.shape
        passes: dict[str, np.ndarray] = {}
        if inputs.streaks is not None:
            passes["rain"] = self.renderer.render_streaks(inputs.streaks)
            if self._fog_radiance is not None:
                passes["rain"] = self._with_fog(passes["rain"], depth)
        else:
            passes["rain"] = np.zeros((h, w, 4), np.float32)
        if inputs.droplets is not None:
            # each droplet's exposure is a continuous path: capsules, and the sub-pixel ones
            # (nearly all of a street's) deposited along their path as point energies; crowns
            # are drawn into the same layer
            passes["splash"] = self.renderer.render_droplets(
                inputs.droplets,
                mode="analytic",
                merge_subpixel=True,
                sheets=self._crown_sheets(inputs),
            )
        else:
            passes["splash"] = np.zeros((h, w, 4), np.float32)
        beauty = self.renderer.composite(background_linear, [passes["rain"], passes["splash"]])
        return RenderedFrame(frame_number, beauty, passes, inputs.particles)

    @staticmethod
    def _crown_sheets(inputs: FrameInputs):
        vertices, radiance, alpha = inputs.crowns
        return (vertices, radiance, alpha) if len(vertices) else None

    def render_codes(
        self,
        frame_number: int,
        background_codes: np.ndarray,
        inputs: FrameInputs | None = None,
        *,
        transfer: str,
        dtype=np.uint8,
    ) -> np.ndarray:
        """Frame ``frame_number`` over a plate given as its integer code values, as codes.

        The passes stay on the GL side and one shader pass decodes the plate, composites in
        linear light and encodes (``Renderer.composite_encoded``): the beauty of
        :meth:`render`, encoded, to a code value at rounding boundaries. A plate of another
        bit depth than ``dtype`` goes through :meth:`render` and ``encode_integers``.

        Parameters
        ----------
        frame_number : int
        background_codes : (H, W, 3) uint8 or uint16 ndarray
            The plate's ``transfer``-encoded RGB codes.
        inputs : FrameInputs, optional
        transfer : {"srgb", "rec709", "linear"}
        dtype : uint8 or uint16
            Code values of the result.

        Returns
        -------
        (H, W, 3) ndarray of ``dtype``
        """
        from .io._transfer import decode_integers, encode_integers

        if np.asarray(background_codes).dtype != np.dtype(dtype):
            linear = decode_integers(background_codes, transfer)
            beauty = self.render(frame_number, linear, inputs, layers=False).beauty
            return encode_integers(beauty, transfer, dtype)
        inputs, depth = self._begin(frame_number, inputs)
        return self.renderer.composite_encoded(background_codes, self._gpu_passes(inputs, depth), transfer)

    def _begin(self, frame_number: int, inputs: FrameInputs | None):
        """This frame's inputs (prepared here when None) and depth map, uploaded if new."""
        if inputs is None:
            inputs = self.prepare(frame_number)
        if inputs.frame_number != frame_number:
            raise ValueError(f"inputs of frame {inputs.frame_number} given for frame {frame_number}")
        depth = self.scene.depth.for_index(self.scene.index_of(frame_number))
        if depth is not self._depth_uploaded:  # a static camera's one depth map: uploaded once
            self.renderer.set_scene_depth(depth)
            self._depth_uploaded = depth
        return inputs, depth

    def _gpu_passes(self, inputs: FrameInputs, depth) -> list:
        """The passes of :meth:`render` left on the GL side, front first: [rain, fog, splash]
        over the background equals [rain over fog, splash] ("over" is associative)."""
        parts = []
        if inputs.streaks is not None:
            parts.append(self.renderer.render_streaks(inputs.streaks, keep_on_gpu=True))
            if self._fog_radiance is not None:
                parts.append(self._fog_on_gpu(depth))
        if inputs.droplets is not None:
            parts.append(
                self.renderer.render_droplets(
                    inputs.droplets,
                    mode="analytic",  # continuous motion blur (issue 15): capsules, paths
                    merge_subpixel=True,
                    sheets=self._crown_sheets(inputs),
                    keep_on_gpu=True,
                )
            )
        return parts

    def _fog_on_gpu(self, depth: np.ndarray):
        """The rain-fog layer of ``depth`` as a GpuLayer, uploaded once per depth map."""
        if self._fog_gpu is None or self._fog_gpu[0] is not depth:
            self._fog_gpu = (depth, self.renderer.upload_layer("fog", self._fog_layer(depth)))
        return self._fog_gpu[1]

    def _fog_layer(self, depth: np.ndarray) -> np.ndarray:
        """(H, W, 4) premultiplied fog of the drops beyond --far (DESIGN §7)."""
        from .rain.fog import rain_fog_transmittance

        t = rain_fog_transmittance(depth, self.rain_rate_mm_h, self.scene.job.far).astype(np.float32)
        fog = np.empty(depth.shape + (4,), np.float32)
        fog[..., :3] = self._fog_radiance * (1.0 - t)[..., None]
        fog[..., 3] = 1.0 - t
        return fog

    def _with_fog(self, streaks: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Streaks over the rain fog of the drops beyond --far (premultiplied, DESIGN §7)."""
        if self._fog_cache is None or self._fog_cache[0] is not depth:
            self._fog_cache = (depth, self._fog_layer(depth))
        fog = self._fog_cache[1]
        # in place, a channel at a time: no full-frame RGBA temporaries
        behind = 1.0 - np.clip(streaks[..., 3], 0.0, 1.0)
        for c in range(4):
            streaks[..., c] += behind * fog[..., c]
        return streaks

    def release(self) -> None:
        self.renderer.release()


def _cache_dir() -> Path:
    base = os.environ.get("RAINIFY_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "rainify"
    )
    return Path(base)


def render(
    job_or_scene: RenderJob | Scene, frames: Sequence[int] | None = None, *, layers: bool = True
) -> Iterator[RenderedFrame]:
    """Render frames one at a time (streaming), yielding :class:`RenderedFrame`.

    While a frame is drawn and handed to the caller, a worker thread prepares the next one
    (:meth:`FrameRenderer.prepare`); the frames are the same as rendered one by one.

    Parameters
    ----------
    job_or_scene : RenderJob or Scene
    frames : sequence of int, optional
        Output frame numbers; default all (or ``job.frames``).
    layers : bool
        Read the rain and splash passes back into ``RenderedFrame.layers``; False leaves
        them on the GL side and yields the beauty only (the same, to float32 rounding),
        as ``run_job`` does unless the passes are written (``--aov``).
    """
    scene = job_or_scene if isinstance(job_or_scene, Scene) else Scene.load(job_or_scene)
    numbers = _select_frames(scene, frames)
    _warn_notices(scene, stacklevel=3)
    yield from _stream(
        scene,
        numbers,
        scene.source.iter_frames,
        lambda r, k, bg, inputs: r.render(k, bg, inputs, layers=layers),
    )


def _warn_notices(scene: Scene, stacklevel: int) -> None:
    """The scene's notices (e.g. depth holes) as RainifyWarnings, once per render."""
    for notice in scene.notices:
        warnings.warn(RainifyWarning(notice), stacklevel=stacklevel)


def _stream(scene: Scene, numbers: list[int], read, draw) -> Iterator:
    """``draw(renderer, number, plate, inputs)`` for each frame, plates from ``read(indices)``.

    One worker thread prepares frame i + 1 (numpy: streak geometry, splash simulation) while
    this thread draws, composites and hands frame i to the caller (GL, encoding).
    """
    renderer = FrameRenderer(scene)
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rainify-prepare")
    try:
        indices = [scene.index_of(k) for k in numbers]
        pending = pool.submit(renderer.prepare, numbers[0]) if numbers else None
        frames = zip(read(indices), numbers, strict=True)
        for i, ((_index, background), number) in enumerate(frames):
            inputs = pending.result()
            pending = pool.submit(renderer.prepare, numbers[i + 1]) if i + 1 < len(numbers) else None
            result = draw(renderer, number, background, inputs)
            del background, inputs  # neither is held while the caller has the frame
            yield result
            del result  # nor the frame while the next one is rendered
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        renderer.release()


def _select_frames(scene: Scene, frames: Sequence[int] | None) -> list[int]:
    if frames is None and scene.job.frames:
        from .farm.framespec import parse_frame_spec

        try:
            frames = parse_frame_spec(scene.job.frames)
        except SettingsError as exc:
            raise SettingsError(f"--frames: {exc}") from None
    if frames is None:
        return list(scene.frame_numbers)
    available = set(scene.frame_numbers)
    outside = [k for k in frames if k not in available]
    if outside:
        raise SettingsError(
            f"--frames: frame {outside[0]} is outside the input's frames "
            f"{scene.frame_numbers[0]}-{scene.frame_numbers[-1]}"
        )
    return list(frames)


@dataclass
class JobResult:
    """What ``run_job`` did."""

    frames_written: list[int] = field(default_factory=list)
    frames_skipped: list[int] = field(default_factory=list)
    output: str = ""


def _is_sequence(path: str) -> bool:
    from .io import is_pattern

    return is_pattern(path)


def _frame_path(pattern: str, number: int) -> str:
    from .io import parse_pattern

    return parse_pattern(pattern).format(number)


def run_job(
    job: RenderJob, *, frames: Sequence[int] | None = None, progress: bool | None = None
) -> JobResult:
    """Render ``job`` in this process and write its outputs (DESIGN §9).

    Sequences are written frame by frame, atomically, and frames already written for the same
    pixel settings are skipped; a video is written to a temporary file renamed into place at
    the end (removed if the job fails or is interrupted). Inputs are never overwritten.
    """
    from . import io
    from .farm.manifest import FrameManifest

    _refuse_overwriting_inputs(job)
    scene = Scene.load(job)
    numbers = _select_frames(scene, frames)
    show = job.progress if progress is None else progress
    result = JobResult(output=job.output)
    settings_hash = job.pixel_hash()
    sequence_out = _is_sequence(job.output)
    manifest = FrameManifest(job.output) if sequence_out else None
    aov_manifest = FrameManifest(job.aov) if job.aov else None
    todo = []
    for k in numbers:
        done = manifest is not None and manifest.is_done(k, settings_hash, [_frame_path(job.output, k)])
        if done and aov_manifest is not None:
            done = aov_manifest.is_done(k, settings_hash, [_frame_path(job.aov, k)])
        (result.frames_skipped if done else todo).append(k)
    if not todo:
        return result
    sink = io.open_sink(
        job.output,
        width=scene.source.width,
        height=scene.source.height,
        fps=scene.source.fps_fraction,
        codec=job.codec,
        crf=job.crf,
        audio_from=job.input if not sequence_out and scene.source.has_audio else None,
        transfer=scene.source.transfer if scene.source.transfer != "linear" else "srgb",
        protect=_inputs(job),
    )
    for extra in (job.aov, job.export_particles):
        folder = os.path.dirname(os.path.abspath(extra)) if extra else None
        if folder and not os.path.isdir(folder):
            try:
                os.makedirs(folder, exist_ok=True)
            except OSError as exc:
                sink.abort()
                raise InputError(extra, f"cannot create its folder ({exc.strerror})") from None
    particle_tables = []
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="frame", desc="rainify", leave=False, dynamic_ncols=True)
    previous = signal.getsignal(signal.SIGINT)
    try:
        signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
        for frame in _job_frames(scene, todo, job, sink):
            if frame.beauty is None:
                sink.write_codes(frame.codes, frame.number)
            else:
                sink.write(frame.beauty, frame.number)
            if job.aov:
                io.write_exr_layers(
                    _frame_path(job.aov, frame.number),
                    {"beauty": frame.beauty, "rain": frame.layers["rain"], "splash": frame.layers["splash"]},
                )
                aov_manifest.mark_done(frame.number, settings_hash, [_frame_path(job.aov, frame.number)])
            if manifest is not None:
                manifest.mark_done(frame.number, settings_hash, [_frame_path(job.output, frame.number)])
            if job.export_particles and frame.particles is not None:
                particle_tables.append(frame.particles)
            result.frames_written.append(frame.number)
            del frame  # not held while the next frame is rendered (its layers are 100 MB at 1080p)
            if bar is not None:
                bar.update(1)
        sink.close()
        if job.export_particles:
            from .impacts import write_particles

            write_particles(job.export_particles, particle_tables)
    except BaseException:
        sink.abort()
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
        if bar is not None:
            bar.close()
    return result


@dataclass
class _JobFrame:
    """A frame of ``run_job``: the beauty (with the passes when ``--aov`` writes them), or
    only the plate-encoded codes."""

    number: int
    beauty: np.ndarray | None
    layers: dict
    particles: object
    codes: np.ndarray | None = None


def _job_frames(scene: Scene, numbers: list[int], job: RenderJob, sink) -> Iterator[_JobFrame]:
    """The frames ``run_job`` writes. The passes are read back only when they are written
    (``--aov``). A video plate going into a video of the same transfer is composited from
    its code values to code values (``FrameRenderer.render_codes``): no float plate, no
    float beauty, one 8-bit read-back."""
    _warn_notices(scene, stacklevel=4)
    codes_out = (
        not job.aov
        and getattr(scene.source, "has_codes", False)
        and hasattr(sink, "write_codes")
        and getattr(sink, "transfer", None) == scene.source.transfer
    )
    if codes_out:
        transfer, dtype = scene.source.transfer, sink.code_dtype

        def draw_codes(renderer, number, codes, inputs):
            out = renderer.render_codes(number, codes, inputs, transfer=transfer, dtype=dtype)
            return _JobFrame(number, None, {}, inputs.particles, out)

        yield from _stream(scene, numbers, scene.source.iter_codes, draw_codes)
        return

    def draw_linear(renderer, number, background, inputs):
        f = renderer.render(number, background, inputs, layers=bool(job.aov))
        return _JobFrame(number, f.beauty, f.layers, f.particles)

    yield from _stream(scene, numbers, scene.source.iter_frames, draw_linear)


def _raise_keyboard_interrupt(signum, frame):  # noqa: ARG001 - signal handler signature
    raise KeyboardInterrupt


def _inputs(job: RenderJob) -> list[str]:
    return [p for p in (job.input, job.depth, job.mask, job.materials, job.env, job.drips) if p]


def _refuse_overwriting_inputs(job: RenderJob) -> None:
    outputs = [p for p in (job.output, job.aov, job.export_particles) if p]
    for out in outputs:
        for inp in _inputs(job):
            if os.path.abspath(out) == os.path.abspath(inp):
                raise SettingsError(f"{out}: the output path is also an input; refusing to overwrite it")


def render_preview(job: RenderJob, frame_number: int, output: str) -> None:
    """Render one frame to a still image (``--preview FRAME -o still.png``)."""
    from . import io

    _refuse_overwriting_inputs(job)
    scene = Scene.load(job)
    frame = next(render(scene, [frame_number]))
    transfer = "linear" if output.lower().endswith((".exr", ".hdr")) else "srgb"
    io.write_image(output, frame.beauty if transfer == "linear" else io.linear_to_srgb(frame.beauty))


__all__ = [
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
    "up_vector",
    "RainifyError",
]
