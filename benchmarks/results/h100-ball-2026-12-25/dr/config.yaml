run:
  run_dir: runs/gpu_session/gpu_run
  seed: 0
  generations: 400
  backend: auto
  physics: warp
  time_budget_min: 5.5
  progress: false
task:
  task: follow-ball
  scene: ers7_ball.xml
  episode_s: 8.0
  init_noise: 0.02
  timestep: 0.004
  alpha: 0.05
  square: signed
robustness:
  latency: none
  latency_cmd_ticks: 0
  latency_sensor_ticks: 0
  dr: true
  dr_torque: 0.2
  dr_speed: 0.1
  dr_kp: 0.35
  dr_armature: 0.4
  dr_friction: 0.5
  dr_payload: 0.12
  dr_slope_deg: 2.0
  dr_com_mm: 10.0
  dr_sensor_noise_deg: 1.0
  dr_latency_cmd_max: 5
  dr_latency_sensor_max: 5
  dr_widen_generations: 0
  obstacle_height_min: 0.0
network:
  max_hidden: 3
  cpg_freq_hz: 3.0
  cpg_alpha: 1.05
  init_controller: experiments/results/ers7_tuned.json
evolution:
  pairing: best
  islands: 24
  migrate_every: 5
  starts: 6
  confirm_starts: 8
  objective: mean-std
  objective_k: 1.0
  objective_q: 0.25
  memory: 4.0
  scan_generations: 1
  rollout_capacity: 0.8
  slots: 112
  mean_size: 56.0
  initial_size: 56
  gamma: 2.0
  cost_neuron: 2.5
  cost_synapse: 0.5
  variation: gentle
  coord_weight_limit: 0.08
  leg_p_w: 0.3
  leg_sigma_w: 0.2
  leg_p_b: null
  leg_sigma_b: 0.1
tuning:
  tune_iterations: 0
  tune_pop: 512
  tune_sigma: 0.2
  tune_lr: 0.1
  tune_episode_s: 5.0
  tune_episodes: 2
  tune_dr_nominal: true
  tune_score_k: 0.0
  tune_select: final
  tune_validate_robots: 16
  tune_validate_every: 10
protocol:
  eval_scene: ers7_ball.xml
  speed_trials: 10
  robustness_trials: 10
  robustness_random: 8
checkpoints:
  checkpoint_every: 10
  keep_checkpoints: 3
