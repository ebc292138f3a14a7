"""Test-wide settings, also for the notebook tests (nbval collects notebooks/ with the same environment).

Every test builds on the smoke profile into a temporary output root, never into the repository's data/.
"""

import os
import tempfile


def pytest_configure(config):
    os.environ["HR_PROFILE"] = os.environ.get("HR_TEST_PROFILE", "smoke")
    os.environ.setdefault("HR_OUTPUT_ROOT", tempfile.mkdtemp(prefix="hr-tests-"))
    # SB3 gives every learn() without a logger of its own a new SB3-<time> folder in the temporary directory
    # (plain SB3 in the tests and benchmarks): inside the tests' output root instead, one folder for all
    os.environ.setdefault("SB3_LOGDIR", os.path.join(os.environ["HR_OUTPUT_ROOT"], "sb3-logs"))
    os.environ["MPLBACKEND"] = "Agg"
    os.environ.pop("HR_PROGRESS_FILE", None)
    os.environ.pop("HR_FORCE_SINCE", None)
    os.environ.pop("HR_CACHE_ONLY", None)
    os.environ.pop("HR_EXECUTOR", None)
    os.environ.pop("HR_RAY_ADDRESS", None)
