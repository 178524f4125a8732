# The evaluation suite (scripts/evaluate.py --suite configs/eval_suite.yaml --policy A [--policy B ...] --out DIR):
# every policy on the same seeded episodes over each axis below, with each protocol (docs/design.md §9).
episodes: 16
seconds: 10.0
seed: 123
protocols: [randomized, nominal]
# every row: success (no fall and progress >= half the commanded distance) and tracking error
# success vs difficulty: each type's difficulty parameter at `terrain_levels` points from the easy end to the top of
# its range (the other parameters as evaluated for the rough teacher: hills roughness 0.03, frequency 0.6;
# steps width 0.3; stairs step width 0.3), 0.6 m/s forward across the features
terrains: [hills, steps, stairs_up, stairs_down]
terrain_levels: 5
# tracking error vs commanded forward speed, flat ground
speeds_mps: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]
# lateral push impulses mid-episode [N·s], each a force of impulse / push_duration_s held push_duration_s (0.5 s:
# up to 150 N·s the 300 N stay below what the feet hold at friction 0.7, 0.7 x 52 kg x 9.81 = 357 N; 200 and 250 N·s
# slide the feet, and policies differ in how they recover; 5 s holds beyond the grip only measure the grip, and
# 0.25 s pushes up to 100 N·s left every learned policy standing, measured), flat, 0.6 m/s forward
push_impulses_ns: [0.0, 50.0, 100.0, 150.0, 200.0, 250.0]
push_duration_s: 0.5
# vs foot friction (every foot), payload on the base and observation noise (x the training amplitudes); flat,
# 0.6 m/s forward
friction: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]
payload_kg: [0.0, 5.0, 10.0, 15.0]
noise_scale: [1.0, 2.0, 3.0]
# vs sensing-to-actuation latency (half observation, half action delay); flat, random commands (the walking
# criterion's)
latency_ms: [0.0, 10.0, 20.0, 40.0]
# drives the policy was not trained on, in place of its own actuator ("real robot" rows: flat with random commands,
# stairs 0.10 m up): the two real-data ANYmal C drive nets of ../shared/reference/actuators/ (fetch them from their
# upstreams, see that folder's README; `drives: []` skips these axes)
drives:
  - reference_mlp:../shared/reference/actuators/anymal_c_sea_mlp.txt
  - reference_lstm:../shared/reference/actuators/anydrive_v3_lstm.pt
# rows that decide comparisons (docs/design.md §9): the rough teacher's acceptance rows, the hard end, and one push
# and latency row, each with deciding_episodes episodes (the rest: `episodes`, for the plots)
deciding: [hills=1.0, hills=1.6, steps=0.1, steps=0.25, stairs_up=0.12, stairs_up=0.16, stairs_up=0.2,
           stairs_down=0.12, push=200, latency=20]
deciding_episodes: 64
