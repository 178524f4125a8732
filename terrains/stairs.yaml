type: stairs
doc: Straight stairs along +x from a flat spawn landing; 'down' starts on the top landing.
params:
  step_width: {range: [0.1, 0.5], grid: 0.05, default: 0.3, easy: hi, doc: "tread depth (m), whole cells"}
  step_height: {range: [0.02, 0.2], grid: 0.02, default: 0.1, easy: lo, doc: "rise per step (m), exact"}
  direction: {choices: [up, down], default: up}
options:
  tile_size: 8.0
  cell_size: 0.05       # 5 cm cells: 1.75x faster contacts than 2.5 cm; a riser is a 5 cm ramp (docs/design.md §4.1)
  spawn_x: -3.0         # spawn at (spawn_x, 0), facing +x
  landing: 1.0          # flat landing ahead of the spawn before the first step (m)
  top_landing: 1.0      # flat landing at the far end (m)
  footprint: 0.5
  friction: {mean: 0.7, std: 0.2, min: 0.1}
