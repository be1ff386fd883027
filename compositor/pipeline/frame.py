"""One frame: ``FrameRenderer`` turns a frame number and its plate into the composite and its passes.

It owns the per-process state (one GL context, the drop field, the streak appearance, the
splash simulator); frame k is a pure function of (inputs, settings, seed, k)
(docs/design.md §8, §9).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .rain_settings import (
    SPLASH_LOD_MIN_RADIUS_PX,
    exposure_seconds,
    rain_parameters,
    splash_budget,
    streak_budget,
)
from .scene import Scene

#: CPU streak layers a :class:`FrameRenderer` keeps for reuse (:meth:`FrameRenderer._recycle_layer`):
#: a render holds two frames' inputs at a time (the one drawn, the one prepared).
_LAYER_POOL_SIZE = 2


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
    droplet_paths : DropletPaths or None
        ``droplets`` split for drawing on the CPU (``gl._paths.split_droplet_paths``: capsules
        and point energies); None: the renderer splits them.
    streak_segments : StreakSegments or None
        ``streaks`` as the capsules drawn (``gl.streaks.split_streaks``); None: the renderer
        makes them.
    crown_sheets : (3 K,) ndarray of SHEET_DTYPE or None
        The crowns' triangles as drawn (``gl.sheets.checked_sheets``); None: none, or the
        renderer packs ``crowns``.
    """

    frame_number: int
    streaks: object
    droplets: object
    crowns: object
    particles: object = None
    splash_events: object = None
    droplet_paths: object = None
    streak_segments: object = None
    crown_sheets: object = None


