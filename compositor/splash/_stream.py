"""The sampler's random stream: counter-based uniforms, the same in numpy and in the kernel.

A sampler call takes one 64-bit key from the caller's ``numpy.random.Generator`` (after the
per-sector counts) and derives every droplet's uniforms from it by counter, SplitMix64-style
(Steele, Lea & Flood, "Fast splittable pseudorandom number generators", OOPSLA 2014): the
n-th 64-bit word of stream ``key`` is ``mix64(key + n * GAMMA)``, with Stafford's "Mix13"
finaliser as ``mix64`` (the output function of SplitMix64, which passes BigCrush). Each word
gives two uniforms from its high and low 32 bits, ``(h + 1/2) 2^-32``, in the open interval
(0, 1), so no logarithm of the sampler ever sees 0.

Assumption (the uniforms' resolution): 2^-32. It bounds what the transforms can reach: a
Box-Muller normal |z| <= 6.8 (the normal's mass beyond is 1e-11), the GEV elevation at its
quantiles 2^-33 and 1 - 2^-33. No sample the sampler makes (tens of millions of droplets
per frame at most, ~1e8 in a test) can resolve either.

Counters, per sampler call (``i``: the droplet's index in the call before any is dropped):

* stream ``key``, words ``2 i`` and ``2 i + 1``: the droplet's four uniforms (u0 and u2 from
  the first, u1 and u3 from the second; see ``sampler._draw_block``);
* stream ``redraw_key(key)``, word ``i R + j``: candidate j < R = ``max_resample`` of a
  direction into the surface (azimuth inside its sub-bin from the high half, elevation from
  the low half);
* stream ``speed_key(key)``, word ``i``: a non-positive speed's redraw (high half).

Every droplet's randomness is a pure function of (key, i), so any part of a call can be
drawn in any order or in parallel and give the same droplets.
"""

from __future__ import annotations

import numpy as np

#: SplitMix64's increment, 2^64 / golden ratio, odd (Steele et al. 2014).
GAMMA = 0x9E3779B97F4A7C15
#: Stafford's Mix13 multipliers, the finaliser of SplitMix64 (and of java.util.SplittableRandom).
MIX_M1 = 0xBF58476D1CE4E5B9
MIX_M2 = 0x94D049BB133111EB
#: Offsets that turn a call's key into the keys of its redraw streams (arbitrary odd constants,
#: the fractional digits of sqrt(2) and sqrt(3)); mixed, so the streams are unrelated.
REDRAW_STREAM = 0x6A09E667F3BCC909
SPEED_STREAM = 0xBB67AE8584CAA73B
#: 2^-32: one unit of a 32-bit half word as a uniform.
HALF_WORD_UNIT = 2.0**-32

_MASK64 = (1 << 64) - 1


def mix64_int(z: int) -> int:
    """Mix13 of one 64-bit Python integer (for the keys; the arrays use :func:`words`)."""
    z &= _MASK64
    z = ((z ^ (z >> 30)) * MIX_M1) & _MASK64
    z = ((z ^ (z >> 27)) * MIX_M2) & _MASK64
    return z ^ (z >> 31)


def redraw_key(key: int) -> int:
    """The key of a call's into-surface redraw stream."""
    return mix64_int(key ^ REDRAW_STREAM)


def speed_key(key: int) -> int:
    """The key of a call's non-positive-speed redraw stream."""
    return mix64_int(key ^ SPEED_STREAM)


def draw_key(rng: np.random.Generator) -> int:
    """One 64-bit key from the caller's Generator (advances it by one 64-bit draw)."""
    return int(rng.integers(0, 1 << 64, dtype=np.uint64, endpoint=False))


def words(key: int, counter) -> np.ndarray:
    """The 64-bit words ``mix64(key + (counter + 1) GAMMA)`` of stream ``key``.

    Parameters
    ----------
    key : int
        The stream's key, 0 <= key < 2^64.
    counter : (...) array_like of int
        Word numbers (>= 0).

    Returns
    -------
    (...) uint64
    """
    c = np.asarray(counter, dtype=np.uint64)
    z = (c + np.uint64(1)) * np.uint64(GAMMA)  # uint64 arithmetic wraps modulo 2^64
    z += np.uint64(key)
    z ^= z >> np.uint64(30)
    z *= np.uint64(MIX_M1)
    z ^= z >> np.uint64(27)
    z *= np.uint64(MIX_M2)
    z ^= z >> np.uint64(31)
    return z


def high_uniform(w: np.ndarray) -> np.ndarray:
    """The uniform in (0, 1) of each word's high 32 bits, float64."""
    return ((w >> np.uint64(32)).astype(np.float64) + 0.5) * HALF_WORD_UNIT


def low_uniform(w: np.ndarray) -> np.ndarray:
    """The uniform in (0, 1) of each word's low 32 bits, float64."""
    return ((w & np.uint64(0xFFFFFFFF)).astype(np.float64) + 0.5) * HALF_WORD_UNIT
