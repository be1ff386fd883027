"""The main job: inputs in, rain composited, outputs out (docs/design.md §1, §8, §9).

``Scene`` loads and checks every input once; ``FrameRenderer`` owns the per-process
state (one GL context, the drop field, the streak appearance, the splash simulator) and
renders any frame number alone — frame k is a pure function of (inputs, settings, seed,
k); ``run_job`` streams frames from the source through the renderer into the sinks.

Time: frame number k is exposed from ``t_open = k / fps`` for ``exposure_s`` seconds, so
the same frame number gets the same rain in every chunk of a farm job.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._resources import presets_dir
from ._signals import install_stop_handlers, restore_handlers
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
    """Exposure time: ``--exposure`` or shutter angle / 360 / fps (docs/design.md §7)."""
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
    """Every input of a job, opened and checked (docs/design.md §1).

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
    camera_track: object = None
    _geometry_cache: dict = field(default_factory=dict, repr=False)

    @property
    def camera_moves(self) -> bool:
        """True for a moving camera track (the rain is then world-locked)."""
        return self.camera_track is not None and not self.camera_track.is_static

    def shot_from_camera(self, frame: float) -> np.ndarray:
        """(4, 4) rigid transform from the camera at (fractional) ``frame`` to the shot frame.

        The shot frame is the camera frame of the track's first pose, fixed for the whole
        shot so that every chunk of a farm job sees the same drops.
        """
        track = self.camera_track
        if track is None:
            return np.eye(4)
        return np.linalg.inv(track.pose(float(track.frames[0]))) @ track.pose(float(frame))

    @classmethod
    def load(cls, job: RenderJob) -> Scene:
        """Open and validate every input of ``job``; raises RainifyError with one clear line."""
        from . import io

        source = io.open_source(job.input, transfer=job.transfer, colorspace=job.colorspace)
        w, h = source.width, source.height
        track = None
        if job.camera is not None:
            from .scene.tracks import read_camera_track

            track = read_camera_track(job.camera, units_per_metre=job.units_per_metre, image_size=(w, h))
        if job.focal_px is not None:
            intrinsics = Intrinsics.from_focal(w, h, job.focal_px)
        elif track is not None and track.focal_px is not None:
            focal = track.focal_px
            # 0.1 %: a matchmove's printed field of view; a real zoom changes it by far more
            if np.ptp(focal) > 1e-3 * focal.mean():
                raise InputError(
                    job.camera,
                    f"the focal length changes ({focal.min():.1f}-{focal.max():.1f} px): "
                    "zooming cameras are not supported; pass --focal-px to use one value",
                )
            intrinsics = Intrinsics.from_focal(w, h, float(focal[0]))
        else:
            intrinsics = Intrinsics.from_fov(w, h, job.fov)
        # with a track: world up in the camera frame of the track's first pose, the shot frame
        # of a moving camera (the frame the drop field lives in; see compositor.rain.field)
        up = track.up_in_camera(float(track.frames[0])) if track is not None else up_vector(job)
        depth = io.read_depth(
            job.depth,
            channel=job.depth_channel,
            scale=job.depth_scale,
            kind=job.depth_kind,
            intrinsics=intrinsics,
            resize_to=(w, h) if job.resize_depth else None,
            holes=job.holes,
            depth_range=job.depth_range,
            shift_per_m=job.depth_shift,
            baseline_m=job.baseline_m,
        )
        notices = []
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
        # the sky is where the material map says so; every other hole is filled (issue 16)
        if labels is not None and material_map.sky_labels:
            depth.set_sky(material_map.sky_mask(labels), f"labels of material 'sky' in {job.materials}")
        notice = depth.notice(0)
        if notice:
            notices.append(notice)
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
        _check_exposure(job, float(source.fps))
        if track is not None:
            _check_track(job, track, depth, numbers, labels)
        return cls(
            job, source, depth, labels, material_map, intrinsics, up, envmap, numbers, notices,
            camera_track=track,
        )  # fmt: skip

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

    def check_depth_covers(self, numbers: Sequence[int]) -> None:
        """Refuse, before the first frame, output frames that a depth sequence has no frame for
        (``compositor.farm.framespec.check_depth_covers``: in the user's frame numbers)."""
        if getattr(self.depth, "is_static", True):
            return
        from .farm.framespec import check_depth_covers

        check_depth_covers(numbers, self.frame_numbers, int(self.depth.n_frames), self.job.depth)


