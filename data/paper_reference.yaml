# Every number the paper reports, transcribed by hand from "Evaluating Hybrid Rollout for Efficient
# Robotic Simulation" (shared/paper/hybrid_rollout_paper.txt). This file is an input: the notebooks
# compare this run against it; nothing in the report is copied from here except as "paper" columns.
#
# Each entry: the paper section it comes from, the key columns that identify a row, the rows, and
# notes where the paper is ambiguous or inconsistent (with what this project did).

controller_evaluation:
  table: controller_evaluation_vs_paper
  report: "1. Controllers"
  section: "Results: Baseline Controller Performance under Real Environment Interaction"
  keys: [controller, mode]
  rows:
    - {controller: ppo, mode: deterministic, episodes: 300, success_rate: 1.00, reward_mean: -1.680, reward_std: 0.859, length_mean: 2.680, length_std: 0.859}
    - {controller: sac, mode: deterministic, episodes: 300, success_rate: 1.00, reward_mean: -1.603, reward_std: 0.770, length_mean: 2.603, length_std: 0.770}
    - {controller: grpo, mode: deterministic, episodes: 300, success_rate: 0.21, reward_mean: -42.05, reward_std: 16.39}
    - {controller: grpo, mode: grouped, episodes: 300, success_rate: 1.00, reward_mean: -4.420, reward_std: 2.961}
  notes:
    - "The GRPO grouped reward is printed as -4.420 +- 2.961 in 'GRPO Hyperparameter Selection' and as 4.420 +- 2.961 in 'GRPO Policy Performance'. A positive return is impossible under PandaReach's sparse reward (-1 per step), so -4.420 is used."
    - "The paper has no untrained-actor control row; this project adds one (grpo_untrained)."

ppo_sweep:
  table: ppo_sweep_vs_paper
  report: "1. Controllers"
  depends_on: [ppo.sweep_timesteps, ppo.sweep_gammas, ppo.sweep_n_steps]
  section: "Methods: PPO Hyperparameter Sweep"
  keys: [learning_rate]
  rows:
    # "The lowest learning rate (1e-4) was suboptimal, achieving only a 10% success rate"; "configurations
    # using 3e-4 consistently achieved stable convergence and 100% task success". Compared with the mean
    # success over this run's configurations at that learning rate.
    - {learning_rate: 0.0001, success_rate: 0.10}
    - {learning_rate: 0.0003, success_rate: 1.00}
  selected: {learning_rate: 0.0003, gamma: 0.98, n_steps: 1024}

sac_sweep:
  table: sac_sweep_vs_paper
  report: "1. Controllers"
  depends_on: [sac.sweep_timesteps, sac.sweep_gammas, sac.sweep_batch_sizes]
  section: "Methods: SAC Hyperparameter Sweep"
  keys: [statistic]
  rows:
    # "SAC achieved a 100% success rate across all tested configurations": the minimum over the grid.
    - {statistic: min_over_grid, success_rate: 1.00}
  selected: {learning_rate: 0.001, gamma: 0.98, batch_size: 256}

datasets:
  table: world_model_datasets_vs_paper
  report: "2. World models"
  depends_on: [datasets.episodes]
  section: "World Model Learning Framework: Policy-Aligned Dataset Generation"
  keys: [controller]
  rows:
    - {controller: ppo, episodes: 1000, transitions: 125000}
    - {controller: sac, episodes: 1000, transitions: 125000}
    - {controller: grpo, episodes: 300, transitions: 1600, not_comparable: [transitions]}
  notes:
    - "The paper gives approximate counts (~125,000 for PPO and SAC from 1000 episodes of at most 125 steps, ~1,600 for GRPO from 300 episodes). 125,000 = 1000 x 125 means PPO and SAC episodes ran all 125 steps (no end on success); ~1,600 / 300 = ~5 steps per episode means GRPO episodes ended on success. This project makes the choice one parameter, datasets.stop_on_success, the same for every controller (default: False, every episode runs max_steps), because the hybrid rollouts run fixed horizons past the goal and their model must have seen that regime."

world_model_one_step:
  table: world_model_one_step_vs_paper
  report: "2. World models"
  section: "Results: World Model Prediction Accuracy"
  keys: [controller, axis]
  rows:
    - {controller: ppo, axis: x, r2: 0.9903, mse: 0.000008}
    - {controller: ppo, axis: y, r2: 0.9847, mse: 0.000015}
    - {controller: ppo, axis: z, r2: 0.9831, mse: 0.000013}
    - {controller: sac, axis: x, r2: 0.9874, mse: 0.000009}
    - {controller: sac, axis: y, r2: 0.9905, mse: 0.000008}
    - {controller: sac, axis: z, r2: 0.9775, mse: 0.000015}
    - {controller: grpo, axis: x, r2: 0.8709, mse: 0.000065}
    - {controller: grpo, axis: y, r2: 0.7391, mse: 0.000129}
    - {controller: grpo, axis: z, r2: 0.6896, mse: 0.000159}
  notes:
    - "The protocol says 'minimum delta threshold = 0.005' and the text 'near-stationary transitions (|delta| < 0.05) were filtered'. A step moves the end-effector by at most about 0.05 m x |a| x ~0.5, so a 0.05 m filter would drop almost every transition; this project uses 0.005 (validation.delta_filter) and shows both."

