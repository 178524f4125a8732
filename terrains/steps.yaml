type: steps
doc: Random square blocks of side `width` with heights U[0, height]; a flat pad at z = 0 around the spawn.
params:
  width: {range: [0.1, 0.5], grid: 0.05, default: 0.3, easy: hi, doc: "block side (m), rounded to whole cells"}
  height: {range: [0.05, 0.3], grid: 0.025, default: 0.1, easy: lo, doc: "max block height (m)"}
options:
  tile_size: 8.0
  cell_size: 0.05       # 5 cm cells: 1.75x faster contacts than 2.5 cm (docs/design.md §4.1)
  spawn_pad: 0.5        # half-size (m) of the flat spawn pad
  footprint: 0.5
  friction: {mean: 0.7, std: 0.2, min: 0.1}
