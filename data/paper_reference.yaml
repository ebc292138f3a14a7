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
  depends_on: [ppo.sweep_timesteps, ppo.sweep_learning_rates, ppo.sweep_gammas, ppo.sweep_n_steps]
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
  depends_on: [sac.sweep_timesteps, sac.sweep_learning_rates, sac.sweep_gammas, sac.sweep_batch_sizes]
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
  choices:
    - {rows: {controller: grpo}, note: "GRPO's world model trains on {datasets.grpo_episodes} episodes x {datasets.max_steps} steps (every episode runs datasets.max_steps, datasets.stop_on_success = false), not the paper's ~1,600 transitions from episodes that ended on success"}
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
    - "The protocol says 'minimum delta threshold = 0.005' and the text 'near-stationary transitions (|delta| < 0.05) were filtered'. This project uses 0.005 (validation.delta_filter); the table world_model_one_step_filters shows R^2 under no filter, 0.005 and 0.05 with the share of transitions each keeps (the evidence for the choice)."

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
    - {controller: ppo, drift_at_step_1: 0.003}
    - {controller: sac, drift_at_step_1: 0.0025}
    - {controller: grpo, first_step_above_0.05m: 12, first_step_above_0.10m: 22, drift_at_step_1: 0.0073, drift_at_step_3: 0.0259, drift_at_last_step: 0.1558, drift_std_at_step_1: 0.0035, drift_std_at_last_step: 0.2035}
  notes:
    - "For PPO and SAC the paper gives the plateau as a range (0.006-0.009 m over steps 6-30, 0.005-0.008 m over steps 4-30), not a step-30 value: the stated items ppo_drift_plateau and sac_drift_plateau score this run's span over those steps against the range. Neither crosses 0.05 m or 0.10 m in the paper."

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
  choices:
    - {note: "T is not stated by the paper; this run reads T = {hybrid.reference_horizon} (hybrid.reference_horizon); the paper's 'T = 500 and N = 100 ... 100 percent success' (line 713) hints at T = 500"}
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
  choices:
    - {note: "T is not stated by the paper; this run reads T = {hybrid.reference_horizon} (hybrid.reference_horizon); the paper's 'T = 500 and N = 100 ... 100 percent success' (line 713) hints at T = 500"}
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
  choices:
    - {note: "T is not stated by the paper; this run reads T = {hybrid.reference_horizon} (hybrid.reference_horizon); the paper's 'T = 500 and N = 100 ... 100 percent success' (line 713) hints at T = 500"}
  keys: [controller, sync_interval]
  rows:
    - {controller: ppo, sync_interval: 10, reward_mean: -1.05}
    - {controller: ppo, sync_interval: 100, reward_mean: -1060, not_comparable: [reward_mean]}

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

