"""The numerical setting (hr.numerics): the same seed trains the same weights whatever the CPU offers.

Other CPUs are emulated on this one by capping the instruction sets MKL may use (MKL_ENABLE_INSTRUCTIONS:
an AVX2-only or SSE4.2-only CPU) and the ATen kernels torch dispatches to (ATEN_CPU_CAPABILITY). The
portable setting promises identical weights under every such cap; the native one does not.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hr import numerics
from hr.report import store

REPO = Path(__file__).resolve().parents[1]

TRAIN = """
import hashlib
from hr import numerics
numerics.use()
from hr.controllers.training import train
r = train("ppo", {"learning_rate": 3e-4, "gamma": 0.98, "n_steps": 512, "batch_size": 64}, 2048, 0)
h = hashlib.sha256()
for k, v in sorted(r.model.policy.state_dict().items()):
    h.update(k.encode()); h.update(v.detach().numpy().tobytes())
import json
print(json.dumps({"hash": h.hexdigest()[:16], **numerics.describe()}))
"""

# emulated CPUs: what MKL and ATen would pick elsewhere, forced here
EMULATED = {
    "this CPU": {},
    "an AVX2-only CPU (MKL capped at AVX2)": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "an SSE4.2-only CPU (MKL capped at SSE4.2)": {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
}


def _env(mode: str, extra: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", numerics.ENV)}
    return {**env, numerics.ENV: mode, **extra}


def _train(mode: str, extra: dict[str, str]) -> dict:
    out = subprocess.run([sys.executable, "-c", TRAIN], env=_env(mode, extra), capture_output=True, text=True,
                         timeout=600, cwd=REPO)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def portable_runs():
    return {name: _train("portable", extra) for name, extra in EMULATED.items()}


def test_portable_training_gives_identical_weights_on_every_emulated_cpu(portable_runs):
    hashes = {name: r["hash"] for name, r in portable_runs.items()}
    assert len(set(hashes.values())) == 1, hashes
    for r in portable_runs.values():  # and the setting really was in force, read back from MKL
        assert r["mkl_cbwr"] == "COMPATIBLE" and r["mode"] == "portable" and r["torch_threads"] == 1


def test_native_mode_runs_on_the_cpus_own_paths():
    r = _train("native", {})
    assert r["mode"] == "native" and r["mkl_cbwr"] in ("OFF", "no MKL")
    assert r["env"][numerics.ENV] == "native" and "MKL_CBWR" not in r["env"]


def test_a_numerical_setting_is_part_of_every_key_and_manifest(tmp_path, monkeypatch):
    s = store.Store(tmp_path)
    def build(folder):
        (folder / "x.txt").write_text("1")

    art = s.get("stage", "x", {"a": 1}, build)
    assert art.manifest["numerics"]["mkl_cbwr"] == "COMPATIBLE"
    assert art.manifest["numerics"]["mode"] == "portable"
    portable_key = art.key
    monkeypatch.setenv(numerics.ENV, "native")
    monkeypatch.delenv("MKL_CBWR")
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    assert numerics.tag().startswith("native:")
    assert store.artifact_key("stage", 1, {"a": 1}, {}) != portable_key  # never loaded as the same artifact


def test_an_unknown_mode_is_refused_in_one_line(monkeypatch):
    monkeypatch.setenv(numerics.ENV, "fast")
    with pytest.raises(numerics.NumericsError, match="HR_NUMERICS: unknown mode 'fast'; allowed: portable, native"):
        numerics.mode()


def test_mkl_initialized_before_hr_is_detected():
    code = ("import os, torch; torch.randn(8, 8) @ torch.randn(8, 8); os.environ['MKL_CBWR'] = 'COMPATIBLE'\n"
            "from hr import numerics\ntry:\n    numerics.check()\nexcept numerics.NumericsError as e:\n"
            "    print('refused:', e)\n")
    env = _env("native", {})
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert "refused: MKL_CBWR: this process computes on MKL branch OFF, not COMPATIBLE" in out.stdout, out.stderr


@pytest.mark.parametrize("name, mode, extra", [
    ("native, this CPU", "native", {}),
    ("native, an AVX2-only CPU", "native", {"MKL_ENABLE_INSTRUCTIONS": "AVX2", "ATEN_CPU_CAPABILITY": "avx2"}),
    ("native, a CPU without AVX2 kernels in ATen", "native", {"ATEN_CPU_CAPABILITY": "default"}),
])
def test_numerical_tests_pass_under_emulated_cpus(name, mode, extra):
    """The compiled-network tests bound each float32 path by its error bound from float64, so they hold on
    any CPU: run them again under other CPUs' code paths (the default run is the suite itself)."""
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_engine.py",
                          "-k", "compiled"], env=_env(mode, extra), capture_output=True, text=True, timeout=600,
                         cwd=REPO)
    assert out.returncode == 0, f"{name}:\n{out.stdout[-3000:]}"
    assert " passed" in out.stdout and "failed" not in out.stdout
