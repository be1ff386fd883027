"""Recycled memory for large short-lived arrays: the splash sampler's outputs, the deposition's
droplets in walk order (``gl._paths``).

A 100,000-impact wood run writes ~3 GB of droplet columns. Fresh numpy arrays of that size
are new pages from the kernel, and on the development VM the first touch of a page (a page
fault and the kernel zeroing it) costs ~0.5 ns per byte: 40 ns per droplet, more than the
droplet's arithmetic (issue 17's profile). The sampler's outputs are short-lived (the splash
simulation concatenates them into its own arrays at once, the fitting and the plots reduce
them), so the sampler carves them from a block of this pool instead, and a block whose last
view is gone comes back to the pool and is reused, already paged in, by the next call.

Lifetime: the output arrays are views of one ``raw`` array per call, itself a view of the
block through two views of the ndarray subclass :class:`_Owner`. numpy sets a view's base
to the first array up the chain that owns its data or whose own base is of another type,
so every view of an output (and every view of those) keeps ``raw`` alive, and a
``weakref.finalize`` on ``raw`` gives the block back once no array refers to it any more.
Nothing is ever handed out twice while in use. Free blocks are kept up to
:data:`MAX_FREE_BYTES` (the oldest dropped first).
"""

from __future__ import annotations

import collections
import weakref

import numpy as np

#: Free memory the pool keeps for reuse [bytes]: above one 10,000-impact chunk of the
#: roughest preset (~5M droplets x 72 B), the benchmark's unit, and a few frames' splashes.
MAX_FREE_BYTES = 512 * 1024 * 1024

#: A block is reused for a request of at least this fraction of its size (else a smaller
#: request would pin a much larger block).
MIN_FILL = 0.5

#: A new block is this much larger than the request (and a multiple of 2 MiB, the huge-page
#: size numpy asks the kernel for), so that the next call, a few percent larger or smaller
#: (the droplet counts are random), fits in it.
HEADROOM = 1.125
_HUGE_PAGE = 2 * 1024 * 1024

#: Alignment of each column inside a block [bytes] (a cache line).
ALIGN = 64


class _Owner(np.ndarray):
    """The type of a block's owner view (see the module docstring)."""


_free: collections.deque = collections.deque()  # appends and pops are atomic (thread-safe)


def _give_back(block: np.ndarray) -> None:
    _free.append(block)
    total = sum(b.nbytes for b in list(_free))
    while total > MAX_FREE_BYTES and _free:
        try:
            total -= _free.popleft().nbytes
        except IndexError:  # emptied by another thread
            break


def _take_block(nbytes: int) -> np.ndarray:
    """A free block of at least ``nbytes`` (the smallest that fits), or a new one."""
    best = None
    kept = []
    while True:
        try:
            b = _free.popleft()
        except IndexError:
            break
        fits = nbytes <= b.nbytes and nbytes >= MIN_FILL * b.nbytes
        if fits and (best is None or b.nbytes < best.nbytes):
            if best is not None:
                kept.append(best)
            best = b
        else:
            kept.append(b)
    _free.extend(kept)
    if best is not None:
        return best
    size = (
        -(-int(HEADROOM * nbytes) // _HUGE_PAGE) * _HUGE_PAGE if nbytes > _HUGE_PAGE else max(int(nbytes), 1)
    )
    return np.empty(size, np.uint8)


def columns(n: int, specs) -> dict[str, np.ndarray]:
    """Uninitialised arrays of ``n`` rows carved from one recycled block.

    Parameters
    ----------
    n : int
        Rows.
    specs : sequence of (name, dtype, width)
        One column per entry: shape ``(n,)`` for width 0, ``(n, width)`` otherwise.

    Returns
    -------
    dict
        name -> array (C-contiguous, writable; the block returns to the pool when every
        array taken from it, and every view of one, is gone).
    """
    layout = []
    offset = 0
    for name, dtype, width in specs:
        dt = np.dtype(dtype)
        shape = (n,) if width == 0 else (n, width)
        size = dt.itemsize * int(np.prod(shape))
        layout.append((name, dt, shape, offset, size))
        offset += -(-size // ALIGN) * ALIGN
    block = _take_block(offset + ALIGN)
    raw = block.view(_Owner).view(_Owner).view(np.ndarray)
    weakref.finalize(raw, _give_back, block).atexit = False  # nothing to give back at exit
    start = (-raw.ctypes.data) % ALIGN
    out = {}
    for name, dt, shape, off, size in layout:
        out[name] = raw[start + off : start + off + size].view(dt).reshape(shape)
    return out
