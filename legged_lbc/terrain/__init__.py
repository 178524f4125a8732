"""Heightfield terrains, terrain spec strings, MuJoCo hfield glue, vectorised queries and the
particle-filter curriculum (Lee et al. 2020; docs/design.md §4)."""

from legged_lbc.terrain.curriculum import CurriculumConfig, ParticleFilterCurriculum, load_curriculum_config
from legged_lbc.terrain.generators import GENERATORS, Heightfield
from legged_lbc.terrain.mujoco_hfield import add_heightfield, update_heightfield
from legged_lbc.terrain.queries import foot_scan_points, height_at, normal_at, stack_tiles
from legged_lbc.terrain.spec import TerrainSpec, TerrainType, available_terrains, load_terrain_type

__all__ = ["CurriculumConfig", "ParticleFilterCurriculum", "load_curriculum_config", "GENERATORS", "Heightfield",
           "add_heightfield", "update_heightfield", "foot_scan_points", "height_at", "normal_at", "stack_tiles",
           "TerrainSpec", "TerrainType", "available_terrains", "load_terrain_type"]
