"""The composite: premultiplied layers over the plate in one full-screen pass, float or encoded.

:class:`CompositePass` (a mixin of :class:`~compositor.gl.renderer.Renderer`) holds the
composite programs (``shaders/fullscreen.vert`` + ``shaders/composite.frag``, one per
configuration of layer count, transfer and point-energy layer, compiled on first use), the
decode tables of the encoded path and the textures the layers and the background are
uploaded into. :func:`merge_over` is the same "over" in numpy, for layers beyond
:data:`MAX_GL_LAYERS`. The numpy references are :func:`compositor.gl.reference.over_numpy`
and :func:`~compositor.gl.reference.composite_encoded_numpy`.

Compositing
-----------
``layers[0]`` over ``layers[1]`` over ... over the background, premultiplied, in
scene-linear light: ``C = L0 + (1 - a0) (L1 + (1 - a1) (... + (1 - a_n) B))``.
``composite_encoded`` does the same on 8- or 16-bit encoded frames in one full-screen
shader pass: decode through the exact table of :mod:`compositor.io._transfer`, over,
encode, clip and round into an integer target.
"""

from __future__ import annotations

from collections.abc import Sequence

import moderngl
import numpy as np

from ..errors import SettingsError
from ._programs import build_program, set_uniform
from .targets import GpuLayer, clamp_alpha_inplace

#: Layers the composite shader takes at once (more are merged in numpy first).
MAX_GL_LAYERS: int = 4

#: Where :meth:`CompositePass.composite` and :meth:`~CompositePass.composite_encoded` (8-bit
#: plates) composite: "auto" is "cpu" under software GL (:mod:`compositor.gl._cpu_composite`),
#: "gl" on a GPU.
COMPOSITE_DEVICES: tuple[str, ...] = ("auto", "gl", "cpu")

_TRANSFER_CODES = {"linear": 0, "srgb": 1, "rec709": 2}


