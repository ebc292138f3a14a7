# conda env create -f environment.yml && conda activate hr
# Mirrors requirements.txt (tests/test_environment.py checks that both name the same packages and pins).
name: hr
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - stable-baselines3==2.9.2
      - gymnasium==1.4.0
      - panda-gym==3.0.7
      - pybullet==3.2.7
      - mujoco==3.3.7
      - gymnasium-robotics==1.4.2
      - numpy==2.4.6
      - pandas==3.1.2
      - pyarrow==26.0.1
      - scipy==1.17.1
      - threadpoolctl==3.8.0
      - matplotlib==3.11.2
      - seaborn==0.13.2
      - pyyaml==6.0.4
      - tqdm==4.70.1
      - jupyterlab==4.6.7
      - papermill==2.7.0
      - nbconvert==7.18.0
      - nbformat==5.11.1
      - ipykernel==7.4.0
      - nbval==0.11.0
      - pytest==9.2.0
      - selenium==4.51.0
      - pdoc==16.0.0
      - -e .
