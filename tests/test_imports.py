"""What the notebooks import to read results loads neither torch nor Stable-Baselines3 (about 2.5 s a kernel,
a third of a cached rerun's CPU time): they load inside the functions that train or run a controller or a
world model. Each check runs in a fresh interpreter, since this one has torch loaded already."""

import subprocess
import sys

HEAVY = ("torch", "stable_baselines3")
# what the notebooks' first cells import (notebooks/*.ipynb), and the modules the pipeline declares its stages in
READERS = ("hr.rollout", "hr.contact", "hr.controllers.evaluation", "hr.report.context", "hr.report.page",
           "hr.report.plots", "hr.report.reference", "hr.report.scorecard", "hr.report.sections.controllers",
           "hr.report.sections.world_models", "hr.report.sections.hybrid", "hr.report.sections.engine",
           "hr.report.sections.fidelity", "hr.hybrid_training", "hr.report.sections.hybrid_training",
           "hr.report.sections.contact",
           "hr.report.pipeline", "hr.report.plan", "hr.report.framework")  # leaves first: the first culprit is named


def _loaded_after(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", f"{code}\nimport sys\nprint(' '.join(m for m in {HEAVY!r} "
                          "if m in sys.modules))"], capture_output=True, text=True, timeout=120, check=True)
    return out.stdout.split()


def test_reading_modules_do_not_load_torch_or_sb3():
    # one interpreter imports them in turn and names the first that loads one (a second one would only see it loaded)
    code = ("from hr import numerics\nnumerics.use()\nimport importlib, sys\nfor m in " + repr(READERS) + ":\n"
            "    importlib.import_module(m)\n"
            "    if any(h in sys.modules for h in " + repr(HEAVY) + "):\n        print('loaded by', m)\n        break")
    assert _loaded_after(code) == []


def test_every_stage_is_priced_without_torch(tmp_path):
    # the job list of every stage (--plan, notebook 6's cost table, the driver's build phase before its pool starts):
    # section 8's constructs hr.hybrid_training.HybridTraining
    code = (f"import os\nos.environ['HR_OUTPUT_ROOT'] = {str(tmp_path)!r}\nfrom hr import numerics\nnumerics.use()\n"
            "from hr.report import pipeline\nfrom hr.report.context import Context\n"
            "plan = pipeline.plan(Context.create('quick', cache_only=True))\n"
            "assert 'hybrid_training' in set(plan.stage), sorted(set(plan.stage))")
    assert _loaded_after(code) == []


def test_artifact_keys_of_native_jobs_need_no_torch():
    # SAC trains in native numerics, whose key names this CPU's MKL branch: read from torch's library, not torch
    assert _loaded_after("from hr import numerics\nnumerics.use()\nassert 'mkl-auto=' in numerics.tag('native')") == []


def test_the_check_fails_where_torch_is_loaded():
    assert _loaded_after("import hr.world_model") == ["torch"]
    assert _loaded_after("import hr.controllers.training") == list(HEAVY)
    assert _loaded_after("from hr.hybrid_training import ModelRefresh") == list(HEAVY)  # the SB3 callback, on use
