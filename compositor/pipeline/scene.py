"""``Scene``: every input of a job, opened and checked once (docs/design.md §1, §3)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, SettingsError
from ..scene.camera import Intrinsics
from ..scene.geometry import SceneGeometry, build_scene_geometry
from ..scene.materials import MaterialMap, default_material_map, load_material_map
from ..settings import RenderJob
from .rain_settings import up_vector


@dataclass
class Scene:
    """Every input of a job, opened and checked (docs/design.md §1).

    Attributes
    ----------
    job : RenderJob
    source : compositor.io.FrameSource
    depth : compositor.io.DepthSource
    labels : (H, W) int32 ndarray or None
        The labels of the first frame (of every frame for one mask image); None without a
        mask. :meth:`labels_for` gives frame index i's.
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
    mask: object = None  # compositor.io.MaskSource, or None without --mask
    _geometry_cache: dict = field(default_factory=dict, repr=False)

    @property
    def camera_moves(self) -> bool:
        """True for a moving camera track (the rain is then world-locked)."""
        return self.camera_track is not None and not self.camera_track.is_static

    @property
    def surfaces_change(self) -> bool:
        """True when the depth or the labels are a sequence (the surfaces may differ per frame)."""
        mask_static = self.mask is None or getattr(self.mask, "is_static", True)
        return not (getattr(self.depth, "is_static", True) and mask_static)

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
        from .. import io

        source = io.open_source(job.input, transfer=job.transfer, colorspace=job.colorspace)
        w, h = source.width, source.height
        track = None
        if job.camera is not None:
            from ..scene.tracks import read_camera_track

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
        mask = None
        material_map: MaterialMap
        if job.mask is not None:
            if job.materials is not None:
                material_map = load_material_map(job.materials)
            given = material_map if job.materials is not None else None
            mask = io.open_mask(job.mask, decode=lambda path: _read_labels(path, given), size=(w, h))
            labels = mask.for_index(0)
            if job.materials is None:
                material_map = default_material_map(labels)
        else:
            material_map = MaterialMap({}, source="<no mask>")
        # the sky is where the material map says so; every other hole is filled (issue 16)
        if labels is not None and material_map.sky_labels:
            sky_source = f"labels of material 'sky' in {job.materials}"
            if mask.is_static:
                depth.set_sky(material_map.sky_mask(labels), sky_source)
            else:  # the sky of each mask frame
                depth.set_sky(_FrameSky(mask, material_map), sky_source)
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
        if mask is not None:  # after the track's checks: a static depth is named first
            _check_mask_moves(job, track, mask)
        return cls(
            job, source, depth, labels, material_map, intrinsics, up, envmap, numbers, notices,
            camera_track=track, mask=mask,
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

    def labels_for(self, index: int) -> np.ndarray | None:
        """(H, W) int32 labels of input frame ``index`` (None without a mask)."""
        return None if self.mask is None else self.mask.for_index(index)

    def geometry(self, index: int) -> SceneGeometry:
        """Scene geometry for input frame ``index`` with its depth and its labels (cached; a
        static depth with one mask image is built once).

        A moving camera: in that frame's camera, with that frame's up vector.
        """
        depth = self.depth.for_index(index)
        labels = self.labels_for(index)
        key = (id(depth), id(labels), index) if self.camera_moves else (id(depth), id(labels))
        up = self.up_cam
        if self.camera_moves:
            up = self.camera_track.up_in_camera(float(self.frame_numbers[index]))
        if key not in self._geometry_cache:
            self._geometry_cache.clear()
            materials = self._materials_for(labels)
            if labels is None:
                labels = np.full(depth.shape, -1, np.int32)
            geometry = build_scene_geometry(
                depth,
                self.intrinsics,
                up,
                labels=labels,
                materials=materials,
                surface_velocity_m_s=self._velocities(materials),
            )
            self._geometry_cache[key] = (depth, labels, geometry)
        return self._geometry_cache[key][2]

    def _materials_for(self, labels: np.ndarray | None) -> dict:
        """Label -> material for one frame's labels: the material map's; without ``--materials``
        a mask sequence gets the default rule (every non-zero label concrete, 0 none) for the
        labels of each frame, as one mask image gets it for its own."""
        if labels is None or self.job.materials is not None or self.mask.is_static:
            return self.material_map.materials
        return default_material_map(labels).materials

    def _velocities(self, materials) -> dict[int, np.ndarray]:
        vel = dict(self.material_map.velocities_m_s)
        if self.job.surface_velocity is not None:
            for label in materials:
                vel.setdefault(label, np.asarray(self.job.surface_velocity, np.float64))
        return vel

    @property
    def surface_frame_numbers(self) -> list[int]:
        """The input's frame numbers that the depth and the mask have a frame for (all of them
        for static ones): a sequence's file i goes with the input's frame index i."""
        n = len(self.frame_numbers)
        if not getattr(self.depth, "is_static", True):
            n = min(n, int(self.depth.n_frames))
        if self.mask is not None and not getattr(self.mask, "is_static", True):
            n = min(n, int(self.mask.n_frames))
        return list(self.frame_numbers[:n])

    def check_depth_covers(self, numbers: Sequence[int]) -> None:
        """Refuse, before the first frame, output frames that a depth or mask sequence has no
        frame for (``compositor.farm.framespec.check_depth_covers``: in the user's frame numbers)."""
        from ..farm.framespec import check_depth_covers

        if not getattr(self.depth, "is_static", True):
            check_depth_covers(numbers, self.frame_numbers, int(self.depth.n_frames), self.job.depth)
        if self.mask is not None and not self.mask.is_static:
            check_depth_covers(numbers, self.frame_numbers, self.mask.n_frames, self.job.mask, what="mask")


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


def _read_labels(mask_path: str, material_map: MaterialMap | None) -> np.ndarray:
    """Labels of one mask file, through the material map's palette where it has one, and
    checked against the map (every label in it; the error names the file)."""
    from .. import io

    if material_map is not None and material_map.colors:
        labels = material_map.labels_from_rgb(io.read_mask_rgb(mask_path), mask_path)
    else:
        labels = io.read_mask_labels(mask_path)
    if material_map is not None:
        material_map.check_labels(labels, mask_path)
    return labels


def _check_mask_moves(job: RenderJob, track, mask) -> None:
    """One mask image with a moving camera is refused: the labels would stay on the screen while
    the scene moves under them. A mask of one label everywhere is the exception: it is the
    same for every frame, whatever the camera does."""
    if track is None or track.is_static or not mask.is_static:
        return
    labels = mask.for_index(0)
    if (labels != labels.flat[0]).any():
        raise InputError(
            job.mask, "is one mask image but the camera moves (--camera): give a per-frame mask sequence"
        )


class _FrameSky:
    """The sky of each frame of a mask sequence (``DepthSource.set_sky``): the pixels whose label
    is of material 'sky'. The same labels object (``MaskSource`` shares equal neighbouring
    frames) gives the same sky object, by which the depth caches its filled frames."""

    def __init__(self, mask, material_map: MaterialMap):
        self._mask = mask
        self._map = material_map
        self._last: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, index: int) -> np.ndarray:
        labels = self._mask.for_index(index)
        hit = self._last.get(id(labels))
        if hit is not None and hit[0] is labels:
            return hit[1]
        sky = self._map.sky_mask(labels)
        sky.setflags(write=False)
        # the last two frames, as the mask and the depth keep
        self._last = dict(list(self._last.items())[-1:]) | {id(labels): (labels, sky)}
        return sky
