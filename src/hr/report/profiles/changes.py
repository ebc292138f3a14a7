"""The three profiles, as their differences from the paper's protocol (the schema's defaults), each with
its reason."""

from __future__ import annotations

from typing import Any

# --- the three profiles -------------------------------------------------------------------------------
# Only differences from the paper's protocol are written out; everything else is the schema default.

CHANGES: dict[str, dict[str, Any]] = {
    "paper": {},
    # quick: final budgets from measured learning curves on a 2-core machine (seed 0: PPO's checkpoint
    # success reached 1.0 at 70k steps, SAC's at 16k), with margin; the controllers section takes about
    # 11 minutes on 2 cores, the SAC final training (~510 s) being the longest single job.
    "quick": {
        # Sweeps: only the final configuration (the paper's choice), read from the final training of seed
        # run.seed at the sweep budget, so no sweep training runs. At quick's budgets (25k PPO, 2k SAC steps, far
        # below the paper's 200k) the learning-rate axis could not rank anything: the cold run at bcb1271 gave
        # PPO 0.08 / 0.12 / 0.04 and SAC 0.04 / 0.06 / 0.06 on 50 episodes each, no two of them different at 95%,
        # for 189 CPU s (4 trainings). The paper profile runs the full grids; --plan prices them.
        "ppo.sweep_learning_rates": (3e-4,),
        "ppo.sweep_gammas": (0.98,),
        "ppo.sweep_n_steps": (1024,),
        "ppo.sweep_timesteps": 25_000,
        "ppo.sweep_eval_episodes": 50,
        "ppo.final_timesteps": 120_000,  # early stop: a seed trains only until two perfect checkpoints
        "ppo.final_seeds": (0, 1, 2),
        "ppo.stop_after_perfect": 2,
        "sac.sweep_learning_rates": (1e-3,),
        "sac.sweep_gammas": (0.98,),
        "sac.sweep_batch_sizes": (256,),
        "sac.sweep_timesteps": 2_000,
        "sac.sweep_eval_episodes": 50,
        "sac.final_timesteps": 24_000,
        "sac.final_seeds": (0, 1),
        "sac.stop_after_perfect": 2,
        "sac.eval_freq": 1_000,  # the early stop one checkpoint sooner: SAC is the longest training
        # 100 episodes per checkpoint instead of 25: the early stop (two perfect checkpoints, on the same fixed
        # episodes) let a policy at 0.97 on the protocol through with 25 (0.97^25 = 0.47; seed 0 on a 2-core AMD
        # EPYC, native numerics); with 100 a 0.97 policy passes with 0.05. SAC's episodes end at the goal in a few
        # steps, so a checkpoint costs about 1 s more
        "sac.eval_episodes": 100,
        "grpo.final_timesteps": 32_768,
        "grpo.final_seeds": (0, 1, 2),
        "grpo.stop_after_perfect": 2,
        "grpo.eval_freq": 8_192,
        "grpo.penalty_probe_episodes": 50,
        # world models: 300 episodes per dataset (37,500 transitions) instead of 1000 (125,000)
        "datasets.episodes": 300,
        # imagination-only test: 500 trials instead of 1000
        "validation.imagination_trials": 500,
        # hybrid benchmark: 3 timing runs instead of 10 for Figure 12's grid of 22 N x 4 T (the Welch test has
        # its own 30 runs at N = 100; 4 runs cost 69 core-s a controller, 3 cost 53); success on a sub-grid of N
        # with the paper's 300 episodes up to the reference horizon (Table 5, the statistics, section 5's
        # baseline) and 32 at the longer T of Figures 14-16 (N = 1 at T = 500 costs 0.5 s of simulator per
        # episode on any path; 64 cost 30 core-s a controller more, for a 95% half-width of 0.12 instead of
        # 0.17 on curves that fall from 1.0 to near 0.3); 40 frame-skip episodes per k, except Table 2's k = 20 at
        # the success grid's 323 (a success rate the paper reports: 0.46, 0.80, 0.05; at 40 episodes a rate of 0
        # cannot exclude GRPO's 0.05, at 323 it can), both on the batched engine; 500 calls per component for
        # the step costs
        "hybrid.timing_runs": 3,
        "hybrid.success_sync_intervals": (1, 5, 10, 20, 50, 100),
        "hybrid.success_episodes": 323,  # the paper's 300 raised to what section 5's goal needs (323)
        "hybrid.curve_episodes": 32,  # only Figures 14-16 use T = 200, 500 (a rate near 0.5: +-0.17 at 95%)
        "hybrid.frame_skip_episodes": 40,
        "hybrid.step_cost_samples": 500,
        # fast engine: 8 rollouts a batch instead of 64 (the benchmark uses 64), 2 timing runs; accuracy on 100
        # episodes (enough to see a verdict change rate of 1 in 100)
        "engine.batch_size": 8,
        "engine.timing_runs": 2,
        "engine.accuracy_episodes": 100,
        # fidelity: 323 episodes per configuration, the success grid's (its configurations of the paper's
        # schedule are reused): from 323 the goal's interval is at most its 0.05 margin wide for every share of
        # disagreeing episodes up to the margin (section 5, fidelity.sample_size);
        # N >= 5, ensemble members 25 epochs
        "fidelity.sync_intervals": (1, 5, 10, 20, 50, 100),
        # the adaptive thresholds from 0.05 up: tau = 0.005 and 0.01 measured 1.2x and 1.7-2.4x speedups on
        # every controller (quick cold run at 89afa81, 320 episodes), tau = 0.02 2.5-3.3x (cold run at bcb1271:
        # PPO 2.82 / 2.71, SAC 2.94 / 2.94, GRPO 3.29 / 2.48, reset / teleport), all below the goal's 3.34x, so
        # "not met: too slow" by construction, at 270 and 97 CPU seconds (the paper profile runs all six)
        "fidelity.taus": (0.05, 0.1, 0.2),
        "fidelity.episodes": 323,
        "fidelity.ensemble_epochs": 25,
        # hybrid training (beyond the paper): PPO only at N = 1 and 10, the Markov model, 2 seeds; each seed's
        # N = 1 and N = 10 train in turns in one job; budget, environments, checkpoints and the early stop are PPO's
        # (SAC's cost is its gradient steps, not the simulator: the paper profile runs it, and N = 2)
        "hybrid_training.algos": ("ppo",),
        "hybrid_training.sync_intervals": (1, 10),  # N = 5 (paper profile) cost about 500 core-s more here
        "hybrid_training.models": ("position_velocity",),
        "hybrid_training.seeds": (0, 1),
        # contact (beyond the paper): 300 dataset episodes, 100 selection episodes per configuration, the chosen
        # one decided on 323 fresh episodes (the margin's count) and the controller choice on 323 per controller
        "contact.dataset_episodes": 300,
        "contact.validation_episodes": 30,
        "contact.episodes": 100,
        "contact.batch": 20,  # three timing runs of 20 episodes per configuration
        "contact.controller_episodes": 100,
        "contact.faithful_episodes": 10,
        # section 10's trained controller: SAC with HER on FetchReach, 2 seeds as section 1's SAC in this profile, 50
        # checkpoint episodes every 2,000 steps and section 1's early stop (2 checkpoints in a row solved every episode)
        "simulators.sac_her_seeds": (0, 1),
        "simulators.sac_her_eval_episodes": 50,
        "simulators.sac_her_stop_after_perfect": 2,
    },
    "smoke": {
        "ppo.sweep_learning_rates": (3e-4, 1e-3),
        "ppo.sweep_gammas": (0.98,),
        "ppo.sweep_n_steps": (128,),
        "ppo.sweep_timesteps": 256,
        "ppo.sweep_eval_episodes": 3,
        "ppo.n_steps": 128,
        "ppo.n_envs": 4,
        "ppo.final_timesteps": 512,
        "ppo.final_seeds": (0, 1),
        "ppo.eval_freq": 256,
        "ppo.eval_episodes": 2,
        "sac.sweep_learning_rates": (1e-3,),
        "sac.sweep_gammas": (0.98,),
        "sac.sweep_batch_sizes": (64, 128),
        "sac.sweep_timesteps": 150,
        "sac.sweep_eval_episodes": 3,
        "sac.batch_size": 64,
        "sac.final_timesteps": 200,
        "sac.final_seeds": (0, 1),
        "sac.eval_freq": 100,
        "sac.eval_episodes": 2,
        "grpo.n_steps": 128,
        "grpo.batch_size": 64,
        "grpo.final_timesteps": 256,
        "grpo.final_seeds": (0, 1),
        "grpo.eval_freq": 128,
        "grpo.eval_episodes": 2,
        "grpo.penalty_probe_grid": (0.0, 0.01),
        "grpo.penalty_probe_episodes": 3,
        "evaluation.episodes": 5,
        "evaluation.min_success": 0.0,
        "evaluation.max_episode_steps": 20,
        "datasets.episodes": 6,
        "datasets.grpo_episodes": 6,
        "datasets.max_steps": 20,
        "world_model.hidden": (32, 32),
        "world_model.epochs": 2,
        "validation.one_step_episodes": 6,
        "validation.drift_trials": 3,
        "validation.drift_horizon": 6,
        "validation.imagination_trials": 4,
        "validation.imagination_horizons": (2, 5),
        "hybrid.sync_intervals": (1, 20, 100),
        "hybrid.timing_horizons": (20,),
        "hybrid.timing_runs": 2,
        "hybrid.success_sync_intervals": (1, 20, 100),
        "hybrid.success_horizons": (20,),
        "hybrid.reference_horizon": 20,
        "hybrid.success_episodes": 3,
        "hybrid.curve_episodes": 2,
        "hybrid.statistics_runs": 2,
        "hybrid.frame_skips": (1, 5, 20),
        "hybrid.frame_skip_episodes": 3,
        "hybrid.step_cost_samples": 50,
        "engine.sync_intervals": (1, 10),
        "engine.horizon": 20,
        "engine.batch_size": 3,
        "engine.timing_runs": 1,
        "engine.accuracy_intervals": (1, 10),
        "engine.accuracy_episodes": 3,  # = hybrid.success_episodes: its batched path is section 3's rollouts, as in quick
        "fidelity.sync_intervals": (1, 5),
        "fidelity.taus": (0.0, 0.01),
        "fidelity.max_interval": 10,
        "fidelity.ensemble_size": 2,
        "fidelity.ensemble_epochs": 2,
        "fidelity.episodes": 3,  # = hybrid.success_episodes: section 3's configurations are reused, as in quick
        "hybrid_training.sync_intervals": (1, 5),
        "hybrid_training.seeds": (0,),
        "hybrid_training.warmup": 200,
        "hybrid_training.refresh_every": 200,
        "hybrid_training.fit_epochs": 2,
        "contact.dataset_episodes": 6,
        "contact.validation_episodes": 3,
        "contact.steps": 20,
        "contact.hidden": 16,
        "contact.epochs": 2,
        "contact.drift_horizon": 10,
        "contact.sync_intervals": (1, 5),
        "contact.contact_intervals": (3,),
        "contact.episodes": 6,
        "contact.decision_episodes": 4,
        "contact.choice_episodes": 4,
        "contact.decision_episodes_max": 6,
        "contact.candidates": 2,
        "contact.batch": 2,
        "contact.controller_episodes": 4,
        "contact.faithful_episodes": 3,
        "simulators.dataset_episodes": 4,
        "simulators.validation_episodes": 2,
        "simulators.steps": 20,
        "simulators.hidden": 16,
        "simulators.epochs": 2,
        "simulators.sync_intervals": (1, 5),
        "simulators.episodes": 4,
        "simulators.batch": 2,
        "simulators.faithful_episodes": 2,
        "simulators.sac_her_timesteps": 300,
        "simulators.sac_her_seeds": (0,),
        "simulators.sac_her_eval_freq": 150,
        "simulators.sac_her_eval_episodes": 2,
    },
}
