"""Where symlit finds its Hydra configs."""

from __future__ import annotations

from pathlib import Path

#: The repository's `conf/` folder (symlit is installed in editable/development mode).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "conf"

if not CONFIG_DIR.is_dir():  # pragma: no cover - only for broken installs
    raise ImportError(
        f"symlit's config folder {CONFIG_DIR} is missing: install symlit from a clone with "
        "`pip install -e .` so that `conf/` sits beside the package"
    )