#: Relative slack on "exposure <= frame interval": --exposure 0.0416667 at 24 fps is 1/24 s as typed.
_EXPOSURE_SLACK = 1e-6


def _check_exposure(job: RenderJob, fps: float) -> None:
    """Refuse an --exposure longer than the frame interval: frame k is exposed from k / fps,
    so a longer exposure would overlap the next frame's, which no camera does (at most
    --shutter 360, the whole interval)."""
    if job.exposure is None:
        return
    interval_s = 1.0 / fps
    if job.exposure > interval_s * (1.0 + _EXPOSURE_SLACK):
        raise SettingsError(
            f"--exposure {job.exposure:g} s is longer than a frame ({interval_s:.4g} s at {fps:g} fps); "
            f"use at most {interval_s:.4g} s (--shutter 360)"
        )


def _check_track(job: RenderJob, track, depth, numbers: list[int], labels) -> None:
    """A camera track must cover the input's frames; a moving one needs per-frame depth."""
    have = set(int(f) for f in track.frames)
    missing = [n for n in numbers if n not in have]
    if missing:
        raise InputError(
            job.camera,
            f"has no pose for {len(missing)} of the input's frames (first {missing[0]}; the track "
            f"covers {int(track.frames[0])}-{int(track.frames[-1])}); check --start-frame",
        )
    if track.is_static:
        return
    if depth.is_static:
        raise InputError(
            job.depth, "is one depth map but the camera moves (--camera): give a per-frame depth sequence"
        )
    if job.splashes and labels is not None:
        raise SettingsError(
            "--camera: splashes are not yet world-locked for a moving camera; "
            "add --no-splashes (the streaks and the rain fog are world-locked)"
        )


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
    splash_events : object or None
        The frame's splash events (``SplashEventTable``, for --export-splashes).
    """

    number: int
    beauty: np.ndarray
    layers: dict[str, np.ndarray]
    particles: object = None
    splash_events: object = None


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
    crowns : CrownBatch or None
        The crown sheets of the exposure (None without splashes).
    particles : object or None
        The frame's particle table (for --export-particles).
    splash_events : object or None
        The frame's splash events (for --export-splashes).
    """

    frame_number: int
    streaks: object
    droplets: object
    crowns: object
    particles: object = None
    splash_events: object = None