class CompositePass:
    """The composite of :class:`Renderer` (a mixin; see the module docstring).

    Uses the renderer's targets (:class:`~compositor.gl.targets.Targets`: the GpuLayers and
    the point-energy map) and the droplet pass's sprite mean (``self._sprite_mean_rgba``)
    for a layer that carries point energies.
    """

    def _init_composite(self, composite_on: str = "auto") -> None:
        """Choose where the composite runs (:data:`COMPOSITE_DEVICES`); the composite's
        caches, all filled on first use."""
        if composite_on not in COMPOSITE_DEVICES:
            raise SettingsError(f"composite_on must be one of {COMPOSITE_DEVICES}, got {composite_on!r}")
        if composite_on == "auto":
            from .context import is_software_renderer

            composite_on = "cpu" if is_software_renderer(self.ctx) else "gl"
        #: "gl" or "cpu": where :meth:`composite` and :meth:`composite_encoded` composite
        #: (16-bit codes always on GL).
        self.composite_on = composite_on
        self._cpu_layer_bufs: list[np.ndarray] = []  # read-back layers of the CPU composite
        self._composites: dict[tuple, tuple[moderngl.Program, moderngl.VertexArray]] = {}
        # integer-code background textures and targets, per code width, made on first use
        self._code_bg: dict[str, moderngl.Texture] = {}
        self._code_fbo: dict[str, moderngl.Framebuffer] = {}
        # layer textures (33 MB each at 1080p on llvmpipe) are made as composites first need them
        self._layer_texs: list[moderngl.Texture] = []
        self._bg_float: moderngl.Texture | None = None  # float background of composite()
        self._luts: dict[tuple[str, int], moderngl.Texture] = {}

    def composite(
        self, background_linear: np.ndarray, layers: Sequence[np.ndarray], out: np.ndarray | None = None
    ) -> np.ndarray:
        """Premultiplied "over" in scene-linear light: layers[0] over layers[1] ... over background.

        One full-screen pass on the GL side, or with ``composite_on == "cpu"`` one CPU kernel
        (:mod:`compositor.gl._cpu_composite`: the numpy reference's floats exactly, GpuLayers
        drawn by GL read back first); layers beyond the fourth are merged with ``over`` in
        numpy first, which is exact: "over" is associative.

        Parameters
        ----------
        background_linear : (H, W, 3) ndarray
            Scene-linear background.
        layers : sequence of (H, W, 4) ndarray
            Premultiplied layers, front first; a layer with a > 1 is normalised first.
        out : (H, W, 3) float32 ndarray, optional

        Returns
        -------
        (H, W, 3) float32
        """
        self._check_alive()
        bg = self._check_image(background_linear, 3, "background")
        if out is None:
            out = np.empty((self.height, self.width, 3), np.float32)
        self._check_out(out, 3, np.float32)
        if self.composite_on == "cpu":
            return self._composite_on_cpu(np.ascontiguousarray(bg, np.float32), layers, None, out)
        gl_layers, points_layer = self._bind_layers(layers)
        if self._bg_float is None:
            self._bg_float = self._tex(3)
        self._bg_float.write(np.ascontiguousarray(bg, np.float32))
        self._bg_float.use(0)
        fbo = self._target("_composite")
        self._run_composite(gl_layers, encoded_in=False, transfer_out=-1, fbo=fbo, points_layer=points_layer)
        fbo.read_into(out, components=3, dtype="f4")
        return out

    def composite_encoded(
        self,
        background_codes: np.ndarray,
        layers: Sequence[np.ndarray],
        transfer: str = "srgb",
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Decode an 8- or 16-bit frame, composite in linear light, encode back: one shader pass.

        Equivalent to ``encode_integers(over(decode_integers(bg), layers), transfer,
        bg.dtype)`` of :mod:`compositor.io._transfer`: decoding uses the same table, so pixels
        no layer touches keep their code values exactly; the GL shader encodes by the curve in
        float32 (a code value off by one at most, rarely, at rounding boundaries). With
        ``composite_on == "cpu"`` an 8-bit plate is composited by a CPU kernel instead
        (:mod:`compositor.gl._cpu_composite`: the numpy reference's codes exactly), GpuLayers
        drawn by GL read back first.

        Parameters
        ----------
        background_codes : (H, W, 3) uint8 or uint16 ndarray
            Encoded frame.
        layers : sequence of (H, W, 4) ndarray
            Premultiplied scene-linear layers, front first.
        transfer : {"srgb", "rec709", "linear"}
        out : (H, W, 3) ndarray of the background's dtype, optional

        Returns
        -------
        (H, W, 3) ndarray, the background's dtype
        """
        from ..io._transfer import check_transfer

        self._check_alive()
        check_transfer(transfer)
        bg = np.asarray(background_codes)
        if bg.dtype not in (np.uint8, np.uint16):
            raise SettingsError(f"composite_encoded needs a uint8 or uint16 background, got {bg.dtype}")
        bg = self._check_image(bg, 3, "background")
        kind = "u1" if bg.dtype == np.uint8 else "u2"
        bits = 8 if kind == "u1" else 16
        if out is None:
            out = np.empty((self.height, self.width, 3), bg.dtype)
        self._check_out(out, 3, bg.dtype)
        if kind == "u1" and self.composite_on == "cpu":
            return self._composite_on_cpu(np.ascontiguousarray(bg), layers, transfer, out)
        gl_layers, points_layer = self._bind_layers(layers)
        if kind not in self._code_bg:
            self._code_bg[kind] = self._tex(3, kind)
            self._code_fbo[kind] = self.ctx.framebuffer([self._tex(4, kind)])
            self._objects.append(self._code_fbo[kind])
        self._code_bg[kind].write(np.ascontiguousarray(bg))
        self._code_bg[kind].use(0)
        self._lut(transfer, bits).use(1)
        fbo = self._code_fbo[kind]
        self._run_composite(
            gl_layers,
            encoded_in=True,
            transfer_out=_TRANSFER_CODES[transfer],
            fbo=fbo,
            code_max=(1 << bits) - 1,
            points_layer=points_layer,
        )
        fbo.read_into(out, components=3, dtype=kind, alignment=1)
        return out

    def _composite_on_cpu(self, bg: np.ndarray, layers, transfer: str | None, out: np.ndarray) -> np.ndarray:
        """The composite by :func:`~._cpu_composite.over_pixels`: ``bg`` 8-bit codes of
        ``transfer`` (into codes), or float32 linear values with ``transfer`` None (into floats)."""
        from ..io._transfer import _table, _u8_encode_table
        from ._cpu_composite import over_pixels

        layers = self._at_most_four(layers)
        points_layer = _points_layer(layers)
        arrays, n_read = [], 0
        for layer in layers:
            if not isinstance(layer, GpuLayer):
                arrays.append(np.ascontiguousarray(layer, np.float32))
                continue
            self._check_fresh(layer)
            a = self._host_layers.get(layer.target)
            if a is None:  # drawn by GL: read back, into a buffer later frames reuse
                if n_read == len(self._cpu_layer_bufs):
                    self._cpu_layer_bufs.append(np.empty((self.height, self.width, 4), np.float32))
                a = self._read_rgba(self._target_pair(layer.target)[1], self._cpu_layer_bufs[n_read])
                n_read += 1
            arrays.append(a)
        n_layers = len(arrays)
        arrays += [np.zeros((1, 1, 4), np.float32)] * (MAX_GL_LAYERS - n_layers)
        energy = self._point_energies(upload=False) if points_layer >= 0 else np.zeros((1, 1), np.float32)
        return over_pixels(
            bg,
            None if transfer is None else _table(8, transfer),
            *arrays[:MAX_GL_LAYERS],
            n_layers,
            points_layer,
            energy,
            self._sprite_mean_rgba.astype(np.float32),
            None if transfer is None else _u8_encode_table(transfer),
            out,
        )

    def _at_most_four(self, layers: Sequence[np.ndarray | GpuLayer]) -> list:
        """``layers``, those beyond the fourth merged into the fourth with ``over`` (exact:
        "over" is associative); arrays are checked against the camera."""
        layers = list(layers)
        if len(layers) <= MAX_GL_LAYERS:
            return [
                x if isinstance(x, GpuLayer) else self._check_image(x, 4, f"layer {i}")
                for i, x in enumerate(layers)
            ]
        if any(isinstance(layer, GpuLayer) for layer in layers):
            raise SettingsError(f"composite takes at most {MAX_GL_LAYERS} layers when some are GpuLayers")
        checked = [self._check_image(layer, 4, f"layer {i}") for i, layer in enumerate(layers)]
        return checked[: MAX_GL_LAYERS - 1] + [merge_over(checked[MAX_GL_LAYERS - 1 :])]

    def _bind_layers(self, layers: Sequence[np.ndarray | GpuLayer]) -> tuple[int, int]:
        """Bind the composite's layers to texture units 2.. (arrays are uploaded, GpuLayers
        used where they are); returns (number of layers, index of the layer with point
        energies or -1)."""
        layers = self._at_most_four(layers)
        uploads = sum(not isinstance(layer, GpuLayer) for layer in layers)
        while len(self._layer_texs) < uploads:
            self._layer_texs.append(self._tex(4))
        points_layer, free = _points_layer(layers), iter(self._layer_texs)
        for i, layer in enumerate(layers):
            if isinstance(layer, GpuLayer):
                self._layer_texture(layer).use(2 + i)
            else:
                tex = next(free)
                tex.write(np.ascontiguousarray(layer, np.float32))
                tex.use(2 + i)
        if points_layer >= 0:
            self._point_energies(upload=True)
            self._points_tex.use(2 + MAX_GL_LAYERS)
        return len(layers), points_layer

    def _run_composite(
        self,
        n_layers: int,
        encoded_in: bool,
        transfer_out: int,
        fbo: moderngl.Framebuffer,
        code_max: int = 255,
        points_layer: int = -1,
    ) -> None:
        prog, vao = self._composite_program(n_layers, int(encoded_in), transfer_out, code_max, points_layer)
        if points_layer >= 0:
            mean = self._sprite_mean_rgba.astype(np.float32)
            set_uniform(prog, "u_point_rgba", tuple(float(x) for x in mean))
        fbo.use()
        self.ctx.enable_only(moderngl.NOTHING)
        vao.render(moderngl.TRIANGLES, vertices=3)

    def _composite_program(
        self, n_layers: int, encoded_in: int, transfer_out: int, code_max: int, points_layer: int = -1
    ):
        """The composite shader specialised for one configuration (compiled on first use)."""
        key = (n_layers, encoded_in, transfer_out, code_max, points_layer)
        if key not in self._composites:
            from ..io import _transfer as tf

            prog = build_program(
                self.ctx,
                "fullscreen.vert",
                "composite.frag",
                {
                    "N_LAYERS": n_layers,
                    "ENCODED_IN": encoded_in,
                    "TRANSFER_OUT": transfer_out,
                    "CODE_MAX": code_max,
                    "POINTS_LAYER": points_layer,
                },
            )
            set_uniform(prog, "u_points", 2 + MAX_GL_LAYERS)
            set_uniform(prog, "u_background", 0)
            set_uniform(prog, "u_lut", 1)
            for i in range(MAX_GL_LAYERS):
                set_uniform(prog, f"u_layer{i}", 2 + i)
            for name, value in (
                ("u_srgb_linear_break", tf.SRGB_LINEAR_BREAK),
                ("u_srgb_slope", tf.SRGB_SLOPE),
                ("u_srgb_offset", tf.SRGB_OFFSET),
                ("u_srgb_gamma", tf.SRGB_GAMMA),
                ("u_rec709_linear_break", tf.REC709_LINEAR_BREAK),
                ("u_rec709_slope", tf.REC709_SLOPE),
                ("u_rec709_alpha", tf.REC709_ALPHA),
                ("u_rec709_exponent", tf.REC709_EXPONENT),
            ):
                set_uniform(prog, name, float(value))
            self._composites[key] = (prog, self.ctx.vertex_array(prog, []))
        return self._composites[key]

    def _lut(self, transfer: str, bits: int) -> moderngl.Texture:
        """Decode table of ``bits``-bit codes: texel (code & 255, code >> 8) = linear value."""
        key = (transfer, bits)
        if key not in self._luts:
            from ..io._transfer import decode_integers

            dtype = np.uint8 if bits == 8 else np.uint16
            codes = np.arange(1 << bits, dtype=np.int64).astype(dtype)
            table = decode_integers(codes, transfer).astype(np.float32)
            lut = self.ctx.texture((256, (1 << bits) // 256), 1, dtype="f4")
            lut.filter = (moderngl.NEAREST, moderngl.NEAREST)
            lut.write(table)
            self._luts[key] = lut
        return self._luts[key]

    def _release_composite(self) -> None:
        """Release the decode tables and the composite programs (made outside ``_objects``)."""
        for lut in self._luts.values():
            lut.release()
        for prog, vao in self._composites.values():
            vao.release()
            prog.release()
        self._luts.clear()
        self._composites.clear()


def merge_over(layers: Sequence[np.ndarray]) -> np.ndarray:
    """One premultiplied layer equal to ``layers[0] over layers[1] over ...`` (float32).

    Each layer is normalised first where a > 1, as the composite shader does.
    """
    merged = None
    for layer in reversed(list(layers)):
        lay = np.array(layer, np.float32)
        clamp_alpha_inplace(lay)
        merged = lay if merged is None else lay + (1.0 - lay[..., 3:4]) * merged
    return merged


def _points_layer(layers: Sequence[np.ndarray | GpuLayer]) -> int:
    """Index of the one GpuLayer of ``layers`` that carries point energies, or -1."""
    found = [i for i, layer in enumerate(layers) if isinstance(layer, GpuLayer) and layer.with_points]
    if len(found) > 1:
        raise SettingsError("only one layer of a composite can carry point energies")
    return found[0] if found else -1
