"""`SyntheticDataModule`: render a seeded dataset once into a cache, then read it as YCB."""

from __future__ import annotations

import hashlib
import inspect
import json
import logging
import os
import shutil
from pathlib import Path
from typing import Any

from filelock import FileLock, Timeout

from symlit.data.datamodule import SymmetryDataModule, plain_values
from symlit.data.dataset import SymmetryDataset
from symlit.data.integrity import failed_files, read_manifest, restore_time, write_manifest
from symlit.data.ycb import FRAME_FILES, DatasetError, frame_path, read_frame_list
from symlit.synth.generate import GENERATOR_VERSION, MESH_RENDERER_VERSION, generate_dataset
from symlit.synth.scene import SceneConfig

log = logging.getLogger(__name__)

_COMPLETE = ".complete"
#: Each rendered file's size, time and checksum (:mod:`symlit.data.integrity`).
_MANIFEST = "manifest.json"


def rendered_files(root: Path) -> list[Path]:
    """Every file of a render under ``root`` (its frames, annotation and lists)."""
    return sorted(
        path
        for path in root.rglob("*")
        if path.is_file() and path.name not in (_COMPLETE, _MANIFEST)
    )


def _source_stamp(path: str | Path | None) -> Any:
    """Identify a source file or folder by its files' contents (names relative to it and
    SHA-1s): a copy elsewhere, or the same files written anew, keeps the cache."""
    if path is None:
        return None
    path = Path(path).expanduser()
    if not path.is_dir():
        return [(path.name, hashlib.sha1(path.read_bytes()).hexdigest())]
    files = [f for f in sorted(path.rglob("*")) if f.is_file()]
    return [
        (file.relative_to(path).as_posix(), hashlib.sha1(file.read_bytes()).hexdigest())
        for file in files
    ]


def synth_cache_key(
    scenes: int,
    frames_per_scene: int,
    seed: int,
    scene: SceneConfig,
    models_root: str | Path | None,
    symmetries: str | Path | None,
    classes: str | Path | None,
    png_compression: int,
    meshes_root: str | Path | None = None,
) -> str:
    """Hash of everything the rendered dataset's files depend on."""
    description = {
        "generator_version": GENERATOR_VERSION,
        "scenes": scenes,
        "frames_per_scene": frames_per_scene,
        "seed": seed,
        "scene": repr(scene),
        "models_root": _source_stamp(models_root),
        "symmetries": _source_stamp(symmetries),
        "classes": _source_stamp(classes),
        "png_compression": png_compression,
    }
    if meshes_root is not None:  # surfel renders keep their keys
        description["meshes_root"] = _source_stamp(meshes_root)
        description["mesh_renderer_version"] = MESH_RENDERER_VERSION
    return hashlib.sha1(json.dumps(description, sort_keys=True).encode()).hexdigest()[:16]


def check_rendered(root: Path) -> None:
    """Raise a :class:`DatasetError` unless every frame of ``root``'s lists has its four
    files (a render that lost files is not marked complete)."""
    missing = []
    for listing in sorted((root / "image_sets").glob("*.txt")):
        for frame_id in read_frame_list(listing):
            for suffix in FRAME_FILES:
                if not frame_path(root, frame_id, suffix).is_file():
                    missing.append(frame_path(root, frame_id, suffix))
    if missing:
        raise DatasetError(
            f"{root}: the render is incomplete, {len(missing)} file(s) missing (e.g. "
            f"{missing[0]}); it is not used"
        )


