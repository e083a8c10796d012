"""Where symlit finds its Hydra configs: the package ``symlit.conf``.

The YAML files live in the repository's top-level ``conf/``, which ``pyproject.toml`` maps
to ``symlit.conf``, so an editable install reads them in place and ``pip install .`` ships
them inside the package.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: The entry points' Hydra config path.
CONFIG_PATH = "pkg://symlit.conf"

#: The same folder on disk (for `hydra.initialize_config_dir` and for reading a group's YAML).
CONFIG_DIR = Path(str(files("symlit.conf")))
