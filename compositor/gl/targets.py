"""The renderer's GL-side images: the scene-depth texture, the named RGBA32F targets and their read-back.

:class:`Targets` is the part of :class:`~compositor.gl.renderer.Renderer` that every pass
shares: the list of GL objects the renderer releases, the scene depth the passes occlude
against, the accumulation target of the read-back passes and the named targets that hold a
:class:`GpuLayer`, the alpha clamp applied after read-back (:func:`clamp_alpha_inplace`), the
shape checks of images given and returned, and the upload of instance data into persistent
buffers (:func:`upload_instances`).

Alpha clamp
-----------
After accumulation a streak or droplet pixel with ``a > 1`` (several drops covering it for
more than the whole exposure in total) is scaled by ``1/a``: rgb becomes the weighted mean
radiance of what covers it and the pixel is opaque. ``render_triangles`` returns the raw
additive sum (its caller averages sub-frames first); ``composite`` applies the same clamp to
every layer it is given, so an unclamped layer is never composited with a negative
``1 - a``.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from ..errors import SettingsError
from ._occlusion import depth_tile_maxima

#: Scene depth stored for "no surface" (finite, so no GL implementation's NaN handling matters).
NO_SURFACE_DEPTH_M: float = 3.0e38


def occlusion_depth(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) float32: the depth the passes occlude against, holes (NaN, inf, <= 0) set to
    :data:`NO_SURFACE_DEPTH_M` (what :meth:`Targets.set_scene_depth` uploads; pure numpy, so
    the CPU side of a frame can use it off the GL thread)."""
    d = np.asarray(depth_m).astype(np.float32, copy=False)
    return np.where(np.isfinite(d) & (d > 0), d, np.float32(NO_SURFACE_DEPTH_M)).astype(np.float32)


#: Instances the persistent instance buffers hold when made (grown when a frame needs more).
INITIAL_INSTANCES: int = 1024


@dataclass(frozen=True)
class GpuLayer:
    """A premultiplied layer left on the GL side (no read-back) for :meth:`Renderer.composite`.

    Made by ``render_streaks(..., keep_on_gpu=True)``, ``render_droplets(..., keep_on_gpu=True)``
    and :meth:`Renderer.upload_layer`. It lives in the renderer's target of that name and is
    valid until the next pass into the same target: composite refuses a stale one. Its alpha
    is clamped by the composite (a > 1 normalised), as the read-back passes clamp it. Under a
    CPU composite (``Renderer(composite_on="cpu")``) a layer made on the CPU (streaks
    rasterised there, :meth:`Renderer.upload_layer`) stays the CPU array it was made from,
    uploaded only when a GL pass reads the target: the caller keeps that array unchanged
    until the layer is composited.

    Attributes
    ----------
    target : str
        Name of the renderer's target holding it.
    generation : int
        Which pass into the target made it.
    with_points : bool
        Whether the renderer's point-energy map of that pass belongs to it (sub-pixel
        droplets, added by the composite shader).
    """

    target: str
    generation: int
    with_points: bool = False


