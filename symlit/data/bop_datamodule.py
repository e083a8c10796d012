"""`BopDataModule`: a BOP dataset's splits, converted once into the cache, read as YCB."""

from __future__ import annotations

import hashlib
import inspect
import json
import logging
import os
import shutil
from pathlib import Path
from typing import Any

from filelock import FileLock

from symlit.data.bop import convert_bop_models, convert_bop_split
from symlit.data.datamodule import SymmetryDataModule, plain_values
from symlit.errors import DatasetError

log = logging.getLogger(__name__)

#: Bump when the conversion's output changes.
CONVERSION_VERSION = 1
_COMPLETE = ".complete"


def _stamp(path: Path | None) -> Any:
    if path is None:
        return None
    files = sorted(path.rglob("*.json")) if path.is_dir() else [path]
    return [(str(p), p.stat().st_mtime_ns, p.stat().st_size) for p in files if p.exists()]


class BopDataModule(SymmetryDataModule):
    """The splits of ``<root>/<dataset>`` (BOP scene-wise format) for training, validation
    and test: on first use (``prepare_data``) the dataset is converted into
    ``<cache_dir>/bop/<key>/``, keyed by the dataset's JSON files and the settings: its
    objects once (:func:`symlit.data.bop.convert_bop_models`), then each split
    (:func:`symlit.data.bop.convert_bop_split`: images linked, label images and
    ``meta.mat`` written); then read by the YCB-Video reader.

    Args:
        root: the folder of BOP datasets; ``dataset``: one of them (e.g. ``ycbv``).
        train_split, val_split, test_split: split folders (e.g. ``train_real``, ``test``),
            or None.
        targets: a targets file of the test split (e.g. ``test_targets_bop19.json``).
        classes, symmetries, ycb_models: see :func:`symlit.data.bop.convert_bop_models`.
        cache_dir: cache root (``bop/`` inside); required.
        **reader: the :class:`SymmetryDataModule` reader and loader settings.
    """

    def __init__(
        self,
        root: str | Path,
        dataset: str,
        train_split: str | None,
        val_split: str | None,
        test_split: str | None,
        targets: str | None,
        classes: str | Path | None,
        symmetries: str | Path | None,
        ycb_models: str | Path | None,
        cache_dir: str | Path,
        **reader: Any,
    ) -> None:
        if cache_dir is None:
            raise ValueError("data=bop needs data.cache_dir to convert the dataset into")
        source = Path(root).expanduser() / dataset
        info = source / "models" / "models_info.json"
        if not info.is_file():
            raise DatasetError(
                f"data.root={root} data.dataset={dataset}: {info} not found (expected a BOP "
                "dataset: models/, <split>/<scene>/)"
            )
        paths = {
            key: None if value is None else Path(value).expanduser()
            for key, value in (
                ("classes", classes),
                ("symmetries", symmetries),
                ("ycb_models", ycb_models),
            )
        }
        for key, path in paths.items():
            if path is not None and not path.exists():
                raise DatasetError(f"data.{key}={path}: no such file or folder")
        splits = {"fit": train_split, "validate": val_split, "test": test_split}
        description = {
            "version": CONVERSION_VERSION,
            "source": str(source.resolve()),
            "splits": splits,
            "targets": targets,
            "stamps": {
                **{split: _stamp(source / split) for split in splits.values() if split},
                **{key: _stamp(path) for key, path in paths.items()},
                "models": _stamp(source / "models"),
            },
        }
        key = hashlib.sha1(json.dumps(description, sort_keys=True).encode()).hexdigest()[:16]
        converted = Path(cache_dir).expanduser() / "bop" / key
        lists = {name: None if s is None else f"image_sets/{s}.txt" for name, s in splits.items()}
        super().__init__(
            root=converted,
            train_list=lists["fit"],
            val_list=lists["validate"],
            test_list=lists["test"],
            classes=converted / "classes.txt",
            symmetries=converted / "symmetries.txt",
            models_root=converted / "models",
            cache_dir=cache_dir,
            **reader,
        )
        self.save_hyperparameters(
            plain_values({**self.hparams, "root": root, "dataset": dataset, **splits}),
            frame=inspect.currentframe(),
        )
        self.source, self.splits, self.targets, self.paths = source, splits, targets, paths

    def prepare_data(self) -> None:
        """Convert the splits unless the cache holds them (one process; others wait)."""
        if (self.root / _COMPLETE).is_file():
            return
        with FileLock(str(self.root) + ".lock"):
            if (self.root / _COMPLETE).is_file():
                return
            partial = self.root.with_name(f"{self.root.name}.partial-{os.getpid()}")
            shutil.rmtree(partial, ignore_errors=True)
            objects = convert_bop_models(self.source, partial, **self.paths)
            for stage, split in self.splits.items():
                if split is None:
                    continue
                targets = self.targets if stage == "test" else None
                log.info("converting %s/%s into %s", self.source, split, self.root)
                convert_bop_split(self.source, split, partial, objects, targets)
            (partial / _COMPLETE).write_text("")
            shutil.rmtree(self.root, ignore_errors=True)
            partial.rename(self.root)

    def setup(self, stage: str | None = None) -> None:
        if not (self.root / _COMPLETE).is_file():  # e.g. used without a Trainer
            self.prepare_data()
        super().setup(stage)