drift:
  table: drift_vs_paper
  report: "2. World models"
  section: "Results: Long-Horizon Prediction Stability, Step Count vs. Euclidean Drift"
  keys: [controller]
  rows:
    # PPO: plateau 0.006-0.009 m over steps 6-30, never above 0.05 or 0.10; SAC: plateau 0.005-0.008 m;
    # GRPO: crosses 0.05 m near step 12 and 0.10 m near step 22, 0.1558 m at step 30 (std 0.2035).
    # Early values: PPO "initial drift ~0.003 m (steps 1-3)", SAC "initial drift ~0.0025 m"; GRPO 0.0073 m at
    # step 1, 0.0259 m at step 3, std 0.0035 m at step 1 and 0.2035 m at step 30.
    - {controller: ppo, drift_at_step_1: 0.003, drift_at_last_step: 0.009}
    - {controller: sac, drift_at_step_1: 0.0025, drift_at_last_step: 0.008}
    - {controller: grpo, first_step_above_0.05m: 12, first_step_above_0.10m: 22, drift_at_step_1: 0.0073, drift_at_step_3: 0.0259, drift_at_last_step: 0.1558, drift_std_at_step_1: 0.0035, drift_std_at_last_step: 0.2035}
  notes:
    - "For PPO and SAC the paper gives the plateau as a range (0.006-0.009 m, 0.005-0.008 m); its upper end is used as the step-30 value. Neither crosses 0.05 m or 0.10 m in the paper."

imagination:
  table: imagination_vs_paper
  report: "2. World models"
  section: "Results: Long-Horizon Prediction Stability, Imagination-Only Rollout Performance"
  keys: [controller, horizon]
  rows:
    - {controller: ppo, horizon: 5, initial_distance: 0.154, final_distance: 0.088, reduction: 0.066, success_rate: 0.182}
    - {controller: ppo, horizon: 10, final_distance: 0.534, reduction: -0.380}
    - {controller: ppo, horizon: 30, final_distance: 41.639}
    - {controller: sac, horizon: 5, initial_distance: 0.156, final_distance: 0.058, reduction: 0.098, success_rate: 0.460}
    - {controller: sac, horizon: 10, final_distance: 0.424, reduction: -0.270}
    - {controller: sac, horizon: 30, final_distance: 30.097}
    - {controller: grpo, horizon: 5, initial_distance: 0.1525, final_distance: 0.0594, reduction: 0.0931, success_rate: 0.414}
    - {controller: grpo, horizon: 10, final_distance: 0.0565, reduction: 0.0995, success_rate: 0.471}
    - {controller: grpo, horizon: 20, final_distance: 0.0894, reduction: 0.0632, success_rate: 0.337}
    - {controller: grpo, horizon: 30, final_distance: 0.1813, reduction: -0.0283, success_rate: 0.316}
  notes:
    - "PPO at H = 30: 'success rates remaining below 10%' (no exact value). Distances are measured on the imagined state (the only state an imagination-only rollout has); this project adds the simulator replay of the same actions."

step_cost:
  table: step_cost_vs_paper
  report: "3. Hybrid rollout"
  section: "Results: Hybrid Rollout Performance, Synchronization Interval vs Inference Time"
  keys: [controller]
  rows:
    - {controller: ppo, world_model_ms: 0.087, world_model_ms_std: 0.003, simulator_ms: 1.536, simulator_ms_std: 0.028}
    - {controller: sac, world_model_ms: 0.087, world_model_ms_std: 0.002, simulator_ms: 1.542, simulator_ms_std: 0.009}
    - {controller: grpo, world_model_ms: 0.083, world_model_ms_std: 0.004, simulator_ms: 1.531, simulator_ms_std: 0.013}
  notes:
    - "Absolute times come from another machine (Intel i7-10750H); only ratios are comparable. The paper's ratio is about 18x."