class FrameRenderer:
    """Per-process rendering state for one scene; ``render(k)`` renders frame number k alone.

    Parameters
    ----------
    scene : Scene
    streak_raster : {"auto", "gl", "cpu"}
        Where the streak capsules are rasterised (``gl.Renderer``'s argument): "auto" on the
        CPU, on the prepare thread, under software GL, and by the GL on a GPU.
    composite_on : {"auto", "gl", "cpu"}
        Where the frame is composited (``gl.Renderer``'s argument): "auto" on the CPU under
        software GL, by the GL on a GPU.
    """

    def __init__(self, scene: Scene, *, streak_raster: str = "auto", composite_on: str = "auto"):
        from ..gl import Renderer

        self.scene = scene
        job = scene.job
        self.rain_rate_mm_h, self.wind_m_s = rain_parameters(job)
        self.exposure_s = exposure_seconds(job, scene.fps)
        if scene.camera_track is not None:  # --wind is in the track's world frame
            world_from_shot = scene.camera_track.pose(float(scene.camera_track.frames[0]))
            self.wind_m_s = world_from_shot[:3, :3].T @ self.wind_m_s
        self.renderer = Renderer(scene.intrinsics, streak_raster=streak_raster, composite_on=composite_on)
        self._lens = None
        if job.defocus:
            from ..gl._lens import ThinLens

            k = scene.intrinsics
            self._lens = ThinLens.from_camera(k.fx, k.width, job.focus_m, job.f_number, job.sensor_width_mm)
            self.renderer.set_lens(self._lens)
        self.fall_dir_cam = self._fall_direction()
        self._field = None
        self._appearance = None
        self._fog_radiance = None
        # (depth map, its fog): the map itself is held, so the key cannot be a reused id
        self._fog_cache: tuple[np.ndarray, np.ndarray] | None = None
        self._fog_gpu: tuple[np.ndarray, object] | None = None
        self._depth_uploaded: np.ndarray | None = None
        # (depth map, its occlusion depth, their tile maxima) for the prepare thread's splits
        self._occlusion_cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._streak_pool: ThreadPoolExecutor | None = None
        self._layer_pool: list[np.ndarray] = []  # CPU streak layers given back (_recycle_layer)
        self._splash = None
        self._splash_geometry = None
        if job.streaks and self.rain_rate_mm_h > 0:
            from ..rain.appearance import build_streak_appearance, view_azimuths_deg
            from ..rain.field import DropField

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
            # streaks lit per view direction: the database spans the azimuths of the image's rays
            # (for a moving camera, of every frame's rays, in the shot frame the field lives in)
            k = scene.intrinsics
            border_px = [(x, y) for x in (0, k.width / 2, k.width) for y in (0, k.height / 2, k.height)]
            border_rays = np.array([((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0) for x, y in border_px])
            if scene.camera_moves:
                rotations = [scene.shot_from_camera(n)[:3, :3] for n in scene.frame_numbers]
                border_rays = np.concatenate([border_rays @ r.T for r in rotations])
            self._appearance = build_streak_appearance(
                scene.envmap,
                self.fall_dir_cam,
                self.exposure_s,
                cache_dir=_cache_dir(),
                azimuths_deg=view_azimuths_deg(border_rays, self.fall_dir_cam),
            )
            self.renderer.set_streak_textures(self._appearance.textures)
            if job.fog:
                from ..rain.fog import fog_radiance

                self._fog_radiance = fog_radiance(self._appearance).astype(np.float32)
        self._crown_radiance_rgb = None
        if job.splashes and scene.labels is not None and self.rain_rate_mm_h > 0:
            from ..gl.renderer import sprite_mean_radiance
            from ..optics import sphere_sprite

            sprite = sphere_sprite(scene.envmap)
            self.renderer.set_droplet_sprite(sprite)
            # a crown's water sheet transmits and reflects the environment as a droplet does:
            # its radiance is the droplet sprite's coverage-weighted mean (issue 15 §2)
            self._crown_radiance_rgb = sprite_mean_radiance(sprite)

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
        from ..rain.drops import terminal_speed_m_s

        # the typical drop (2 mm) sets the mean fall direction used to orient the streak database
        v = -self.scene.up_cam * float(terminal_speed_m_s(2.0)) + self.wind_m_s
        return v / np.linalg.norm(v)

    def _splash_simulator(self, index: int):
        scene = self.scene
        if scene.camera_moves or scene.surfaces_change:
            # one simulator for the shot, each frame's births on that frame's own surfaces
            # (world-locked for a moving camera; docs/design.md §9)
            if self._splash is None:
                self._splash = self._new_splash_simulator(scene.geometry(0), camera=self._splash_camera())
            return self._splash
        geometry = scene.geometry(index)
        if self._splash is None or self._splash_geometry is not geometry:
            self._splash = self._new_splash_simulator(geometry)
            self._splash_geometry = geometry
        return self._splash

    def _new_splash_simulator(self, geometry, camera=None):
        from ..impacts import SplashSettings, SplashSimulator, load_drips

        job = self.scene.job
        drips = load_drips(job.drips) if job.drips else ()
        return SplashSimulator(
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
            crown_radiance_rgb=self._crown_radiance_rgb,
            camera=camera,
        )

    def _splash_camera(self):
        """The camera as the splash simulator sees it: each input frame's geometry (its depth,
        labels and up vector) and, for a moving camera, the track's poses in the shot frame (a
        static one whose depth or labels change: no motion, ``moves`` False)."""
        import threading

        from ..impacts import CameraMotion

        scene = self.scene
        lock = threading.Lock()  # the births of two frames are simulated on two threads

        def geometry_of(frame_number: int):
            with lock:
                return scene.geometry(scene.index_of(frame_number))

        track = scene.camera_track
        moves = scene.camera_moves
        return CameraMotion(
            geometry_of=geometry_of,
            shot_from_camera=scene.shot_from_camera,
            # births after the last frame with depth (the shutter of the last frame rendered)
            # take that frame's surfaces, as those before the first take the first's
            frame_numbers=scene.surface_frame_numbers,
            up_shot=np.asarray(scene.up_cam, np.float64),
            world_from_shot=track.pose(float(track.frames[0])) if moves else np.eye(4),
            moves=moves,
        )

    def prepare(self, frame_number: int) -> FrameInputs:
        """The CPU work of frame ``frame_number``: streak geometry and capsules, splash droplets,
        crowns, and the droplets' split into capsules and point energies.

        No GL and no state the GL side uses, so :func:`render` runs it for the next frame on a
        worker thread while this one is drawn, composited and encoded (numpy and the kernels
        release the GIL); the streaks are made on a thread of their own while this one
        simulates the splashes. Deterministic: the same frame gives the same inputs in any
        order.
        """
        scene = self.scene
        streak_job = None
        if self._field is not None:  # on the streak thread, while this one simulates splashes
            scene_z, depth_tiles = self._occlusion(frame_number)
            streak_job = self._streak_worker().submit(self._streaks, frame_number, depth_tiles, scene_z)
        droplets = crowns = particles = splash_events = droplet_paths = crown_sheets = None
        if scene.job.splashes and scene.labels is not None and self.rain_rate_mm_h > 0:
            from ..gl.sheets import checked_sheets

            sim = self._splash_simulator(scene.index_of(frame_number))
            droplets, particles = sim.droplets_for_exposure(frame_number)
            crowns = sim.crowns_for_exposure(frame_number)
            if crowns.n_triangles:
                crown_sheets = checked_sheets(*crowns.sheets())
            droplet_paths = self._droplet_paths(frame_number, droplets)
            if scene.job.export_splashes:
                from ..impacts import splash_event_table

                splash_events = splash_event_table(sim, frame_number)
        streaks, streak_segments = streak_job.result() if streak_job is not None else (None, None)
        return FrameInputs(
            frame_number,
            streaks,
            droplets,
            crowns,
            particles,
            splash_events,
            droplet_paths,
            streak_segments,
            crown_sheets,
        )

    def _streaks(self, frame_number: int, depth_tiles: np.ndarray, scene_z: np.ndarray | None = None):
        """(StreakBatch, StreakSegments) of frame ``frame_number``'s exposure: the drops and
        their capsules (``gl.streaks.split_streaks``, hidden ones culled against
        ``depth_tiles``), rasterised against ``scene_z`` when the renderer draws its streaks
        on the CPU (``StreakSegments.layer``, into a recycled buffer)."""
        from ..gl.streaks import split_streaks

        scene = self.scene
        moving = {}
        if scene.camera_moves:
            moving = dict(
                camera_from_shot_open_m=np.linalg.inv(scene.shot_from_camera(frame_number)),
                camera_from_shot_close_m=np.linalg.inv(
                    scene.shot_from_camera(frame_number + self._shutter_span_frames())
                ),
            )
        streaks = self._field.batch(frame_number / scene.fps, self.exposure_s, self._appearance, **moving)
        segments = split_streaks(streaks, scene.intrinsics, self._lens, depth_tiles)
        if scene_z is not None and self.renderer.streak_raster == "cpu":
            from ..gl._raster import raster_segments

            segments.layer = raster_segments(
                segments.data, self._appearance.textures, scene_z, scene.intrinsics, out=self._free_layer()
            )
            segments.layer_depth = scene_z
        return streaks, segments

    def _free_layer(self) -> np.ndarray:
        """A zeroed (H, W, 4) float32 buffer for a CPU-rasterised streak layer: one given back
        by :meth:`_recycle_layer` (a fresh 33 MB array costs ~35 ms of page faults at 1080p on
        the development VM, zeroing a used one ~5 ms), else a new one."""
        try:
            buf = self._layer_pool.pop()
        except IndexError:
            k = self.scene.intrinsics
            return np.zeros((k.height, k.width, 4), np.float32)
        buf.fill(0.0)
        return buf

    def _recycle_layer(self, inputs: FrameInputs) -> None:
        """Take a drawn frame's CPU streak layer back for a later frame (at most
        :data:`_LAYER_POOL_SIZE` kept); the inputs no longer hold it, so drawing them again
        rasterises their segments anew."""
        segments = inputs.streak_segments
        if segments is None or segments.layer is None:
            return
        layer, segments.layer, segments.layer_depth = segments.layer, None, None
        if len(self._layer_pool) < _LAYER_POOL_SIZE:
            self._layer_pool.append(layer)

    def _streak_worker(self) -> ThreadPoolExecutor:
        """The thread that makes a frame's streaks while :meth:`prepare` simulates its splashes
        (made on first use, shut down by :meth:`release`)."""
        if self._streak_pool is None:
            self._streak_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rainify-streaks")
        return self._streak_pool

    def _droplet_paths(self, frame_number: int, droplets):
        """The droplets' analytic split (capsules and the point energy of the sub-pixel paths,
        ``gl._paths.split_droplet_paths``) against this frame's depth: the CPU half of the
        splash pass, done here so that it overlaps the previous frame's GL passes."""
        from ..gl._paths import split_droplet_paths

        scene_z, _ = self._occlusion(frame_number)
        return split_droplet_paths(droplets, self.scene.intrinsics, scene_z, self._lens)

    def _occlusion(self, frame_number: int) -> tuple[np.ndarray, np.ndarray]:
        """The occlusion depth of frame ``frame_number`` (``gl.targets.occlusion_depth``, what
        the GL side draws against) and its tile maxima (``gl._occlusion.depth_tile_maxima``),
        made once per depth map."""
        from ..gl._occlusion import depth_tile_maxima
        from ..gl.targets import occlusion_depth

        depth = self.scene.depth.for_index(self.scene.index_of(frame_number))
        cached = self._occlusion_cache
        if cached is None or cached[0] is not depth:
            scene_z = occlusion_depth(depth)
            cached = self._occlusion_cache = (depth, scene_z, depth_tile_maxima(scene_z))
        return cached[1], cached[2]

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
            try:
                beauty = self.renderer.composite(background_linear, self._gpu_passes(inputs, depth))
            finally:
                self._recycle_layer(inputs)
            return RenderedFrame(frame_number, beauty, {}, inputs.particles, inputs.splash_events)
        h, w = depth.shape
        passes: dict[str, np.ndarray] = {}
        if inputs.streaks is not None:
            streaks = inputs.streaks if inputs.streak_segments is None else inputs.streak_segments
            passes["rain"] = self.renderer.render_streaks(streaks)
            self._recycle_layer(inputs)
            if self._fog_radiance is not None:
                passes["rain"] = self._with_fog(passes["rain"], depth)
        else:
            passes["rain"] = np.zeros((h, w, 4), np.float32)
        if inputs.droplets is not None:
            # each droplet's exposure is a continuous path: capsules, and the sub-pixel ones
            # (nearly all of a street's) deposited along their path as point energies; crowns
            # are drawn into the same layer
            passes["splash"] = self.renderer.render_droplets(
                inputs.droplets if inputs.droplet_paths is None else inputs.droplet_paths,
                mode="analytic",
                merge_subpixel=True,
                sheets=self._crown_sheets(inputs),
            )
        else:
            passes["splash"] = np.zeros((h, w, 4), np.float32)
        beauty = self.renderer.composite(background_linear, [passes["rain"], passes["splash"]])
        return RenderedFrame(frame_number, beauty, passes, inputs.particles, inputs.splash_events)

    @staticmethod
    def _crown_sheets(inputs: FrameInputs):
        if inputs.crown_sheets is not None:
            return inputs.crown_sheets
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
        from ..io._transfer import decode_integers, encode_integers

        if np.asarray(background_codes).dtype != np.dtype(dtype):
            linear = decode_integers(background_codes, transfer)
            beauty = self.render(frame_number, linear, inputs, layers=False).beauty
            return encode_integers(beauty, transfer, dtype)
        inputs, depth = self._begin(frame_number, inputs)
        try:
            return self.renderer.composite_encoded(
                background_codes, self._gpu_passes(inputs, depth), transfer
            )
        finally:  # (a CPU composite reads the streak layer itself)
            self._recycle_layer(inputs)

    def _begin(self, frame_number: int, inputs: FrameInputs | None):
        """This frame's inputs (prepared here when None) and depth map, uploaded if new."""
        if inputs is None:
            inputs = self.prepare(frame_number)
        if inputs.frame_number != frame_number:
            raise ValueError(f"inputs of frame {inputs.frame_number} given for frame {frame_number}")
        depth = self.scene.depth.for_index(self.scene.index_of(frame_number))
        if depth is not self._depth_uploaded:  # a static camera's one depth map: uploaded once
            self.renderer.set_scene_depth(depth, occlusion=self._occlusion(frame_number))
            self._depth_uploaded = depth
        return inputs, depth

    def _gpu_passes(self, inputs: FrameInputs, depth) -> list:
        """The passes of :meth:`render` left on the GL side, front first: [rain, fog, splash]
        over the background equals [rain over fog, splash] ("over" is associative). The
        caller recycles the streak layer (:meth:`_recycle_layer`) once they are composited."""
        parts = []
        if inputs.streaks is not None:
            streaks = inputs.streaks if inputs.streak_segments is None else inputs.streak_segments
            parts.append(self.renderer.render_streaks(streaks, keep_on_gpu=True))
            if self._fog_radiance is not None:
                parts.append(self._fog_on_gpu(depth))
        if inputs.droplets is not None:
            parts.append(
                self.renderer.render_droplets(
                    inputs.droplets if inputs.droplet_paths is None else inputs.droplet_paths,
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
        """(H, W, 4) premultiplied fog of the drops beyond --far (docs/design.md §7)."""
        from ..rain.fog import rain_fog_transmittance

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
        if self._streak_pool is not None:
            self._streak_pool.shutdown(wait=True)
            self._streak_pool = None
        self.renderer.release()


def _cache_dir() -> Path:
    from .._resources import user_cache_dir

    return user_cache_dir()
