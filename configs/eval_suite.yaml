# The evaluation suite (scripts/evaluate.py --suite configs/eval_suite.yaml --policy A [--policy B ...] --out DIR):
# every policy on the same seeded episodes over each axis below, with each protocol (docs/design.md §9).
episodes: 16
seconds: 10.0
seed: 123
protocols: [randomized, nominal]
# success vs difficulty: each type's difficulty parameter at `terrain_levels` points from the easy end to the top of
# its range (the other parameters as evaluated for the rough teacher: hills roughness 0.03, frequency 0.6;
# steps width 0.3; stairs step width 0.3), 0.6 m/s forward across the features
terrains: [hills, steps, stairs_up, stairs_down]
terrain_levels: 5
# tracking error vs commanded forward speed, flat ground
speeds_mps: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]
# survival vs a lateral push held 5 s mid-episode (Lee et al. 2020: 50 N for 5 s), flat, 0.6 m/s forward
pushes_n: [0.0, 50.0, 100.0, 150.0]
# success and tracking vs foot friction (every foot), payload on the base, and observation noise (x the training
# amplitudes); flat, 0.6 m/s forward
friction: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]
payload_kg: [0.0, 5.0, 10.0, 15.0]
noise_scale: [1.0, 2.0, 3.0]