class SyntheticDataModule(SymmetryDataModule):
    """Rendered scenes in the YCB-Video layout, read by the same reader as real data.

    On first use (``prepare_data``) the dataset is rendered into
    ``<cache_dir>/synth/<hash of the generator's parameters>`` with a progress bar; later
    runs with the same parameters reuse it, changed parameters render a new one. An
    interrupted render is discarded and redone. A later run checks the files against the
    render's manifest, and redraws the scenes of a missing, truncated or overwritten file,
    or of a frame that cannot be decoded, from their seeds (one warning line each).

    Args:
        scenes, frames_per_scene, generator_seed: dataset size and seed.
        scene: layout, camera and sensor settings.
        models_root, symmetries, classes: render these real models instead of the
            procedural library (``symmetries`` is required with ``models_root``).
        meshes_root: render the real models from their textured meshes
            (``<class>/textured.obj``) instead of surfels of their points.
        render_workers: processes used for rendering.
        png_compression: zlib level of the colour and depth PNGs (see
            :func:`symlit.synth.generate.generate_dataset`).
        cache_dir: cache root (``synth/`` and ``index/`` inside); required.
        **reader: the :class:`SymmetryDataModule` reader and loader settings.
    """

    def __init__(
        self,
        scenes: int,
        frames_per_scene: int,
        generator_seed: int,
        scene: SceneConfig,
        cache_dir: str | Path,
        png_compression: int,
        models_root: str | Path | None,
        symmetries: str | Path | None,
        classes: str | Path | None,
        meshes_root: str | Path | None,
        render_workers: int,
        **reader: Any,
    ) -> None:
        # The renderer's settings by their config keys, as the reader's are saved (the
        # cache folder is the reader's; the worker count changes no pixel).
        rendering = {
            name: value
            for name, value in locals().items()
            if name not in ("self", "__class__", "reader", "cache_dir", "render_workers")
        }
        if cache_dir is None:
            raise ValueError("the synthetic dataset needs data.cache_dir to render into")
        if models_root is not None and symmetries is None:
            raise ValueError("data.models_root needs data.symmetries (the models' planes)")
        if meshes_root is not None and models_root is None:
            raise ValueError("data.meshes_root needs data.models_root (the models' points)")
        for name, path in (
            ("models_root", models_root),
            ("symmetries", symmetries),
            ("meshes_root", meshes_root),
        ):
            if path is not None and not Path(path).expanduser().exists():
                raise DatasetError(f"data.{name}={path}: no such file or folder")
        key = synth_cache_key(
            scenes,
            frames_per_scene,
            generator_seed,
            scene,
            models_root,
            symmetries,
            classes,
            png_compression,
            meshes_root,
        )
        root = Path(cache_dir).expanduser() / "synth" / key
        super().__init__(
            root=root,
            train_list="image_sets/train.txt",
            val_list="image_sets/val.txt",
            test_list="image_sets/test.txt",
            classes=root / "classes.txt",
            symmetries=root / "symmetries.txt",
            models_root=root / "models",
            meshes_root=meshes_root,
            cache_dir=cache_dir,
            **reader,
        )
        # The checkpoints' settings: the reader's and the renderer's, by their config keys.
        self.save_hyperparameters(
            plain_values({**self.hparams, **rendering}), frame=inspect.currentframe()
        )
        self.generator = {
            "scenes": scenes,
            "frames_per_scene": frames_per_scene,
            "seed": generator_seed,
            "config": scene,
            "models_root": models_root,
            "symmetries": symmetries,
            "classes_file": classes,
            "meshes_root": meshes_root,
            "workers": render_workers,
            "png_compression": png_compression,
        }

    @property
    def is_rendered(self) -> bool:
        return (self.root / _COMPLETE).is_file()

    def prepare_data(self) -> None:
        """Render the dataset unless the cache already holds it (runs on one process).

        A lock file beside the dataset makes concurrent runs on one cache wait for a
        single render. Each render goes to a folder of its own (``<key>.partial-<pid>``),
        is checked against its frame lists, and is renamed into place only when complete.
        """
        if self.is_rendered:
            log.info("using the cached synthetic dataset %s", self.root)
            self._check_render()
            return
        lock = FileLock(str(self.root) + ".lock")
        try:
            lock.acquire(timeout=0)
        except Timeout:
            log.info("waiting for another run rendering %s (%s)", self.root, lock.lock_file)
            lock.acquire()
        try:
            if self.is_rendered:  # rendered by the run this one waited for
                log.info("using the cached synthetic dataset %s", self.root)
                return
            if self.root.exists():
                log.warning("discarding an incomplete synthetic dataset at %s", self.root)
                shutil.rmtree(self.root)
            for stale in self.root.parent.glob(f"{self.root.name}.partial*"):
                log.warning("removing the unfinished render %s", stale)
                shutil.rmtree(stale, ignore_errors=True)
            log.info("rendering the synthetic dataset into %s", self.root)
            partial = self.root.with_name(f"{self.root.name}.partial-{os.getpid()}")
            generate_dataset(partial, **self.generator)
            check_rendered(partial)
            write_manifest(partial, rendered_files(partial), partial / _MANIFEST)
            (partial / _COMPLETE).write_text("")
            partial.rename(self.root)
        finally:
            lock.release()

    def _check_render(self) -> None:
        """Redraw what fails the render's manifest (a render without one gets one)."""
        records = read_manifest(self.root / _MANIFEST)
        if records is None:
            log.warning(
                "%s: no readable %s (an older render, or a damaged one): recording the files "
                "as they are (an undecodable frame is still redrawn when read)",
                self.root,
                _MANIFEST,
            )
            with FileLock(str(self.root) + ".lock"):
                write_manifest(self.root, rendered_files(self.root), self.root / _MANIFEST)
            return
        failures = failed_files(self.root, records)
        if failures:
            self.redraw(failures)

    def redraw(self, damaged: dict[str, str]) -> None:
        """Render the scenes of ``damaged`` files (root-relative names, with why) again
        from their seeds, and put their files in place of the damaged ones."""
        scenes = sorted({int(Path(name).parts[1]) for name in damaged if name.startswith("data/")})
        first = next(iter(damaged.values()))
        log.warning(
            "redrawing %d damaged file(s) of %s, scene(s) %s: %s",
            len(damaged),
            self.root,
            scenes,
            first,
        )
        with FileLock(str(self.root) + ".lock"):
            partial = self.root.with_name(f"{self.root.name}.redraw-{os.getpid()}")
            shutil.rmtree(partial, ignore_errors=True)
            try:
                generate_dataset(partial, **self.generator, progress=False, only_scenes=scenes)
                for name in damaged:
                    (partial / name).replace(self.root / name)
            finally:
                shutil.rmtree(partial, ignore_errors=True)
            records = read_manifest(self.root / _MANIFEST) or {}
            still = failed_files(self.root, {n: records[n] for n in damaged if n in records})
            for name in set(damaged) - set(still):
                if name in records:  # the same bytes: the keyed caches stay valid
                    restore_time(self.root / name, records[name])
            if still or not records:  # another machine's arithmetic: other bytes
                log.warning(
                    "%s: %d redrawn file(s) differ from the first render's bytes; recorded anew",
                    self.root,
                    len(still),
                )
                write_manifest(self.root, rendered_files(self.root), self.root / _MANIFEST)

    def _build_dataset(self, split: str) -> SymmetryDataset:
        dataset = super()._build_dataset(split)
        unreadable: dict[str, str] = {}  # each frame's first reason
        for frame, instance, why in dataset.skipped:
            if instance is None:
                unreadable.setdefault(frame, why)
        if not unreadable:
            return dataset
        # A frame the reader could not decode is redrawn from its seed, then read again.
        damaged = {
            str(frame_path(self.root, frame, suffix).relative_to(self.root)): unreadable[frame]
            for frame in sorted(unreadable)
            for suffix in FRAME_FILES
        }
        self.redraw(damaged)
        return super()._build_dataset(split)

    def setup(self, stage: str | None = None) -> None:
        if not self.is_rendered:  # e.g. used without a Trainer
            self.prepare_data()
        super().setup(stage)
