"""requirements.txt and environment.yml describe the same environment."""


import yaml

from hr.report import paths


def _pins(lines):
    out = {}
    for line in lines:
        line = line.split("#")[0].strip()
        if not line or line.startswith("-e"):
            continue
        name, _, version = line.partition("==")
        out[name.strip().lower().replace("_", "-")] = version.strip()
    return out


def test_requirements_and_environment_name_the_same_packages():
    req = _pins((paths.REPO_ROOT / "requirements.txt").read_text().splitlines())
    env = yaml.safe_load((paths.REPO_ROOT / "environment.yml").read_text())
    pip = next(d["pip"] for d in env["dependencies"] if isinstance(d, dict))
    assert _pins(pip) == req
    assert req["torch"] == "2.13.0"
    assert "python=3.11" in env["dependencies"]
    for needed in ("jupyterlab", "papermill", "nbconvert", "pybullet", "gymnasium", "stable-baselines3", "torch",
                   "pandas", "seaborn", "panda-gym"):
        assert needed in req
    assert "-e ." in (paths.REPO_ROOT / "requirements.txt").read_text() and "-e ." in pip
