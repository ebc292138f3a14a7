"""One seeding helper: every stage takes its seeds from here, so seed ranges never overlap.

Training runs use ``run.seed``. Episode i of an evaluation is reset with ``base(purpose) + i``, where the
base separates the final evaluation protocol from checkpoint selection, sweep scoring and probes, so that
no checkpoint or configuration is selected on the episodes it is finally reported on.
"""

from __future__ import annotations

from .profiles import Profile

_OFFSETS = {"evaluation": 0, "checkpoint": 100_000, "sweep": 200_000, "probe": 300_000, "dataset": 400_000,
            "one_step": 500_000, "drift": 600_000, "imagination": 700_000, "hybrid": 800_000, "timing": 900_000,
            "frame_skip": 1_000_000, "engine": 1_100_000}
PURPOSES = tuple(_OFFSETS)


def training_seed(cfg: Profile) -> int:
    return cfg.run.seed


def episode_base(cfg: Profile, purpose: str) -> int:
    if purpose not in _OFFSETS:
        raise ValueError(f"purpose: unknown {purpose!r}; allowed: {', '.join(PURPOSES)}")
    return cfg.evaluation.seed + _OFFSETS[purpose]