# Every other value the paper states (transcribed line by line; `line` is the line in
# shared/paper/hybrid_rollout_paper.txt), each on the scorecard:
# - a setting: `parameter` (a profile parameter, compared with this run's profile and the paper profile),
#   `code` ('module:expression', a value the code carries), or `unmapped` (why nothing carries it);
# - a result: `table` (a table of this run), `where` (a row filter; {low, high} is an inclusive range),
#   `column`, `aggregate` (one, min, max, mean), or `unmapped`.
# `paper` is a number, a text, a list, or {low, high} (a stated range or bound: inside it is reproduced).
# `depends_on`: budgets that, cut by a profile, make the row not comparable; `choice`: a reading of the
# paper's text this project had to choose (shown beside the number); `comment`: the transcriber's notes.
stated:
  - id: max_hybrid_speedup
    kind: result
    report: 3. Hybrid rollout
    paper: 3.34
    quote: speedups of up to 3.34x compared to pure physics-based execution
    line: 5
    table: hybrid_runtime
    where: {}
    column: speedup
    aggregate: max
    depends_on: [hybrid.sync_intervals, hybrid.timing_horizons, hybrid.timing_runs]
    comment: 'The number equals SAC''s N = 100, T = 500 speedup (scored in hybrid_runtime); this item scores the ''up to''
      claim: the largest speedup over every controller, T and N. Restated at lines 27 (''up to 3.34x faster execution''),
      802 and 815.'
  - id: success_threshold
    kind: setting
    report: 1. Controllers
    paper: 0.05
    quote: the Euclidean distance between the end-effector and the target must be less than 0.05 meters
    line: 52
    code: hr.envs:SUCCESS_THRESHOLD
    comment: 'grep SUCCESS_THRESHOLD: src/hr/envs.py ''SUCCESS_THRESHOLD = 0.05  # m, eq. 1 of the paper; panda-gym''s
      distance_threshold''. Restated as eq. 1 (line 54) and eq. 13 (line 355). The controller evaluation itself uses panda-gym''s
      info[''is_success''] (its task''s distance_threshold, 0.05).'
  - id: controllers
    kind: setting
    report: 1. Controllers
    paper: [ppo, sac, grpo]
    quote: three independent controllers were trained in the PandaReach-v3 environment
    line: 60
    parameter: run.controllers
    comment: The count (three) with the names that follow (PPO, SAC, GRPO).
  - id: ppo_sweep_learning_rates
    kind: setting
    report: 1. Controllers
    paper: [0.0001, 0.0003, 0.001]
    quote: learning rates of 1×10^{-4} , 3×10^{-4} , and 1×10^{-3}
    line: 82
    parameter: ppo.sweep_learning_rates
  - id: ppo_sweep_gammas
    kind: setting
    report: 1. Controllers
    paper: [0.95, 0.98, 0.99]
    quote: discount factors of 0.95, 0.98, and 0.99
    line: 82
    parameter: ppo.sweep_gammas
  - id: ppo_sweep_n_steps
    kind: setting
    report: 1. Controllers
    paper: [1024, 2048, 4096]
    quote: rollout horizons of 1024, 2048, and 4096
    line: 82
    parameter: ppo.sweep_n_steps
  - id: sac_sweep_learning_rates
    kind: setting
    report: 1. Controllers
    paper: [0.0001, 0.0003, 0.001]
    quote: learning rates of 1×10^{-4} , 3×10^{-4} , and 1×10^{-3}
    line: 106
    parameter: sac.sweep_learning_rates
  - id: sac_sweep_gammas
    kind: setting
    report: 1. Controllers
    paper: [0.95, 0.98, 0.99]
    quote: discount factors of 0.95, 0.98, and 0.99
    line: 106
    parameter: sac.sweep_gammas
  - id: sac_sweep_batch_sizes
    kind: setting
    report: 1. Controllers
    paper: {low: 128, high: 512}
    quote: batch sizes ranging from 128 to 512
    line: 106
    parameter: sac.sweep_batch_sizes
    comment: The paper gives only the range's ends, not the grid; the profile uses [128, 256, 512] (the selected 256 in
      the middle). Compare min and max of the parameter with low and high.
  - id: grpo_top_k_tried
    kind: setting
    report: 1. Controllers
    paper: [1, 3, 5]
    quote: Preliminary experiments evaluated top-k values of 1, 3, and 5
    line: 146
    unmapped: preliminary tuning the paper did without a formal sweep; no profile parameter holds a top-k grid (only grpo.top_k
      = 3, the selected value, already scored)
  - id: grpo_group_sizes_tried
    kind: setting
    report: 1. Controllers
    paper: {low: 4, high: 32}
    quote: Group sizes between 4 and 32
    line: 150
    unmapped: iterative empirical tuning; no profile parameter holds a group-size grid (only grpo.group_size = 16, already
      scored)
  - id: grpo_learning_rates_tried
    kind: setting
    report: 1. Controllers
    paper: {low: 1.0e-05, high: 0.001}
    quote: learning rates between 1×10^{-3} and 1×10^{-5} were evaluated empirically
    line: 150
    unmapped: iterative empirical tuning; no profile parameter holds a GRPO learning-rate grid (only grpo.learning_rate
      = 0.0001, already scored)
  - id: world_model_input_dim
    kind: setting
    report: 2. World models
    paper: 6
    quote: 'input dimension: 6'
    line: 218
    code: hr.world_model:WorldModel().net[0].in_features
    comment: 'Found by reading src/hr/world_model.py: in_dim = len(INPUTS[inputs]) with INPUTS[''position''] = FEATURES
      = STATE + ACTION (eq. 8); len(hr.world_model.FEATURES) is also 6. Evaluates to 6.'
  - id: world_model_hidden
    kind: setting
    report: 2. World models
    paper: [256, 256]
    quote: two hidden layers of size 256 with ReLU activation
    line: 219
    parameter: world_model.hidden
    comment: Also Table 1 'MLP (256,256)' (line 244).
  - id: world_model_activation
    kind: setting
    report: 2. World models
    paper: ReLU
    quote: two hidden layers of size 256 with ReLU activation
    line: 219
    code: hr.world_model:type(WorldModel().net[1]).__name__
    comment: Not numeric. WorldModel.__init__ builds [nn.Linear, nn.ReLU()] per hidden layer (grep ReLU src/hr/world_model.py);
      evaluates to 'ReLU'. Table 1 (line 245) repeats it; table1_model_configuration writes the literal string 'ReLU',
      not read from the model.
  - id: world_model_output_dim
    kind: setting
    report: 2. World models
    paper: 3
    quote: 'output dimension: 3'
    line: 220
    code: hr.world_model:WorldModel().net[-1].out_features
    comment: WorldModel.__init__ hard-codes out_dim = 3 (no named constant); hr.datasets:len(DELTA) is also 3. Evaluates
      to 3.
  - id: world_model_hidden_sizes_tried
    kind: setting
    report: 2. World models
    paper: [128, 256, 512]
    quote: Preliminary experiments compared hidden layer sizes of 128, 256, and 512 units
    line: 222
    unmapped: preliminary comparison; no profile parameter holds a hidden-size grid (world_model.hidden is the selected
      (256, 256))
  - id: world_model_loss
    kind: setting
    report: 2. World models
    paper: MSE
    quote: Mean Squared Error (MSE) loss
    line: 226
    unmapped: 'not numeric, and no named constant: hr.world_model.fit hard-codes loss_fn = nn.MSELoss() (a local)'
    comment: Table 1 (line 246) and line 491 repeat it.
  - id: world_model_optimizer
    kind: setting
    report: 2. World models
    paper: Adam
    quote: Adam optimizer (learning rate = 1e-3)
    line: 227
    unmapped: 'not numeric, and no named constant: hr.world_model.fit hard-codes opt = th.optim.Adam(...) (a local); its
      learning rate is world_model.learning_rate (already scored)'
  - id: frame_skips
    kind: setting
    report: 3. Hybrid rollout
    paper: [1, 2, 5, 10, 20]
    quote: frame-skip values of $\{1, 2, 5, 10, 20\}$
    line: 323
    parameter: hybrid.frame_skips
  - id: grpo_frame_skip_success_low
    kind: result
    report: 3. Hybrid rollout
    paper: 0.02
    quote: GRPO performed poorly across all tested frame skips, remaining between 2 percent and 5 percent success
    line: 327
    table: frame_skip
    where: {controller: grpo}
    column: any_time_success
    aggregate: min
    depends_on: [hybrid.frame_skips, hybrid.frame_skip_episodes]
    choice: read as any-time success over every k, k = 1 included (see the inconsistency 'GRPO at frame skip 1')
    comment: Low end of '2-5 percent' over every k in {1, 2, 5, 10, 20}. k = 20 (0.05) is scored already. The measure is
      read as any-time success, as in paper_reference's frame_skip rows. Note that k = 1 is plain execution, where the
      paper elsewhere reports grouped GRPO at 1.00 (see inconsistencies).
  - id: grpo_frame_skip_success_high
    kind: result
    report: 3. Hybrid rollout
    paper: 0.05
    quote: GRPO performed poorly across all tested frame skips, remaining between 2 percent and 5 percent success
    line: 327
    table: frame_skip
    where: {controller: grpo}
    column: any_time_success
    aggregate: max
    depends_on: [hybrid.frame_skips, hybrid.frame_skip_episodes]
    choice: read as any-time success over every k, k = 1 included (see the inconsistency 'GRPO at frame skip 1')
    comment: High end of '2-5 percent' over every k; see grpo_frame_skip_success_low.
  - id: coarse_timestep_max_speedup
    kind: result
    report: 3. Hybrid rollout
    paper: 1.26
    quote: reaching at most approximately $1.26\times$ speedup
    line: 327
    table: frame_skip
    where: {}
    column: speedup
    aggregate: max
    depends_on: [hybrid.frame_skips, hybrid.timing_runs]
    choice: the paper's T is not stated; the frame-skip timing runs T = 500
    comment: The number equals Table 2's SAC coarse-timestep speedup at k = 20 (scored); this item scores the 'at most'
      claim over every controller and k. frame_skip's speedup is timed at timing_horizon (500 in this run); the paper's
      T is not stated.
  - id: hybrid_success_threshold
    kind: setting
    report: 3. Hybrid rollout
    paper: 0.05
    quote: Any-time success measures whether the end-effector reached within 0.05 m of the goal at any timestep during
      the episode
    line: 357
    code: hr.rollout:SUCCESS_THRESHOLD
    comment: The same sentence gives 0.05 m for final-state success. hr.rollout imports SUCCESS_THRESHOLD from hr.envs
      and uses it for any_time_success and final_state_success (grep SUCCESS_THRESHOLD src/hr/rollout.py).
  - id: one_step_steps_per_episode
    kind: setting
    report: 2. World models
    paper: 5
    quote: steps per episode = 5
    line: 389
    parameter: validation.one_step_steps
  - id: one_step_delta_threshold
    kind: setting
    report: 2. World models
    paper: 0.005
    quote: minimum delta threshold = 0.005
    line: 389
    parameter: validation.delta_filter
    comment: Listed in paper_reference's one-step notes and inconsistencies but not scored. Conflicts with line 391 (0.05);
      see the next item.
  - id: one_step_delta_filter_text
    kind: setting
    report: 2. World models
    paper: 0.05
    quote: Near-stationary transitions ($\|\Delta\| < 0.05$) were filtered to reduce noise.
    line: 391
    unmapped: contradicts the protocol's 0.005 (line 389); validation.delta_filter carries 0.005, and the 0.05 m filter
      appears only as a comparison column of world_model_one_step_filters (hr.report.sections.world_models.one_step_filter_effect,
      called with (0.0, 0.005, 0.05) in notebooks/02_world_models.ipynb)
  - id: imagination_horizons
    kind: setting
    report: 2. World models
    paper: [5, 10, 20, 30]
    quote: 'horizons: $H \in \{5, 10, 20, 30\}$'
    line: 424
    parameter: validation.imagination_horizons
    comment: Restated at line 593.
  - id: imagination_success_threshold
    kind: setting
    report: 2. World models
    paper: 0.05
    quote: success threshold = 0.05 m
    line: 424
    code: hr.metrics:is_success.__defaults__[0]
    comment: hr.report.sections.world_models.imagination_table computes success_rate with metrics.is_success(final_distance),
      whose default threshold is SUCCESS_THRESHOLD (0.05) (grep is_success src/hr).
  - id: hybrid_success_horizons
    kind: setting
    report: 3. Hybrid rollout
    paper: [50, 100, 200, 500]
    quote: 'rollout length: $X \in \{50, 100, 200, 500\}$'
    line: 438
    parameter: hybrid.success_horizons
    comment: The benchmark setup defines every configuration by (X, N), so the set also applies to timing (hybrid.timing_horizons,
      stated separately at line 684). Which X the success tables (Table 2, Table 5, Fig. 13) use is not stated.
  - id: hybrid_sync_intervals
    kind: setting
    report: 3. Hybrid rollout
    paper: [1, 2, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60, 65, 70, 75, 80, 85, 90, 95, 100]
    quote: 'synchronization interval: $N \in \{1, 2, 5, 10, \dots, 100\}$'
    line: 439
    parameter: hybrid.sync_intervals
    comment: The paper writes {1, 2, 5, 10, ..., 100}; the ellipsis is expanded here in steps of 5 as the project does
      (hr.report.profiles:PAPER_SYNC_INTERVALS), which N = 45 (lines 627, 726) supports; steps of 10 would also fit the text.
      N = 125 (line 724) lies outside the stated set.
  - id: hybrid_success_sync_intervals
    kind: setting
    report: 3. Hybrid rollout
    paper: [1, 2, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60, 65, 70, 75, 80, 85, 90, 95, 100]
    quote: 'synchronization interval: $N \in \{1, 2, 5, 10, \dots, 100\}$'
    line: 439
    parameter: hybrid.success_sync_intervals
    comment: 'Same statement as hybrid_sync_intervals: the configurations (X, N) are evaluated for success as well as runtime
      (line 443). Same expansion caveat.'
  - id: paper_cpu_clock_ghz
    kind: setting
    report: 3. Hybrid rollout
    paper: 2.6
    quote: Intel Core i7-10750H CPU running at 2.60 GHz
    line: 475
    unmapped: the paper's hardware; this project runs on its own machine and records no such parameter
  - id: paper_ram_gb
    kind: setting
    report: 3. Hybrid rollout
    paper: 64
    quote: 64 GB RAM
    line: 475
    unmapped: the paper's hardware
  - id: paper_gpu_vram_gb
    kind: setting
    report: 3. Hybrid rollout
    paper: 4
    quote: NVIDIA GeForce GTX 1650 GPU with 4 GB VRAM
    line: 475
    unmapped: the paper's hardware
  - id: frame_skip_episodes
    kind: setting
    report: 3. Hybrid rollout
    paper: 300
    quote: Success-rate evaluation was performed across 300 episodes per configuration
    line: 493
    parameter: hybrid.frame_skip_episodes
    comment: hybrid.success_episodes (300) is scored already; 'per configuration' is read as covering the coarse-timestep
      baseline's configurations too (the paper gives no separate episode count for it).
  - id: ppo_one_step_r2_caption_low
    kind: result
    report: 2. World models
    paper: 0.98
    quote: near-perfect one-step transition accuracy ($R^2 \approx 0.98 - 0.99$)
    line: 518
    table: world_model_one_step
    where: {controller: ppo}
    column: r2
    aggregate: min
    comment: 'Fig. 3 caption: a rounded envelope of the per-axis R² already scored (0.9831-0.9903). Redundant with those
      rows; drop if double counting matters.'
  - id: ppo_one_step_r2_caption_high
    kind: result
    report: 2. World models
    paper: 0.99
    quote: near-perfect one-step transition accuracy ($R^2 \approx 0.98 - 0.99$)
    line: 518
    table: world_model_one_step
    where: {controller: ppo}
    column: r2
    aggregate: max
    comment: See ppo_one_step_r2_caption_low.
  - id: sac_one_step_r2_caption_low
    kind: result
    report: 2. World models
    paper: 0.97
    quote: high one-step prediction fidelity ($R^2 \approx 0.97 - 0.99$)
    line: 523
    table: world_model_one_step
    where: {controller: sac}
    column: r2
    aggregate: min
    comment: 'Fig. 4 caption: envelope of the scored per-axis R² (0.9775-0.9905). Redundant with those rows.'
  - id: sac_one_step_r2_caption_high
    kind: result
    report: 2. World models
    paper: 0.99
    quote: high one-step prediction fidelity ($R^2 \approx 0.97 - 0.99$)
    line: 523
    table: world_model_one_step
    where: {controller: sac}
    column: r2
    aggregate: max
    comment: See sac_one_step_r2_caption_low.
  - id: ppo_imagination_h30_success
    kind: result
    report: 2. World models
    paper: {low: 0.0, high: 0.1}
    quote: mean final distance reached 41.639 m with success rates remaining below 10%
    line: 597
    table: imagination
    where: {controller: ppo, horizon: 30}
    column: success_rate
    aggregate: one
    depends_on: [validation.imagination_trials]
    comment: An upper bound ('below 10%'); paper_reference notes it but has no row for it. The plural 'rates' may also
      cover H = 10 (not scored here). success_rate is on the imagined state, as the paper's.
  - id: sac_hybrid_success_up_to_n45
    kind: result
    report: 3. Hybrid rollout
    paper: 1.0
    quote: maintained 100% task success at synchronization intervals as large as $N = 45$
    line: 627
    table: hybrid_success
    where:
      controller: sac
      horizon: "{hybrid.reference_horizon}"
      sync_interval: {low: 1, high: 45}
    column: any_time_success
    aggregate: min
    depends_on: [hybrid.success_sync_intervals, hybrid.success_episodes]
    choice: T is not stated by the paper; this run reads T = {hybrid.reference_horizon} (hybrid.reference_horizon); the
      paper's 'T = 500 and N = 100 ... 100 percent success' hints at T = 500
    comment: 'The rollout length T is not stated; hybrid.reference_horizon (100) is used. Read as any-time success: line
      726 restates it as ''near-perfect any-time success at synchronization intervals as large as N = 45''. The quick profile''s
      success grid lacks N = 45 (it has 1, 5, 10, 20); the paper profile has it.'
  - id: drift_thresholds
    kind: setting
    report: 2. World models
    paper: [0.05, 0.1]
    quote: Drift remained far below both the 0.05 m success threshold and 0.10 m tolerance
    line: 646
    code: hr.report.sections.world_models:drift_crossings.__defaults__[0]
    comment: drift_crossings(drift, thresholds=(0.05, 0.10)) writes drift_crossings' first_step_above_0.05m / first_step_above_0.10m
      columns; notebooks/02_world_models.ipynb calls it with the default. Evaluates to (0.05, 0.1).
  - id: ppo_drift_plateau
    kind: result
    report: 2. World models
    paper: {low: 0.006, high: 0.009}
    quote: a plateau between 0.006–0.009 m across steps 6–30
    line: 646
    table: drift
    where:
      controller: ppo
      step: {low: 6, high: 30}
    column: drift_mean
    aggregate: span
    comment: A range over steps 6-30, scored as one (this run's lowest and highest mean drift over those steps against
      both ends), not as a point at step 30. Fig. 9's caption (line 644) restates 0.006-0.009 m.
  - id: ppo_drift_below_thresholds
    kind: result
    report: 2. World models
    paper: {low: 0.0, high: 0.05}
    quote: Drift remained far below both the 0.05 m success threshold and 0.10 m tolerance throughout the full horizon
    line: 646
    table: drift
    where: {controller: ppo}
    column: drift_mean
    aggregate: max
    comment: 'An upper bound: the paper''s PPO drift never reaches 0.05 m (hence never 0.10 m) in 30 steps; equivalently
      drift_crossings'' first_step_above_0.05m should be ''never within 30 steps''. paper_reference''s note states it but
      no row scores it.'
  - id: sac_drift_early_growth_low
    kind: result
    report: 2. World models
    paper: 0.0054
    quote: early growth to ≈ 0.0054 – 0.0072 m
    line: 648
    table: drift
    where:
      controller: sac
      step: {low: 2, high: 3}
    column: drift_mean
    aggregate: min
    choice: the paper does not say which steps the early growth covers; steps 2-3 are read
    comment: The steps of the early growth are not stated; they are read as steps 2-3, between the initial drift (step
      1) and the plateau that starts at step 4.
  - id: sac_drift_early_growth_high
    kind: result
    report: 2. World models
    paper: 0.0072
    quote: early growth to ≈ 0.0054 – 0.0072 m
    line: 648
    table: drift
    where:
      controller: sac
      step: {low: 2, high: 3}
    column: drift_mean
    aggregate: max
    choice: the paper does not say which steps the early growth covers; steps 2-3 are read
    comment: See sac_drift_early_growth_low (steps 2-3 are this file's reading).
  - id: sac_drift_plateau
    kind: result
    report: 2. World models
    paper: {low: 0.005, high: 0.008}
    quote: a stable plateau between 0.005–0.008 m over steps 4–30
    line: 648
    table: drift
    where:
      controller: sac
      step: {low: 4, high: 30}
    column: drift_mean
    aggregate: span
    comment: A range over steps 4-30, scored as one (both ends of this run's span), not as a point at step 30. Fig. 10's
      caption (line 657) restates 0.005-0.008 m.
  - id: sac_drift_below_thresholds
    kind: result
    report: 2. World models
    paper: {low: 0.0, high: 0.05}
    quote: again remained well below both threshold values
    line: 650
    table: drift
    where: {controller: sac}
    column: drift_mean
    aggregate: max
    comment: The thresholds are the 0.05 m and 0.10 m of line 646; an upper bound over all 30 steps (drift_crossings' first_step_above_0.05m
      should be 'never within 30 steps').
  - id: grpo_useful_imagination_horizon
    kind: result
    report: 1. Controllers
    paper: {low: 10, high: 20}
    quote: allowing useful performance at medium horizons (approximately 10–20 steps)
    line: 668
    unmapped: an interpretation of Figures 6-8 and 11; no table reports a 'useful horizon' (imagination and drift give
      the underlying curves)
  - id: safe_imagination_horizon
    kind: result
    report: 2. World models
    paper: {low: 10, high: 12}
    quote: Practical safe imagination horizons are therefore approximately ≤ 10 –12 steps across all methods
    line: 674
    unmapped: 'an interpretation; no table reports a safe horizon. The nearest measured quantities are GRPO''s first_step_above_0.05m
      (paper: 12) in drift_crossings and the imagination rows at H = 10'
  - id: grpo_usable_imagination_horizon
    kind: result
    report: 1. Controllers
    paper: 20
    quote: with GRPO remaining usable up to roughly 20 steps
    line: 674
    unmapped: 'an interpretation; no table reports it. The nearest measured quantity is GRPO''s first_step_above_0.10m
      in drift_crossings (paper: ~22, scored)'
  - id: timing_horizons
    kind: setting
    report: 3. Hybrid rollout
    paper: [50, 100, 200, 500]
    quote: rollout lengths $T \in \{50, 100, 200, 500\}$
    line: 684
    parameter: hybrid.timing_horizons
  - id: simulator_over_world_model_ratio
    kind: result
    report: 3. Hybrid rollout
    paper: 18
    quote: making physics simulation approximately 18 \times slower than learned model inference across all controllers
    line: 695
    table: step_cost
    where: {}
    column: simulator_over_world_model
    aggregate: mean
    comment: 'paper_reference''s step_cost note names this ratio as the comparable quantity but no row scores it (absolute
      ms are not comparable). From the paper''s own numbers: PPO 1.536/0.087 = 17.7, SAC 1.542/0.087 = 17.7, GRPO 1.531/0.083
      = 18.4.'
  - id: runtime_saturation_interval
    kind: result
    report: 3. Hybrid rollout
    paper: {low: 10, high: 30}
    quote: the largest improvements occurred when increasing N from 1 to approximately 10–30. Beyond this range, runtime
      reduction saturated
    line: 701
    unmapped: a reading of Fig. 12's knee; no table reports where runtime saturates (hybrid_runtime holds the curve). Line
      766 restates the region N = 10-30 as the operating region
  - id: sac_success_t500_n100
    kind: result
    report: 3. Hybrid rollout
    paper: 1.0
    quote: runtime at $T = 500$ and $N = 100$ measured at 371.04 ± 10.32 ms while maintaining 100 percent success
    line: 713
    table: hybrid_success
    where: {controller: sac, horizon: 500, sync_interval: 100}
    column: any_time_success
    aggregate: one
    depends_on: [hybrid.success_episodes]
    comment: Read as any-time success (the same paragraph gives final-state success separately, 25% at N = 100). The only
      success value the paper ties to a stated T.
  - id: grpo_final_state_success_low
    kind: result
    report: 3. Hybrid rollout
    paper: 0.1
    quote: final-state success remained low across all evaluated horizons, ranging from approximately 10–16 percent
    line: 715
    table: hybrid_success
    where:
      controller: grpo
      sync_interval: {low: 2, high: 100}
    column: final_state_success
    aggregate: min
    depends_on: [hybrid.success_sync_intervals, hybrid.success_episodes]
    choice: the paper says 'across all evaluated horizons'; this run takes every T and every N >= 2 (N = 1 is the pure
      simulator)
    comment: Low end of 10-16% over every evaluated T and N. N = 1 (pure simulator, no hybrid rollout) is left out, a choice
      of this file; 'horizons' may mean sync intervals only. Table 5 gives 0.10 at N = 10 and N = 100 (scored).
  - id: grpo_final_state_success_high
    kind: result
    report: 3. Hybrid rollout
    paper: 0.16
    quote: final-state success remained low across all evaluated horizons, ranging from approximately 10–16 percent
    line: 715
    table: hybrid_success
    where:
      controller: grpo
      sync_interval: {low: 2, high: 100}
    column: final_state_success
    aggregate: max
    depends_on: [hybrid.success_sync_intervals, hybrid.success_episodes]
    choice: the paper says 'across all evaluated horizons'; this run takes every T and every N >= 2 (N = 1 is the pure
      simulator)
    comment: See grpo_final_state_success_low.
  - id: sync_interval_125
    kind: setting
    report: 3. Hybrid rollout
    paper: 125
    quote: This same phenomenon was observed at larger synchronization intervals such as $N = 125$
    line: 724
    unmapped: N = 125 lies outside the stated grid N in {1, ..., 100} (line 439) and outside hybrid.sync_intervals / hybrid.success_sync_intervals
      (max 100)
  - id: operating_region_speedup_low
    kind: result
    report: 3. Hybrid rollout
    paper: 2.2
    quote: the most effective operating region lies approximately within $N = 10\text{--}30$, where speedups of roughly
      $2.2\times\text{--}3.3\times$ are achieved
    line: 766
    table: hybrid_runtime
    where:
      horizon: 500
      sync_interval: {low: 10, high: 30}
    column: speedup
    aggregate: min
    depends_on: [hybrid.sync_intervals, hybrid.timing_runs]
    choice: T is not stated; T = 500 is read, the only T of the paper's runtimes
    comment: Low end over all controllers and N in 10-30. T is not stated; T = 500 is used, the only T at which the paper
      reports runtimes and speedups.
  - id: operating_region_speedup_high
    kind: result
    report: 3. Hybrid rollout
    paper: 3.3
    quote: the most effective operating region lies approximately within $N = 10\text{--}30$, where speedups of roughly
      $2.2\times\text{--}3.3\times$ are achieved
    line: 766
    table: hybrid_runtime
    where:
      horizon: 500
      sync_interval: {low: 10, high: 30}
    column: speedup
    aggregate: max
    depends_on: [hybrid.sync_intervals, hybrid.timing_runs]
    choice: T is not stated; T = 500 is read, the only T of the paper's runtimes
    comment: See operating_region_speedup_low.
  - id: grpo_speedup_range
    kind: result
    report: 3. Hybrid rollout
    paper: {low: 2.3, high: 2.4}
    quote: GRPO achieved slightly lower speedups (approximately 2.3×–2.4×)
    line: 788
    table: hybrid_runtime
    where: {controller: grpo, horizon: 500}
    column: speedup
    aggregate: max
    depends_on: [hybrid.sync_intervals, hybrid.timing_runs]
    choice: N and T are not stated; the largest speedup at T = 500 is read (PPO's and SAC's compared numbers are their
      N = 100, T = 500 speedups)
    comment: N and T are not stated. The comparison is with PPO's 2.63x and SAC's 3.34x, which are their N = 100, T = 500
      speedups, so GRPO's saturated (largest) speedup at T = 500 is compared; its N = 100 value 2.39 is scored already.

# The paper's known inconsistencies, and what this project did about each.
inconsistencies:
  - {issue: "small-delta filter", paper: "'minimum delta threshold = 0.005' (protocol, line 389) vs '|delta| < 0.05 filtered' (text, line 391)", this_project: "0.005 (validation.delta_filter); section 2 shows R^2 and the share of transitions kept under each filter (world_model_one_step_filters)"}
  - {issue: "GRPO grouped reward sign", paper: "-4.420 +- 2.961 (GRPO Hyperparameter Selection) and 4.420 +- 2.961 (GRPO Policy Performance)", this_project: "-4.420: a positive return is impossible with PandaReach's -1-per-step sparse reward"}
  - {issue: "Table 7", paper: "the text cites 'Table 7' for final-state success; the paper has no Table 7", this_project: "Table 5 is the only final-state success table; it is compared in section 3"}
  - {issue: "Table 2 hybrid speedups", paper: "Table 2's hybrid rollout speedups at N = 20 (2.63x, 3.34x, 2.39x) equal the text's N = 100 speedups at T = 500", this_project: "this run reports its own N = 20 speedups in Table 2; the scorecard marks those three numbers not comparable and compares the N = 100 values in hybrid_runtime"}
  - {issue: "dataset sizes", paper: "~125,000 transitions for PPO/SAC (line 200: 1000 episodes x 125 steps = 125,000, so no episode ended early) vs ~1,600 for GRPO (300 episodes: ~5 steps, ends on success), while episodes 'terminate when the target is reached' (line 52), which for controllers at 100 % success (lines 86, 158) would give a few steps per episode, not 125", this_project: "one rule for every controller, datasets.stop_on_success = False (every episode runs max_steps), because hybrid rollouts run past the goal; GRPO's count is therefore not comparable"}
  - {issue: "success-benchmark horizon", paper: "the rollout length T of Tables 2 and 5 and Figure 13 is not stated, although X in {50, 100, 200, 500} is (line 438); hints at T = 500: PPO 'at T = 500 and N = 100 ... while maintaining near-perfect task success' (line 711), SAC 'at T = 500 and N = 100 ... while maintaining 100 percent success' (line 713), GRPO at T = 500 and N = 100 (line 715), and Figures 14-16, 'high task success across all rollout horizons' with their T = 500 runtimes (lines 758-764)", this_project: "hybrid.reference_horizon = 100; every row read at that T says so on the scorecard"}
  - {issue: "GRPO's lambda", paper: "the symbol lambda names both GAE lambda = 0.95 (line 154) and the candidate score's action-penalty weight (eq. 5, line 134; eq. 12, line 313), whose value is never stated; eq. 5 penalizes the L2 norm of the action, eq. 12 an unspecified norm", this_project: "grpo.gae_lambda = 0.95; grpo.action_penalty = 0.01 (L2 norm), chosen by the probe in 01_controllers (grpo_penalty_probe)"}
  - {issue: "k and K in GRPO", paper: "k is the candidate group size at lines 70 and 74 and in eq. 4 ('where K is the group size', lines 128-130); lines 146 and 152 make K the group size and k the number of top candidates kept", this_project: "grpo.group_size (K = 16) and grpo.top_k (k = 3), the reading of lines 146-152"}
  - {issue: "GRPO at frame skip 1", paper: "'between 2 percent and 5 percent success' at every tested frame skip (line 327), k = 1 included (line 323), while grouped GRPO reaches 100 % in plain execution (lines 158, 513)", this_project: "frame skip 1 is plain execution; the rows 'GRPO frame-skip success 2-5 %' are scored over every k and are expected to fail at k = 1"}
  - {issue: "success at very high N", paper: "Fig. 13's caption has 'minor degradation at very high N' (line 722) while Table 5 gives any-time success 1.0 at N = 100 for all three controllers (lines 743-748); the same SAC claim is '100% task success' at N up to 45 (line 627) and 'near-perfect any-time success' (line 726). 'Up to N = 45' itself claims no failure above 45", this_project: "SAC's claim is scored as any-time success at T = hybrid.reference_horizon over N <= 45 (1.0 expected); Table 5 is scored at N = 10 and 100"}
  - {issue: "N = 125", paper: "the grid is N in {1, 2, 5, 10, ..., 100} (line 439), yet 'observed at larger synchronization intervals such as N = 125' (line 724)", this_project: "the grid ends at 100 (hybrid.sync_intervals); N = 125 is on the scorecard as unmapped"}
  - {issue: "imagination arithmetic", paper: "reduction = initial - final does not add up for GRPO at H = 10 (0.1525 - 0.0565 = 0.0960, stated +0.0995, line 601) and H = 30 (-0.0288, stated -0.0283, line 615), and for SAC at H = 10 (-0.268, stated -0.270, line 599)", this_project: "each number is compared as stated; this run computes reduction from its own distances"}
  - {issue: "drift against imagination", paper: "with the same world model and the policy acting on imagined states in both tests (lines 416, 639), PPO's drift stays on a 0.006-0.009 m plateau over 30 steps (line 646) while imagination-only control reaches a mean final distance of 41.639 m at H = 30 (line 597); both cannot describe the same open-loop process: a 0.009 m drift from the simulator cannot put the imagined arm 41 m from a goal within 0.3 m of the start", this_project: "both tests run as the paper describes them (hr.rollout.drift, hr.rollout.imagination) and are scored separately; section 2 shows what this run's model does in each"}
  - {issue: "runtimes against the per-step costs", paper: "PPO at T = 500: 796.87 ms at N = 1 (line 699) is 1.594 ms per step, of which the simulator's 1.536 ms (line 695) leaves 0.058 ms; at N = 100, 303.20 ms less 5 real steps (5 x 1.536 = 7.68 ms) and 495 imagined ones (495 x 0.087 = 43.07 ms, line 695) leaves 252.45 ms, 0.505 ms per step: the 'fixed overheads' that line 697 blames would have to grow ninefold as the simulator is called less", this_project: "section 3 sets this run's measured speedups beside those its own measured step costs imply (hybrid_speedup_vs_implied), and section 4 splits a step into its parts"}
  - {issue: "hybrid rewards under the sparse reward", paper: "PPO's reward falls 'from -1.05 at N = 10 to -1060 at N = 100' (line 717), but the sparse reward is -1 per step (eq. 1, line 54) over at most T = 500 steps, so no return is below -500; and -1.05 at N = 10, with final-state success 0.18 (line 743), beats PPO's own real-environment return of -1.680 with success 1.00 (lines 98, 505)", this_project: "-1060 is not comparable (below the -500 any return can reach); -1.05 is compared as stated; this run's rewards are sums of PandaReach's sparse reward on the observed state"}
  - {issue: "GRPO's final-state success", paper: "'final-state success remained low across all evaluated horizons, ranging from approximately 10-16 percent' (line 715) while Table 5 gives 0.10 at both N = 10 and N = 100 (lines 747-748)", this_project: "Table 5's 0.10 values are scored; the 10-16 % range is not"}
  - {issue: "safe imagination horizon", paper: "'approximately <= 10-12 steps across all methods' (line 674) while PPO and SAC diverge at H = 10 (lines 597, 619, 627)", this_project: "the horizons are unmapped on the scorecard; the imagination and drift rows carry the underlying numbers"}
  - {issue: "PPO drift phases", paper: "'initial drift (steps 1-3), small early growth (steps 2-6), and a plateau ... across steps 6-30' (line 646) overlap", this_project: "drift at step 1 and at the last step are compared, and the plateau's low end over steps 6-30"}
