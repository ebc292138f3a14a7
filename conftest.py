"""Test-wide settings, also for the notebook tests (nbval collects notebooks/ with the same environment).

Every test builds on the smoke profile into a temporary output root, never into the repository's data/.
"""

import os
import tempfile

_made_root: str | None = None  # the output root this session made (removed at its end); not one given by the caller


def pytest_configure(config):
    global _made_root
    os.environ["HR_PROFILE"] = os.environ.get("HR_TEST_PROFILE", "smoke")
    if "HR_OUTPUT_ROOT" not in os.environ:
        _made_root = os.environ["HR_OUTPUT_ROOT"] = tempfile.mkdtemp(prefix="hr-tests-")
    # SB3 gives every learn() without a logger of its own a new SB3-<time> folder in the temporary directory
    # (plain SB3 in the tests and benchmarks): inside the tests' output root instead, one folder for all
    os.environ.setdefault("SB3_LOGDIR", os.path.join(os.environ["HR_OUTPUT_ROOT"], "sb3-logs"))
    os.environ["MPLBACKEND"] = "Agg"
    os.environ.pop("HR_PROGRESS_FILE", None)
    os.environ.pop("HR_FORCE_SINCE", None)
    os.environ.pop("HR_CACHE_ONLY", None)
    os.environ.pop("HR_EXECUTOR", None)
    os.environ.pop("HR_RAY_ADDRESS", None)


def pytest_unconfigure(config):
    """The session's own output root goes (17 MB of smoke artifacts a session were left in the temporary directory)."""
    if _made_root:
        import shutil

        shutil.rmtree(_made_root, ignore_errors=True)
