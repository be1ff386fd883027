"""The one way rainify imports usd-core's ``pxr`` modules.

usd-core's libraries run their plugin registration while they are loaded, and that takes the
GIL from inside the dynamic loader. If another thread loads an extension module at the same
moment (the kernel loader of :mod:`compositor._numba` imports ``scipy.linalg`` through numba's
registries), each thread waits for what the other holds: the process hangs for good, as one
CI run of the whole-shot USD export did. So ``pxr`` is imported only here, after the kernel
loader thread (if this process started one) has finished: it runs for ~0.5 s from the job's
start, while the scene's inputs are read, so a USD camera track or export rarely waits at all.
"""

from __future__ import annotations

from types import SimpleNamespace


def usd_modules() -> SimpleNamespace:
    """``pxr``'s ``Usd``, ``UsdGeom``, ``Sdf`` and ``Vt``, imported once no other thread of
    rainify is loading libraries.

    Raises
    ------
    ImportError
        usd-core is not installed.
    """
    from ._numba import finish_loading_kernels

    finish_loading_kernels()
    from pxr import Sdf, Usd, UsdGeom, Vt

    return SimpleNamespace(Usd=Usd, UsdGeom=UsdGeom, Sdf=Sdf, Vt=Vt)
