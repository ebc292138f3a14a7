# Every number the paper reports, transcribed by hand from "Evaluating Hybrid Rollout for Efficient
# Robotic Simulation" (shared/paper/hybrid_rollout_paper.txt). This file is an input: the notebooks
# compare this run against it; nothing in the report is copied from here except as "paper" columns.
#
# Each entry: the paper section it comes from, the key columns that identify a row, the rows, and
# notes where the paper is ambiguous or inconsistent (with what this project did).

controller_evaluation:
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
  section: "Methods: SAC Hyperparameter Sweep"
  keys: [statistic]
  rows:
    # "SAC achieved a 100% success rate across all tested configurations": the minimum over the grid.
    - {statistic: min_over_grid, success_rate: 1.00}
  selected: {learning_rate: 0.001, gamma: 0.98, batch_size: 256}
