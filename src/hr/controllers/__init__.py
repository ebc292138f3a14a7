"""PPO, SAC and GRPO controllers: training, the GRPO extension of PPO, and the evaluation protocol."""

from .evaluation import MODES, policy_fn, run_episodes, summarize
from .grpo import GRPO, GroupedMultiInputPolicy, score_candidates, select_top_k
from .training import ALGORITHMS, load_model, make_model, train

__all__ = ["ALGORITHMS", "GRPO", "GroupedMultiInputPolicy", "MODES", "load_model", "make_model", "policy_fn", "run_episodes",
           "score_candidates", "select_top_k", "summarize", "train"]
