"""hr: hybrid rollout for robotic simulation.

A reproducible report of "Evaluating Hybrid Rollout for Efficient Robotic Simulation" and the library
behind it. Modules are named for what they hold: ``profiles`` (every parameter), ``store`` (cached
artifacts), ``executor`` (independent trials), ``envs`` (PandaReach), ``controllers`` (PPO, SAC, GRPO),
``plots``, ``report`` (tables, figures, the HTML report) and ``cli`` (``run_all.py``).
"""

from . import numerics as _numerics

_numerics.apply()  # before anything imports torch: the same seed gives the same numbers on every x86-64 CPU

__version__ = "0.1.0"