class Targets:
    """The renderer's textures, framebuffers and read-back (a mixin of :class:`Renderer`).

    Uses ``self.ctx`` and ``self.intrinsics``, which the renderer sets before calling
    :meth:`_init_targets`.
    """

    def _init_targets(self) -> None:
        """Check the image size against the GL's limit and make the scene-depth texture."""
        w, h = int(self.intrinsics.width), int(self.intrinsics.height)
        max_size = int(self.ctx.info["GL_MAX_TEXTURE_SIZE"])
        if not (0 < w <= max_size and 0 < h <= max_size):
            raise SettingsError(f"image size {w}x{h} is outside what OpenGL here allows (1..{max_size})")
        self.width, self.height = w, h
        self._released = False
        self._objects: list = []
        self._depth_tex = self._tex(1)
        self._scene_z = np.full((h, w), NO_SURFACE_DEPTH_M, np.float32)  # what _depth_tex holds
        self._depth_tiles = depth_tile_maxima(self._scene_z)  # its tile maxima (streak culling)
        self._depth_tex.write(self._scene_z)
        # GL-side layers (GpuLayer): name -> (texture, framebuffer), made on first use
        self._targets: dict[str, tuple[moderngl.Texture, moderngl.Framebuffer]] = {}
        self._generations: dict[str, int] = {}
        self._points_tex: moderngl.Texture | None = None  # R32F point energies of a GpuLayer
        # GpuLayers whose pixels are a CPU array (a CPU-rasterised streak layer, an uploaded
        # layer under a CPU composite): target name -> the array, uploaded when GL first
        # reads the target (_layer_texture), read as it is by the CPU composite
        self._host_layers: dict[str, np.ndarray] = {}
        self._host_uploaded: set[str] = set()
        self._points_energy: np.ndarray | None = None  # the point energies of the last pass
        self._points_uploaded = True

    def _keep(self, obj):
        """Register a GL object for :meth:`Renderer.release` and return it."""
        self._objects.append(obj)
        return obj

    def _tex(self, components: int, dtype: str = "f4") -> moderngl.Texture:
        """A new (W, H) texture of the camera's size, nearest filtering, clamp-to-edge."""
        t = self._keep(self.ctx.texture((self.width, self.height), components, dtype=dtype))
        t.filter = (moderngl.NEAREST, moderngl.NEAREST)
        t.repeat_x = t.repeat_y = False
        return t

    # ------------------------------------------------------------------ scene inputs

    def set_scene_depth(self, depth_m: np.ndarray, occlusion: tuple | None = None) -> None:
        """Scene planar depth used for occlusion.

        Parameters
        ----------
        depth_m : (H, W) ndarray
            Planar z [m]; NaN, inf and values <= 0 are "no surface" (never occlude).
        occlusion : (scene_z, tiles), optional
            :func:`occlusion_depth` of ``depth_m`` and its :func:`depth_tile_maxima`, already
            made (``FrameRenderer`` keeps them for its CPU passes): held as they are, not made
            again (a second 8 MB copy at 1080p, issue 17's peak memory).
        """
        self._check_alive()
        d = np.asarray(depth_m)
        if d.shape != (self.height, self.width):
            raise SettingsError(
                f"scene depth is {d.shape[::-1] if d.ndim == 2 else d.shape}, the camera is "
                f"{self.width}x{self.height}"
            )
        if occlusion is None:
            z = occlusion_depth(d)
            tiles = depth_tile_maxima(z)
        else:
            z, tiles = occlusion
            if z.shape != d.shape or z.dtype != np.float32:
                raise ValueError(f"occlusion depth is {z.dtype} {z.shape}, expected float32 {d.shape}")
        self._depth_tex.write(z)
        self._scene_z = z
        self._depth_tiles = tiles

    def upload_layer(self, name: str, layer: np.ndarray) -> GpuLayer:
        """Put a premultiplied (H, W, 4) layer into the target ``name`` (e.g. a static rain
        fog, uploaded once) and return it as a :class:`GpuLayer`.

        Under a CPU composite (``composite_on == "cpu"``) a float32 copy is kept on the CPU
        instead, and uploaded only if a GL pass reads the target.
        """
        self._check_alive()
        if name in ("rain", "splash") or name.startswith("_"):
            raise SettingsError(f"target {name!r} belongs to the render passes")
        a = self._check_image(layer, 4, f"layer {name!r}")
        if self.composite_on == "cpu":
            return self._made(name, host=np.array(a, np.float32, order="C"))
        tex, _ = self._target_pair(name)
        tex.write(np.ascontiguousarray(a, np.float32))
        return self._made(name)

    # ------------------------------------------------------------------ internals

    def _check_alive(self) -> None:
        if self._released:
            raise RuntimeError("this Renderer has been released")

    def _release_objects(self) -> None:
        """Release every registered GL object, newest first."""
        for obj in reversed(self._objects):
            obj.release()
        self._objects.clear()

    def _target_pair(self, name: str) -> tuple[moderngl.Texture, moderngl.Framebuffer]:
        """The RGBA32F texture and framebuffer named ``name``, made on first use ("rain" and
        "splash" for the passes, "_accum" for the read-back passes, "_composite" for the
        float composite, others for :meth:`upload_layer`)."""
        if name not in self._targets:
            tex = self._tex(4)
            fbo = self.ctx.framebuffer([tex])
            self._objects.append(fbo)
            self._targets[name] = (tex, fbo)
        return self._targets[name]

    def _target(self, name: str) -> moderngl.Framebuffer:
        return self._target_pair(name)[1]

    @property
    def _accum_fbo(self) -> moderngl.Framebuffer:
        """Where the passes that are read back accumulate (made on first use: a render that
        keeps every pass on the GL side never needs it)."""
        return self._target_pair("_accum")[1]

    def _made(self, name: str, with_points: bool = False, host: np.ndarray | None = None) -> GpuLayer:
        """A new GpuLayer for what was just drawn into target ``name`` (older ones go stale);
        ``host``: its pixels are this C-contiguous (H, W, 4) float32 array, not yet uploaded
        (the caller keeps it unchanged until the layer is composited)."""
        self._generations[name] = self._generations.get(name, 0) + 1
        self._host_uploaded.discard(name)
        if host is None:
            self._host_layers.pop(name, None)
        else:
            self._host_layers[name] = host
        return GpuLayer(name, self._generations[name], with_points)

    def _check_fresh(self, layer: GpuLayer) -> None:
        """Refuse a stale layer (its target drawn into again)."""
        if self._generations.get(layer.target) != layer.generation:
            raise SettingsError(
                f"GpuLayer {layer.target!r} #{layer.generation} is stale: its target was drawn "
                "into again (composite a GpuLayer before the next pass into its target)"
            )

    def _layer_texture(self, layer: GpuLayer) -> moderngl.Texture:
        """The texture holding ``layer`` (a CPU-side layer uploaded now, once)."""
        self._check_fresh(layer)
        tex = self._target_pair(layer.target)[0]
        host = self._host_layers.get(layer.target)
        if host is not None and layer.target not in self._host_uploaded:
            tex.write(host)
            self._host_uploaded.add(layer.target)
        return tex

    def _point_energies(self, upload: bool) -> np.ndarray | None:
        """The last droplet pass's point energies (H, W) float32, uploaded to the point-energy
        texture first if ``upload`` and not yet done."""
        if upload and not self._points_uploaded:
            if self._points_tex is None:
                self._points_tex = self._tex(1)
            self._points_tex.write(self._points_energy)
            self._points_uploaded = True
        return self._points_energy

    def _begin_accumulation(self, fbo: moderngl.Framebuffer | None = None) -> None:
        fbo = self._accum_fbo if fbo is None else fbo  # the read-back passes' target
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.ctx.enable_only(moderngl.BLEND)
        self.ctx.blend_equation = moderngl.FUNC_ADD
        self.ctx.blend_func = moderngl.ONE, moderngl.ONE

    def _resolve_into(self, out: np.ndarray | None) -> np.ndarray:
        # the alpha clamp touches few pixels: a sparse numpy pass after read-back is far
        # cheaper than another full-screen GL pass over an RGBA32F target
        out = self._read_rgba(self._accum_fbo, out)
        clamp_alpha_inplace(out)
        return out

    def _read_rgba(self, fbo: moderngl.Framebuffer, out: np.ndarray | None) -> np.ndarray:
        if out is None:
            out = np.empty((self.height, self.width, 4), np.float32)
        self._check_out(out, 4, np.float32)
        fbo.read_into(out, components=4, dtype="f4")
        return out

    def _check_image(self, image: np.ndarray, channels: int, what: str) -> np.ndarray:
        a = np.asarray(image)
        if a.shape != (self.height, self.width, channels):
            raise SettingsError(
                f"{what} must be ({self.height}, {self.width}, {channels}) for this camera, got {a.shape}"
            )
        return a

    def _check_out(self, out: np.ndarray, channels: int, dtype) -> None:
        if (
            out.shape != (self.height, self.width, channels)
            or out.dtype != dtype
            or not out.flags.c_contiguous
        ):
            raise SettingsError(
                f"out must be a C-contiguous ({self.height}, {self.width}, {channels}) "
                f"{np.dtype(dtype).name} array, got {out.shape} {out.dtype}"
            )


def clamp_alpha_inplace(layer: np.ndarray) -> None:
    """Scale the pixels of a premultiplied (H, W, 4) layer with a > 1 by 1/a, in place."""
    alpha = layer[..., 3]
    if alpha.size and float(alpha.max()) > 1.0:
        hot = alpha > 1.0
        layer[hot] /= alpha[hot][:, None]


def upload_instances(buffer: moderngl.Buffer, data: np.ndarray) -> None:
    """Orphan the persistent buffer (growing it to a power of two if needed) and fill it."""
    nbytes = int(data.nbytes)
    if nbytes > buffer.size:
        buffer.orphan(1 << (nbytes - 1).bit_length())
    else:
        buffer.orphan()
    buffer.write(data)
