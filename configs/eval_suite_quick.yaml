# A toy-scale evaluation suite for `make train PRESET=quick` (checks the report stage end to end in seconds).
episodes: 2
seconds: 2.0
seed: 123
protocols: [randomized, nominal]
terrains: [hills, stairs_up]
terrain_levels: 2
speeds_mps: [0.5]
push_impulses_ns: [40.0]
latency_ms: [20.0]
friction: [0.5]
payload_kg: [10.0]
noise_scale: [2.0]
