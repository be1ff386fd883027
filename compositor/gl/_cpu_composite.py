"""The composite on the CPU: the layers over the plate (8-bit codes or linear), codes or linear out.

What ``shaders/composite.frag`` does, as one numba pass over the pixels, for software GL:
there llvmpipe's full-screen pass costs ~60 ms of wall on both cores of the development
machine at 1080p with three layers (its texel fetches, ~15 ms a float RGBA layer), where this
kernel takes ~30 ms on one core, off the GL thread's locks (``nogil``).
:meth:`Renderer.composite_encoded` (8-bit plates) and :meth:`Renderer.composite` pick it
(``composite_on="auto"``: on the CPU under software GL); 16-bit codes stay on GL (an 8-bit
code comes from a table, a 16-bit one needs the curve evaluated).

The arithmetic is the numpy reference's (:func:`compositor.gl.reference.over_numpy` and
:func:`~compositor.gl.reference.composite_encoded_numpy`), in the same order and precision,
so the two give the same floats and codes (``tests/gl/test_cpu_composite.py``):

* the background: an 8-bit code decoded through :func:`compositor.io._transfer.decode_integers`'
  table, or a float32 linear value, promoted to float64;
* each layer, back to front: its float32 texel plus, for the layer that carries them, the
  point energy times the sprite mean in float32 (:func:`~compositor.gl._prep.add_point_energies`),
  promoted to float64, divided by its alpha where that exceeds 1 (the alpha clamp,
  :func:`~compositor.gl.reference.clamp_alpha_numpy`), then ``c = L + (1 - a) c``. A texel
  that is zero in all four channels leaves ``c`` as it is (the same value, bit for bit), so
  it is skipped;
* the result rounded to float32, and for codes encoded by
  :func:`compositor.io._transfer.encode_integers`' 8-bit table, indexed by the float32's bits
  (NaN to 0, beyond 1 to 255).

The GL shader evaluates the same in float32 and encodes by the curve: the two differ by float32
rounding, and by a code, rarely, at rounding boundaries (as ``composite_encoded`` documents).
"""

from __future__ import annotations

import numpy as np

from .._numba import _f32_bits, njit
from ..io._transfer import _U8_TABLE_SHIFT


@njit
def over_pixels(
    background, decode_table, l0, l1, l2, l3, n_layers, points_layer, energy, point_rgba, encode_table, out
):
    """``out = l0 over l1 over ... over background`` (see the module), as codes or linear.

    Parameters
    ----------
    background : (H, W, 3) uint8 or float32
        The plate's codes (with ``decode_table``) or its linear values (``decode_table`` None).
    decode_table : (256,) float32 or None
        Linear value of each code (``io._transfer._table(8, transfer)``).
    l0, l1, l2, l3 : (H, W, 4) float32
        Premultiplied layers, front first; the first ``n_layers`` are used (the others may
        be any (h, w, 4) float32 array, e.g. (1, 1, 4)).
    n_layers : int
        0 .. 4.
    points_layer : int
        The layer that gets ``energy * point_rgba`` added before its alpha clamp; -1 for none.
    energy : (H, W) float32
        Point energies (any (h, w) float32 array when ``points_layer`` is -1).
    point_rgba : (4,) float32
        What a unit of point energy adds (the droplet sprite's premultiplied mean).
    encode_table : (2^20,) uint8 or None
        ``io._transfer._u8_encode_table(transfer)`` for codes out, None for linear out.
    out : (H, W, 3) uint8 or float32
        Written in place: codes (with ``encode_table``) or linear values.
    """
    h, w = background.shape[0], background.shape[1]
    m0, m1, m2, m3 = point_rgba[0], point_rgba[1], point_rgba[2], point_rgba[3]
    for y in range(h):
        for x in range(w):
            if decode_table is None:  # (numba prunes the branch a specialisation cannot take)
                r = np.float64(background[y, x, 0])
                g = np.float64(background[y, x, 1])
                b = np.float64(background[y, x, 2])
            else:
                r = np.float64(decode_table[background[y, x, 0]])
                g = np.float64(decode_table[background[y, x, 1]])
                b = np.float64(decode_table[background[y, x, 2]])
            for i in range(n_layers - 1, -1, -1):
                layer = l0 if i == 0 else (l1 if i == 1 else (l2 if i == 2 else l3))
                c0, c1, c2, c3 = layer[y, x, 0], layer[y, x, 1], layer[y, x, 2], layer[y, x, 3]
                if i == points_layer:
                    e = energy[y, x]
                    if e != 0.0:
                        c0, c1, c2, c3 = c0 + e * m0, c1 + e * m1, c2 + e * m2, c3 + e * m3
                if c3 == 0.0 and c0 == 0.0 and c1 == 0.0 and c2 == 0.0:
                    continue
                d0, d1, d2, d3 = np.float64(c0), np.float64(c1), np.float64(c2), np.float64(c3)
                if d3 > 1.0:
                    d0, d1, d2, d3 = d0 / d3, d1 / d3, d2 / d3, d3 / d3
                t = 1.0 - d3
                r = d0 + t * r
                g = d1 + t * g
                b = d2 + t * b
            if encode_table is None:
                out[y, x, 0] = np.float32(r)
                out[y, x, 1] = np.float32(g)
                out[y, x, 2] = np.float32(b)
            else:
                out[y, x, 0] = encode_table[_f32_bits(np.float32(r)) >> _U8_TABLE_SHIFT]
                out[y, x, 1] = encode_table[_f32_bits(np.float32(g)) >> _U8_TABLE_SHIFT]
                out[y, x, 2] = encode_table[_f32_bits(np.float32(b)) >> _U8_TABLE_SHIFT]
    return out
