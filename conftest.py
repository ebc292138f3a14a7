"""Test-wide settings, also for the notebook tests (nbval collects notebooks/ with the same environment).

Every test builds on the smoke profile into a temporary output root, never into the repository's data/.
"""

import os
import tempfile


def pytest_configure(config):
    os.environ["HR_PROFILE"] = os.environ.get("HR_TEST_PROFILE", "smoke")
    os.environ.setdefault("HR_OUTPUT_ROOT", tempfile.mkdtemp(prefix="hr-tests-"))
    os.environ["MPLBACKEND"] = "Agg"
    os.environ.pop("HR_PROGRESS_FILE", None)
    os.environ.pop("HR_FORCE_SINCE", None)
    os.environ.pop("HR_CACHE_ONLY", None)
    os.environ.pop("HR_EXECUTOR", None)
    os.environ.pop("HR_RAY_ADDRESS", None)
