type: slippery_hills
doc: Hills with a low ground friction N(0.3, 0.1) clipped >= 0.1.
params:
  roughness: {range: [0.0, 0.05], grid: 0.01, default: 0.02, easy: lo, doc: "uniform noise U[-r, r] per vertex (m)"}
  frequency: {range: [0.2, 1.0], grid: 0.1, default: 0.5, easy: lo, doc: "base noise frequency (1/m)"}
  amplitude: {range: [0.2, 3.0], grid: 0.2, default: 1.0, easy: lo, doc: "full scale of the fractal noise (m; raisim zScale): heights span about half of it"}
options:
  tile_size: 8.0
  cell_size: 0.2       # Lee et al. 2020: hills on a 0.2 m grid; roughness is per 0.2 m vertex (docs/design.md §4.1)
  octaves: 5           # fractal Perlin noise as raisim's TerrainGenerator (Lee et al. 2020's simulator)
  gain: 0.45
  lacunarity: 3.0
  footprint: 0.5
  friction: {mean: 0.3, std: 0.1, min: 0.1}
