"""Shared fixtures.

Tests that need the real YCB-Video sample read it from ``$SYMLIT_YCB_ROOT`` or, when that
is unset, from ``../shared/ycb`` beside the repository. ``.ci/run`` sets the variable, so in
CI a missing sample fails these tests; on a machine without it they skip with a reason.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from symlit.paths import CONFIG_DIR

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def ycb_root() -> Path:
    configured = os.environ.get("SYMLIT_YCB_ROOT")
    if configured:
        root = Path(configured).resolve()
        if not (root / "classes.txt").is_file():
            pytest.fail(f"SYMLIT_YCB_ROOT={configured} holds no YCB-Video sample (classes.txt)")
        return root
    root = (REPO_ROOT.parent / "shared" / "ycb").resolve()
    if not (root / "classes.txt").is_file():
        pytest.skip(f"no YCB-Video sample at {root}; set SYMLIT_YCB_ROOT to run these tests")
    return root


@pytest.fixture
def ycb_copy(ycb_root: Path, tmp_path: Path) -> Path:
    """A writable copy of the sample's frame and annotation files (models linked)."""
    root = tmp_path / "ycb"
    (root / "data").mkdir(parents=True)
    shutil.copytree(ycb_root / "data" / "sample", root / "data" / "sample")
    shutil.copytree(ycb_root / "image_sets", root / "image_sets")
    for name in ("classes.txt", "symmetries.txt"):
        shutil.copy(ycb_root / name, root / name)
    (root / "models").symlink_to(ycb_root / "models")
    for path in root.rglob("*"):
        if not path.is_symlink():
            path.chmod(0o755 if path.is_dir() else 0o644)
    return root


def compose_data_config(root: Path, *overrides: str) -> DictConfig:
    """The real `conf/data/ycb.yaml`, pointed at ``root``, with extra overrides."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            overrides=[
                "+data=ycb",
                f"data.root={root}",
                "data.train_list=image_sets/sample.txt",
                "data.val_list=image_sets/sample.txt",
                "data.test_list=image_sets/sample.txt",
                "data.cache_dir=null",
                *overrides,
            ]
        )
    return cfg.data