hybrid_runtime:
  table: hybrid_runtime_vs_paper
  report: "3. Hybrid rollout"
  section: "Results: Hybrid Rollout Performance, Synchronization Interval vs Inference Time"
  keys: [controller, horizon, sync_interval]
  rows:
    - {controller: ppo, horizon: 500, sync_interval: 1, runtime_ms_mean: 796.87, runtime_ms_std: 17.52}
    - {controller: ppo, horizon: 500, sync_interval: 100, runtime_ms_mean: 303.20, runtime_ms_std: 9.41, speedup: 2.63}
    - {controller: sac, horizon: 500, sync_interval: 1, runtime_ms_mean: 1239.46, runtime_ms_std: 29.92}
    - {controller: sac, horizon: 500, sync_interval: 100, runtime_ms_mean: 371.04, runtime_ms_std: 10.32, speedup: 3.34}
    - {controller: grpo, horizon: 500, sync_interval: 1, runtime_ms_mean: 910.60, runtime_ms_std: 19.31}
    - {controller: grpo, horizon: 500, sync_interval: 100, runtime_ms_mean: 381.66, runtime_ms_std: 8.95, speedup: 2.39}
  notes:
    - "Absolute runtimes depend on the machine; speedups are the comparable quantity."

table2:
  table: table2_vs_paper
  report: "3. Hybrid rollout"
  section: "Baseline Configuration and Table 2"
  keys: [controller, method]
  rows:
    - {controller: ppo, method: coarse_timestep, interval: 20, success_rate: 0.46, speedup: 1.10}
    - {controller: ppo, method: hybrid_rollout, interval: 20, success_rate: 1.00, speedup: 2.63, not_comparable: [speedup]}
    - {controller: sac, method: coarse_timestep, interval: 20, success_rate: 0.80, speedup: 1.26}
    - {controller: sac, method: hybrid_rollout, interval: 20, success_rate: 1.00, speedup: 3.34, not_comparable: [speedup]}
    - {controller: grpo, method: coarse_timestep, interval: 20, success_rate: 0.05, speedup: 1.14}
    - {controller: grpo, method: hybrid_rollout, interval: 20, success_rate: 1.00, speedup: 2.39, not_comparable: [speedup]}
  notes:
    - "Table 2's hybrid speedups at N = 20 (2.63x, 3.34x, 2.39x) are the paper's N = 100 speedups at T = 500 from the text; the paper does not report speedups at N = 20. This run reports its own N = 20 speedups."
    - "The paper's frame-skip speedups (1.10-1.26x at k = 20) fit action repeat (only policy calls saved), which this project implements; frame skip 1 success is 1.00 for PPO and SAC and 0.02-0.05 for GRPO across all k in the paper."

frame_skip:
  table: frame_skip_vs_paper
  report: "3. Hybrid rollout"
  section: "Baseline Configuration"
  keys: [controller, frame_skip]
  rows:
    - {controller: ppo, frame_skip: 1, any_time_success: 1.00}
    - {controller: ppo, frame_skip: 20, any_time_success: 0.46}
    - {controller: sac, frame_skip: 1, any_time_success: 1.00}
    - {controller: sac, frame_skip: 20, any_time_success: 0.80}
    - {controller: grpo, frame_skip: 20, any_time_success: 0.05}

table5:
  table: table5_vs_paper
  report: "3. Hybrid rollout"
  section: "Results: Hybrid Rollout Performance, Table 5"
  keys: [controller, sync_interval]
  rows:
    - {controller: ppo, sync_interval: 10, any_time_success: 1.0, final_state_success: 0.18, final_distance_mean: 0.441}
    - {controller: ppo, sync_interval: 100, any_time_success: 1.0, final_state_success: 0.16, final_distance_mean: 4.92e7}
    - {controller: sac, sync_interval: 10, any_time_success: 1.0, final_state_success: 0.45, final_distance_mean: 0.058}
    - {controller: sac, sync_interval: 100, any_time_success: 1.0, final_state_success: 0.25, final_distance_mean: 2.47e5}
    - {controller: grpo, sync_interval: 10, any_time_success: 1.0, final_state_success: 0.10, final_distance_mean: 0.480}
    - {controller: grpo, sync_interval: 100, any_time_success: 1.0, final_state_success: 0.10, final_distance_mean: 4.83e6}
  notes:
    - "The paper does not state the rollout length of its success benchmark; this run uses hybrid.reference_horizon. The text cites a 'Table 7' for final-state success that the paper does not contain; Table 5 is the only such table."
    - "PPO reward: -1.05 at N = 10 and -1060 at N = 100 (text)."

hybrid_reward:
  table: hybrid_reward_vs_paper
  report: "3. Hybrid rollout"
  section: "Results: Hybrid Rollout Performance, Synchronization Interval vs Success Rate"
  keys: [controller, sync_interval]
  rows:
    - {controller: ppo, sync_interval: 10, reward_mean: -1.05}
    - {controller: ppo, sync_interval: 100, reward_mean: -1060}

