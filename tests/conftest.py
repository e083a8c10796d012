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
import torch
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, open_dict

from symlit.paths import CONFIG_DIR
from symlit.train import train

REPO_ROOT = Path(__file__).resolve().parent.parent

# Under pytest-xdist (the default ``-n auto``) each worker gets its share of the cores, for
# its own work and for the commands it starts: threads of every worker contending for all
# cores made the run slower than one process.
if "PYTEST_XDIST_WORKER_COUNT" in os.environ:
    _threads = max(1, len(os.sched_getaffinity(0)) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    os.environ["OMP_NUM_THREADS"] = str(_threads)
    torch.set_num_threads(_threads)

#: Overrides of a tiny synthetic training run: 3 scenes of 2 frames, small crops.
TINY = [
    "data.scenes=3",
    "data.frames_per_scene=2",
    "data.batch_size=4",
    "data.num_workers=0",
    "data.render_workers=1",
    "data.crop_size=32",
    "data.num_points=256",
]

#: What the in-process training runs add: no sanity check (each validates at its end; the
#: command's runs in their own process keep Lightning's).
QUICK_TRAINER = ["+trainer.num_sanity_val_steps=0"]


@pytest.fixture(scope="session")
def tiny_cache(tmp_path_factory) -> Path:
    """One cache for the :data:`TINY` dataset, rendered by the first test that trains on it."""
    return tmp_path_factory.mktemp("cache")


def compose_train(*overrides: str, run_dir: Path | None = None) -> DictConfig:
    """``conf/config.yaml`` with :data:`TINY` and ``overrides``; with ``run_dir``, the
    Hydra config of a run in that folder too (what :func:`train_here` needs)."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[*TINY, *QUICK_TRAINER, *overrides],
            return_hydra_config=run_dir is not None,
        )
    if run_dir is not None:
        with open_dict(cfg):
            cfg.hydra.runtime.output_dir = str(run_dir)
    return cfg


def train_config_here(cfg: DictConfig, run_dir: Path) -> dict:
    """``symlit.train`` on a config composed with its Hydra part, in this process, writing
    its run into ``run_dir``; the metrics it wrote."""
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    HydraConfig.instance().set_config(cfg)
    try:
        return train(cfg)[0]
    finally:
        HydraConfig.instance().cfg = None


def train_here(run_dir: Path, *overrides: str) -> dict:
    """``symlit.train`` on :data:`TINY` with ``overrides``, in this process, writing its
    run into ``run_dir``; the metrics it wrote."""
    return train_config_here(compose_train(*overrides, run_dir=run_dir), run_dir)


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


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The slow tests first, then those that train on :data:`TINY`: with several workers,
    a long test then does not end the run on one worker while the others wait."""
    items.sort(
        key=lambda item: (
            item.get_closest_marker("slow") is None,
            "tiny_cache" not in getattr(item, "fixturenames", ()),
        )
    )
