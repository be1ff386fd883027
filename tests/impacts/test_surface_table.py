"""The landing search's per-pixel surface table (impacts._ballistics._surface_table)."""

from __future__ import annotations

import threading
import types

import numpy as np

from compositor.impacts import _ballistics


def _geometry(h=300, w=500, seed=3):
    rng = np.random.default_rng(seed)
    return types.SimpleNamespace(
        normals_cam=rng.standard_normal((h, w, 3)).astype(np.float32),
        points_cam_m=(rng.standard_normal((h, w, 3)) * 20).astype(np.float32),
        depth_m=(rng.random((h, w)) * 50).astype(np.float32),
    )


def test_the_banded_table_is_the_whole_frame_formula_bit_for_bit(monkeypatch):
    # 150,000 rows in bands of 4096 (the last one partial): the same floats as the table
    # computed for the whole frame at once, as it was before the bands
    monkeypatch.setattr(_ballistics, "_TABLE_BAND_ROWS", 4096)
    g = _geometry()
    table = _ballistics._surface_table(g)
    n = g.normals_cam.reshape(-1, 3).astype(np.float64)
    p = g.points_cam_m.reshape(-1, 3).astype(np.float64)
    assert table.dtype == np.float32 and table.shape == (n.shape[0], 5)
    assert np.array_equal(table[:, :3], n.astype(np.float32))
    assert np.array_equal(table[:, 3], np.sum(n * p, axis=1).astype(np.float32))
    assert np.array_equal(table[:, 4], g.depth_m.reshape(-1))
    # and n . P itself, against einsum (another summation): within one float32 rounding
    ref = np.einsum("ij,ij->i", n, p)
    assert np.allclose(table[:, 3], ref, rtol=6e-8, atol=1e-6)


def test_two_threads_asking_at_once_share_one_table(monkeypatch):
    # the first frame's two birth threads ask for the table of the same geometry at once:
    # it is built once (one band loop) and both get that one array
    g = _geometry(seed=4)
    built = []
    real_empty = np.empty

    def counting_empty(shape, dtype=float, *args, **kwargs):
        if isinstance(shape, tuple) and len(shape) == 2 and shape[1] == 5:
            built.append(shape)
        return real_empty(shape, dtype, *args, **kwargs)

    monkeypatch.setattr(_ballistics.np, "empty", counting_empty)
    barrier = threading.Barrier(2)
    got = []

    def ask():
        barrier.wait()
        got.append(_ballistics._surface_table(g))

    threads = [threading.Thread(target=ask) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 2 and got[0] is got[1]
    assert len(built) == 1


def test_the_cache_keeps_the_last_few_geometries_only(monkeypatch):
    # a depth sequence or a moving camera makes a geometry per frame and each entry holds its
    # geometry alive: the cache keeps the _TABLE_CACHE_SIZE most recently used (it used to keep
    # up to 9 before dropping all, ~1 GB at 1080p)
    monkeypatch.setattr(_ballistics, "_TABLE_CACHE", type(_ballistics._TABLE_CACHE)())
    geometries = [_geometry(8, 9, seed) for seed in range(7)]
    tables = [_ballistics._surface_table(g) for g in geometries]
    cache = _ballistics._TABLE_CACHE
    assert len(cache) == _ballistics._TABLE_CACHE_SIZE <= 4
    assert [entry[0] for entry in cache.values()] == geometries[-_ballistics._TABLE_CACHE_SIZE :]
    # the most recently used stays: asking for the oldest kept one moves it to the end
    oldest = geometries[-_ballistics._TABLE_CACHE_SIZE]
    assert _ballistics._surface_table(oldest) is tables[-_ballistics._TABLE_CACHE_SIZE]
    _ballistics._surface_table(_geometry(8, 9, 99))
    assert any(entry[0] is oldest for entry in cache.values())
