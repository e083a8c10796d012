# The package symlit.conf (pyproject.toml maps it to this folder): Hydra's pkg://symlit.conf.