class FrameRenderer:
    """Per-process rendering state for one scene; ``render(k)`` renders frame number k alone."""

    def __init__(self, scene: Scene):
        from .gl import Renderer

        self.scene = scene
        job = scene.job
        self.rain_rate_mm_h, self.wind_m_s = rain_parameters(job)
        self.exposure_s = exposure_seconds(job, scene.fps)
        if scene.camera_track is not None:  # --wind is in the track's world frame
            world_from_shot = scene.camera_track.pose(float(scene.camera_track.frames[0]))
            self.wind_m_s = world_from_shot[:3, :3].T @ self.wind_m_s
        self.renderer = Renderer(scene.intrinsics)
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
            from .rain.appearance import build_streak_appearance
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
                shot_from_camera_m=self._shutter_poses() if scene.camera_moves else None,
            )
            self._appearance = build_streak_appearance(
                scene.envmap, self.fall_dir_cam, self.exposure_s, cache_dir=_cache_dir()
            )
            self.renderer.set_streak_textures(self._appearance.textures)
            if job.fog:
                from .rain.fog import fog_radiance

                self._fog_radiance = fog_radiance(self._appearance).astype(np.float32)
        if job.splashes and scene.labels is not None and self.rain_rate_mm_h > 0:
            from .optics import sphere_sprite

            self.renderer.set_droplet_sprite(sphere_sprite(scene.envmap))

    def _shutter_span_frames(self) -> float:
        return self.exposure_s * self.scene.fps

    def _shutter_poses(self) -> np.ndarray:
        """(2 F, 4, 4): the camera at shutter open and close of every input frame, in the shot frame.

        Every frame of the input, not only those rendered, so that the drop field (its slabs
        and boxes) is the same in every farm chunk.
        """
        span = self._shutter_span_frames()
        return np.stack(
            [self.scene.shot_from_camera(n + dt) for n in self.scene.frame_numbers for dt in (0.0, span)]
        )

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
                    lod=job.splash_lod,
                ),
                drips=drips,
                export_particles=bool(job.export_particles),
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
            moving = {}
            if scene.camera_moves:
                moving = dict(
                    camera_from_shot_open_m=np.linalg.inv(scene.shot_from_camera(frame_number)),
                    camera_from_shot_close_m=np.linalg.inv(
                        scene.shot_from_camera(frame_number + self._shutter_span_frames())
                    ),
                )
            streaks = self._field.batch(frame_number / scene.fps, self.exposure_s, self._appearance, **moving)
        droplets = crowns = particles = splash_events = None
        if scene.job.splashes and scene.labels is not None and self.rain_rate_mm_h > 0:
            sim = self._splash_simulator(scene.index_of(frame_number))
            droplets, particles = sim.droplets_for_exposure(frame_number)
            crowns = sim.crowns_for_exposure(frame_number)
            if scene.job.export_splashes:
                from .impacts import splash_event_table

                splash_events = splash_event_table(sim, frame_number)
        return FrameInputs(frame_number, streaks, droplets, crowns, particles, splash_events)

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
            return RenderedFrame(frame_number, beauty, {}, inputs.particles, inputs.splash_events)
        h, w = depth.shape
        passes: dict[str, np.ndarray] = {}
        if inputs.streaks is not None:
            passes["rain"] = self.renderer.render_streaks(inputs.streaks)
            if self._fog_radiance is not None:
                passes["rain"] = self._with_fog(passes["rain"], depth)
        else:
            passes["rain"] = np.zeros((h, w, 4), np.float32)
        if inputs.droplets is not None:
            # sub-pixel droplets (nearly all of a street's) are merged into point energies;
            # crowns are drawn into the same layer
            passes["splash"] = self.renderer.render_droplets(
                inputs.droplets,
                mode="subframes",
                merge_subpixel=True,
                sheets=self._crown_sheets(inputs),
            )
        else:
            passes["splash"] = np.zeros((h, w, 4), np.float32)
        beauty = self.renderer.composite(background_linear, [passes["rain"], passes["splash"]])
        return RenderedFrame(frame_number, beauty, passes, inputs.particles, inputs.splash_events)

    @staticmethod
    def _crown_sheets(inputs: FrameInputs):
        crowns = inputs.crowns
        return crowns.sheets() if crowns.n_triangles else None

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
                    mode="subframes",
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
        """(H, W, 4) premultiplied fog of the drops beyond --far (docs/design.md §7)."""
        from .rain.fog import rain_fog_transmittance

        t = rain_fog_transmittance(depth, self.rain_rate_mm_h, self.scene.job.far).astype(np.float32)
        fog = np.empty(depth.shape + (4,), np.float32)
        fog[..., :3] = self._fog_radiance * (1.0 - t)[..., None]
        fog[..., 3] = 1.0 - t
        return fog

    def _with_fog(self, streaks: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Streaks over the rain fog of the drops beyond --far (premultiplied, docs/design.md §7)."""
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


def _mean_radiance(envmap) -> np.ndarray:
    """Solid-angle-weighted mean radiance (3,) of an environment map."""
    w = envmap.solid_angle_weights()
    return (np.einsum("hw,hwc->c", w, envmap.latlong.astype(np.float64)) / w.sum()).astype(np.float32)


def _cache_dir() -> Path:
    from ._resources import user_cache_dir

    return user_cache_dir()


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
        scene.check_depth_covers(scene.frame_numbers)
        return list(scene.frame_numbers)
    available = set(scene.frame_numbers)
    outside = [k for k in frames if k not in available]
    if outside:
        raise SettingsError(
            f"--frames: frame {outside[0]} is outside the input's frames "
            f"{scene.frame_numbers[0]}-{scene.frame_numbers[-1]}"
        )
    scene.check_depth_covers(frames)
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
    """Render ``job`` in this process and write its outputs (docs/design.md §9).

    Sequences are written frame by frame, atomically, and frames already written for the same
    pixel settings are skipped; a video is written to a temporary file renamed into place at
    the end (removed if the job fails or is interrupted). Inputs are never overwritten.
    """
    from . import io
    from .farm.manifest import FrameManifest

    _refuse_overwriting_inputs(job)
    _check_exports(job)
    scene = Scene.load(job)
    numbers = _select_frames(scene, frames)
    show = job.progress if progress is None else progress
    result = JobResult(output=job.output)
    settings_hash = job.pixel_hash()
    sequence_out = _is_sequence(job.output)
    manifest = FrameManifest(job.output) if sequence_out else None
    aov_manifest = FrameManifest(job.aov) if job.aov else None
    export_manifests = [(p, FrameManifest(p)) for p in _export_paths(job) if _is_sequence(p)]
    todo = []
    for k in numbers:
        done = manifest is not None and manifest.is_done(k, settings_hash, [_frame_path(job.output, k)])
        if done and aov_manifest is not None:
            done = aov_manifest.is_done(k, settings_hash, [_frame_path(job.aov, k)])
        for pattern, export_manifest in export_manifests:
            done = done and export_manifest.is_done(k, settings_hash, [_frame_path(pattern, k)])
        (result.frames_skipped if done else todo).append(k)
    if not todo:
        return result
    audio_from = job.input if not sequence_out and scene.source.has_audio else None
    audio_span_s = _audio_span_s(scene, todo) if audio_from else None
    if audio_span_s == ():
        audio_from, audio_span_s = None, None
    _refuse_partial_single_file_exports(job, scene, todo)
    out_transfer, out_colorspace = _output_colour(job, scene)
    sink = io.open_sink(
        job.output,
        width=scene.source.width,
        height=scene.source.height,
        fps=scene.source.fps_fraction,
        codec=job.codec,
        crf=job.crf,
        audio_from=audio_from,
        audio_span_s=audio_span_s,
        transfer=out_transfer,
        protect=_inputs(job),
    )
    if out_colorspace is not None:
        from .io._colour import ColourManagedSink

        sink = ColourManagedSink(sink, out_colorspace)
    for extra in (job.aov, job.export_particles, job.export_splashes):
        folder = os.path.dirname(os.path.abspath(extra)) if extra else None
        if folder and not os.path.isdir(folder):
            try:
                os.makedirs(folder, exist_ok=True)
            except OSError as exc:
                sink.abort()
                raise InputError(extra, f"cannot create its folder ({exc.strerror})") from None
    exports = _open_exports(job, scene, sink)
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="frame", desc="rainify", leave=False, dynamic_ncols=True)
    previous = install_stop_handlers()  # SIGTERM and SIGHUP stop a render like Ctrl-C
    try:
        for frame in _job_frames(scene, todo, job, sink):
            if frame.beauty is None:
                sink.write_codes(frame.codes, frame.number)
            else:
                sink.write(frame.beauty, frame.number)
            if job.aov:
                from .io._aov import filled_depth, write_aov_exr

                write_aov_exr(
                    _frame_path(job.aov, frame.number),
                    frame.beauty,
                    frame.layers,
                    filled_depth(scene.depth.for_index(scene.index_of(frame.number))),
                    parts=job.aov_parts,
                    precision=job.aov_precision,
                    fps=scene.source.fps_fraction,
                )
                aov_manifest.mark_done(frame.number, settings_hash, [_frame_path(job.aov, frame.number)])
            if manifest is not None:
                manifest.mark_done(frame.number, settings_hash, [_frame_path(job.output, frame.number)])
            _write_exports(exports, frame, scene, settings_hash)
            result.frames_written.append(frame.number)
            del frame  # not held while the next frame is rendered (its layers are 100 MB at 1080p)
            if bar is not None:
                bar.update(1)
        sink.close()
        for export, _ in exports:
            export.close()
    except BaseException:
        sink.abort()
        for export, _ in exports:
            export.abort()
        raise
    finally:
        restore_handlers(previous)
        if bar is not None:
            bar.close()
    return result


def _audio_span_s(scene: Scene, numbers: list[int]):
    """The span of the input's audio that goes with ``numbers`` (``compositor.io.audio_span_s``)."""
    from .farm.framespec import format_frame_spec
    from .io import audio_span_s

    indices = [scene.index_of(k) for k in numbers]
    what = f"--frames {format_frame_spec(numbers)}"
    return audio_span_s(indices, scene.source.n_frames, scene.fps, scene.source.start_s, what)


@dataclass
class _JobFrame:
    """A frame of ``run_job``: the beauty (with the passes when ``--aov`` writes them), or
    only the plate-encoded codes."""

    number: int
    beauty: np.ndarray | None
    layers: dict
    particles: object
    codes: np.ndarray | None = None
    splash_events: object = None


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
            return _JobFrame(number, None, {}, inputs.particles, out, inputs.splash_events)

        yield from _stream(scene, numbers, scene.source.iter_codes, draw_codes)
        return

    def draw_linear(renderer, number, background, inputs):
        f = renderer.render(number, background, inputs, layers=bool(job.aov))
        return _JobFrame(number, f.beauty, f.layers, f.particles, splash_events=f.splash_events)

    yield from _stream(scene, numbers, scene.source.iter_frames, draw_linear)


def _output_colour(job: RenderJob, scene: Scene) -> tuple[str, str | None]:
    """(transfer of the sink, OCIO colour space to convert to first or None) of the output.

    The output's colour space is ``--output-colorspace``, else the plate's ``--colorspace``;
    without either, the plate's transfer (sRGB for a linear plate going to integer codes).
    """
    out = job.output_colorspace or job.colorspace
    if out is None:
        return (scene.source.transfer if scene.source.transfer != "linear" else "srgb"), None
    from .io._colour import fast_transfer

    flag = "--output-colorspace" if job.output_colorspace else "--colorspace"
    fast = fast_transfer(out, flag)
    return (fast, None) if fast is not None else ("linear", out)


def _export_paths(job: RenderJob) -> list[str]:
    return [p for p in (job.export_particles, job.export_splashes) if p]


def _check_exports(job: RenderJob) -> None:
    """Refuse an export path of the wrong type before anything is rendered (issue 18)."""
    from .impacts._export import check_export_path

    if job.export_particles:
        check_export_path(job.export_particles, "--export-particles")
    if job.export_splashes:
        check_export_path(job.export_splashes, "--export-splashes")


def _refuse_partial_single_file_exports(job: RenderJob, scene: Scene, todo: list[int]) -> None:
    """A single export file holds the whole shot: refuse it for a chunk or a resumed job, which
    would write only some of the frames over the file of the whole shot."""
    from .impacts._export import is_single_file

    missing = sorted(set(scene.frame_numbers) - set(todo))
    for flag, path in (
        ("--export-particles", job.export_particles),
        ("--export-splashes", job.export_splashes),
    ):
        if path and is_single_file(path) and missing:
            from .io._patterns import frame_set_text

            raise SettingsError(
                f"{flag} {path}: one file holds the whole shot, but this run renders only some of its "
                f"frames (not {frame_set_text(missing)}: a farm chunk or a resumed job); "
                "use a per-frame pattern such as p.####.ply or p.####.csv"
            )


def _open_exports(job: RenderJob, scene: Scene, sink) -> list:
    """(ExportSink, kind) of each export of the job; the video sink is aborted on a bad path."""
    from .impacts import ExportSink

    exports = []
    try:
        for path, kind in ((job.export_particles, "particles"), (job.export_splashes, "splashes")):
            if path:
                export = ExportSink(
                    path, kind, frame_space=job.particle_frame, up_cam=scene.up_cam, fps=scene.fps
                )
                exports.append((export, kind))
    except BaseException:
        sink.abort()
        for export, _ in exports:
            export.abort()
        raise
    return exports


def _write_exports(exports: list, frame, scene: Scene, settings_hash: str) -> None:
    """Write a rendered frame's particles / splash events (empty tables where there are none)."""
    from .farm.manifest import FrameManifest
    from .impacts import ParticleTable, SplashEventTable

    for export, kind in exports:
        if kind == "particles":
            table = frame.particles if frame.particles is not None else ParticleTable.empty(frame.number)
        else:
            table = frame.splash_events
            if table is None:
                table = SplashEventTable.empty(frame.number)
        export.write(table)
        path = export.frame_path(frame.number)
        if path is not None:
            FrameManifest(export.path).mark_done(frame.number, settings_hash, [path])


def _inputs(job: RenderJob) -> list[str]:
    return [p for p in (job.input, job.depth, job.mask, job.materials, job.env, job.drips) if p]


def _refuse_overwriting_inputs(job: RenderJob) -> None:
    outputs = [p for p in (job.output, job.aov, job.export_particles, job.export_splashes) if p]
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
    out_colorspace = job.output_colorspace or job.colorspace
    if out_colorspace is not None:  # the still in the output's (or the plate's) colour space
        from .io._colour import ColourProcessor, fast_transfer, resolve_colorspace, working_space
        from .io._transfer import encode

        flag = "--output-colorspace" if job.output_colorspace else "--colorspace"
        fast = fast_transfer(out_colorspace, flag)
        if fast is not None:
            io.write_image(output, encode(frame.beauty, fast))
        else:
            processor = ColourProcessor(working_space(), resolve_colorspace(out_colorspace, flag))
            io.write_image(output, processor(frame.beauty))
        return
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
