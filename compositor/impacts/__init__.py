"""Splashes in the scene: raindrop and drip impacts on the depth surface, EGSR07 splash droplets
in ballistic flight, crowns, level of detail and the particle / splash-event export (issues 5, 18;
docs/design.md §4, §5, §9).
"""

from ._crowns import CrownBatch
from ._export import (
    ExportSink,
    ParticleTable,
    SplashEventTable,
    particle_table,
    read_ply,
    splash_event_table,
    world_rotation,
)
from ._impacts import EVENT_STRIDE, Impacts
from ._lod import lod_keep_probability, lod_weights
from ._settings import Drip, SplashSettings, load_drips
from ._simulator import CameraMotion, SplashSimulator

__all__ = [
    "EVENT_STRIDE",
    "CameraMotion",
    "CrownBatch",
    "Drip",
    "ExportSink",
    "Impacts",
    "ParticleTable",
    "SplashEventTable",
    "SplashSettings",
    "SplashSimulator",
    "load_drips",
    "lod_keep_probability",
    "lod_weights",
    "particle_table",
    "read_ply",
    "splash_event_table",
    "world_rotation",
]