statistics:
  table: hybrid_statistics_vs_paper
  report: "3. Hybrid rollout"
  section: "Results: Statistical Comparison Across Controllers"
  keys: [pair]
  rows:
    - {pair: ppo vs sac, welch_p_below: 0.001, mannwhitney_p_below: 0.001}
    - {pair: ppo vs grpo, welch_p_below: 0.001, mannwhitney_p: 0.74}
    - {pair: sac vs grpo, welch_p_below: 0.001, mannwhitney_p_below: 0.001}

configuration:
  section: "Methods (sweeps, final controllers, GRPO, world model) and Experimental Design"
  report: "1. Controllers / 2. World models / 3. Hybrid rollout"
  keys: [parameter]
  # Every setting the paper states, against the profile this run used (an exact match is "reproduced").
  rows:
    - {parameter: ppo.sweep_timesteps, value: 200000}
    - {parameter: ppo.learning_rate, value: 0.0003}
    - {parameter: ppo.gamma, value: 0.98}
    - {parameter: ppo.n_steps, value: 1024}
    - {parameter: ppo.final_timesteps, value: 500000}
    - {parameter: sac.sweep_timesteps, value: 200000}
    - {parameter: sac.learning_rate, value: 0.001}
    - {parameter: sac.gamma, value: 0.98}
    - {parameter: sac.batch_size, value: 256}
    - {parameter: sac.final_timesteps, value: 500000}
    - {parameter: grpo.learning_rate, value: 0.0001}
    - {parameter: grpo.n_steps, value: 4096}
    - {parameter: grpo.batch_size, value: 512}
    - {parameter: grpo.n_epochs, value: 10}
    - {parameter: grpo.gamma, value: 0.98}
    - {parameter: grpo.gae_lambda, value: 0.95}
    - {parameter: grpo.ent_coef, value: 0.01}
    - {parameter: grpo.clip_range, value: 0.2}
    - {parameter: grpo.vf_coef, value: 0.5}
    - {parameter: grpo.group_size, value: 16}
    - {parameter: grpo.top_k, value: 3}
    - {parameter: grpo.step_scale, value: 0.05}
    - {parameter: grpo.final_timesteps, value: 100000}
    - {parameter: grpo.eval_freq, value: 10000}
    - {parameter: grpo.eval_episodes, value: 25}
    - {parameter: evaluation.episodes, value: 300}
    - {parameter: datasets.episodes, value: 1000}
    - {parameter: datasets.grpo_episodes, value: 300}
    - {parameter: datasets.max_steps, value: 125}
    - {parameter: world_model.epochs, value: 50}
    - {parameter: world_model.batch_size, value: 256}
    - {parameter: world_model.learning_rate, value: 0.001}
    - {parameter: validation.one_step_episodes, value: 250}
    - {parameter: validation.drift_trials, value: 100}
    - {parameter: validation.drift_horizon, value: 30}
    - {parameter: validation.imagination_trials, value: 1000}
    - {parameter: hybrid.timing_runs, value: 10}
    - {parameter: hybrid.success_episodes, value: 300}
    - {parameter: hybrid.comparison_interval, value: 20}
    - {parameter: hybrid.statistics_interval, value: 100}

# The paper's known inconsistencies, and what this project did about each.
inconsistencies:
  - {issue: "small-delta filter", paper: "'minimum delta threshold = 0.005' (protocol) vs '|delta| < 0.05 filtered' (text)", this_project: "0.005 (validation.delta_filter); both filters shown in section 2 (a 0.05 m filter would drop almost every transition)"}
  - {issue: "GRPO grouped reward sign", paper: "-4.420 +- 2.961 (GRPO Hyperparameter Selection) and 4.420 +- 2.961 (GRPO Policy Performance)", this_project: "-4.420: a positive return is impossible with PandaReach's -1-per-step sparse reward"}
  - {issue: "Table 7", paper: "the text cites 'Table 7' for final-state success; the paper has no Table 7", this_project: "Table 5 is the only final-state success table; it is compared in section 3"}
  - {issue: "Table 2 hybrid speedups", paper: "Table 2's hybrid rollout speedups at N = 20 (2.63x, 3.34x, 2.39x) equal the text's N = 100 speedups at T = 500", this_project: "this run reports its own N = 20 speedups in Table 2; the scorecard marks those three numbers not comparable and compares the N = 100 values in hybrid_runtime"}
  - {issue: "dataset sizes", paper: "~125,000 transitions for PPO/SAC (1000 episodes x 125 steps: no end on success) vs ~1,600 for GRPO (300 episodes: ~5 steps, ends on success)", this_project: "one rule for every controller, datasets.stop_on_success = False (every episode runs max_steps), because hybrid rollouts run past the goal; GRPO's count is therefore not comparable"}
  - {issue: "success-benchmark horizon", paper: "the rollout length T of Tables 2 and 5 is not stated", this_project: "hybrid.reference_horizon = 100"}
