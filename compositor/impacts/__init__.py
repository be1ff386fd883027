"""Splashes in the scene: raindrop and drip impacts on the depth surface, EGSR07 splash droplets
in ballistic flight, crowns, level of detail and particle export (issue 5; docs/design.md §4, §5, §9).
"""

from ._export import ParticleTable, read_ply, write_particles, write_particles_csv, write_particles_ply
from ._impacts import EVENT_STRIDE, Impacts
from ._lod import lod_keep_probability, lod_weights
from ._settings import Drip, SplashSettings, load_drips
from ._simulator import CrownBatch, DeferredParticleTable, SplashSimulator

__all__ = [
    "EVENT_STRIDE",
    "CrownBatch",
    "DeferredParticleTable",
    "Drip",
    "Impacts",
    "ParticleTable",
    "SplashSettings",
    "SplashSimulator",
    "load_drips",
    "lod_keep_probability",
    "lod_weights",
    "read_ply",
    "write_particles",
    "write_particles_csv",
    "write_particles_ply",
]
