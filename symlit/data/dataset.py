"""A map-style dataset of object instances over frame lists in the YCB-Video layout."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import zlib
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from symlit.data.augment import Augmentation
from symlit.data.objects import ObjectLibrary
from symlit.data.prepared import PreparedInstances
from symlit.data.samples import (
    InstanceAnnotation,
    Sample,
    SampleConfig,
    annotate_instance,
    build_sample,
    draw_sample,
    prepare_instance,
    unannotated_instance,
    valid_pixel_mask,
)
from symlit.data.ycb import DatasetError, Frame, frame_path, read_frame
from symlit.progress import with_progress

log = logging.getLogger(__name__)

#: Bump when the index layout changes, so stale cache files are not reused.
_INDEX_VERSION = 2
#: Frame loops longer than this show their progress (shorter ones end before a line would).
PROGRESS_FROM = 200


@dataclass(frozen=True)
class InstanceRef:
    """Where one instance lives: its frame, its row in the meta file, its class and size."""

    frame: str
    instance: int
    class_id: int
    valid_pixels: int


def frame_instances(
    frame: Frame, min_valid_pixels: int
) -> tuple[list[InstanceRef], list[tuple[int, int]]]:
    """The instances of a frame with at least ``min_valid_pixels`` valid pixels, and
    ``(instance, valid pixels)`` of those with fewer."""
    refs, small = [], []
    for instance, class_id in enumerate(frame.meta.class_ids.tolist()):
        count = int(valid_pixel_mask(frame, instance).sum())
        if count >= min_valid_pixels:
            refs.append(InstanceRef(frame.frame_id, instance, class_id, count))
        else:
            small.append((instance, count))
    return refs, small


def index_frame(
    root: Path, frame_id: str, objects: ObjectLibrary, min_valid_pixels: int
) -> list[InstanceRef]:
    """The instances of one frame with at least ``min_valid_pixels`` valid pixels."""
    frame = read_frame(root, frame_id, objects.num_classes, load_color=False)
    return frame_instances(frame, min_valid_pixels)[0]


def _index_key(root: Path, frames: Sequence[str], min_valid_pixels: int) -> str:
    digest = hashlib.sha1()
    digest.update(f"{_INDEX_VERSION}|{root.resolve()}|{min_valid_pixels}".encode())
    for frame_id in frames:
        meta = frame_path(root, frame_id, "meta.mat")
        label = frame_path(root, frame_id, "label.png")
        stamps = [p.stat().st_mtime_ns if p.exists() else -1 for p in (meta, label)]
        digest.update(f"|{frame_id}:{stamps[0]}:{stamps[1]}".encode())
    return digest.hexdigest()


#: What a dataset left out: ``(frame id, instance or None for the whole frame, why)``.
Skipped = tuple[str, int | None, str]


def skipped_report(skipped: Sequence[Skipped]) -> list[str]:
    """Lines that report what was left out, a count first (none when nothing was)."""
    if not skipped:
        return []
    lines = [f"skipped {len(skipped)} frame(s) or instance(s):"]
    for frame_id, instance, why in skipped:
        where = frame_id if instance is None else f"{frame_id} instance {instance}"
        lines.append(f"  {where}: {why}")
    return lines


def require_instances(
    count: int,
    frames: Sequence[str],
    skipped: Sequence[Skipped],
    where: str,
    min_valid_pixels: int,
    task: str,
) -> None:
    """Raise a :class:`DatasetError` ``"<where>: ..."`` when ``count`` usable instances is
    none: no frames listed, every frame unreadable (the first reason given), or no
    instance with ``min_valid_pixels`` pixels with depth; ``task`` ends it ("nothing to
    <task>")."""
    if count > 0:
        return
    if not frames:
        raise DatasetError(f"{where}: lists no frames; nothing to {task}")
    unreadable = [why for _, instance, why in skipped if instance is None]
    detail = (
        f"; {len(unreadable)} of its {len(frames)} frame(s) could not be read, e.g. {unreadable[0]}"
        if unreadable
        else f" in its {len(frames)} frame(s)"
    )
    raise DatasetError(
        f"{where}: no instance with at least data.min_valid_pixels = {min_valid_pixels} "
        f"pixels with depth{detail}; nothing to {task}"
    )


def build_index(
    root: Path,
    frames: Sequence[str],
    objects: ObjectLibrary,
    min_valid_pixels: int,
    skip_bad_frames: bool,
    cache_dir: Path | None = None,
    description: str = "Indexing frames",
) -> tuple[list[InstanceRef], list[Skipped]]:
    """Scan frames for instances; optionally cache the result keyed by files and mtimes.

    A frame that cannot be read raises, or is logged and left out when ``skip_bad_frames``;
    an index with a skipped frame is not cached, so the next run reads it again. A cache
    file that cannot be read or fails its checksum is rebuilt with a warning naming it.

    Returns:
        the instances, and the frames left out.
    """
    cache_file = None
    if cache_dir is not None:
        cache_file = Path(cache_dir) / f"index-{_index_key(root, frames, min_valid_pixels)}.json"
        if cache_file.is_file():
            try:
                stored = json.loads(cache_file.read_text())
                entries = stored["instances"]
                if zlib.crc32(json.dumps(entries).encode()) != stored["crc32"]:
                    raise ValueError("its entries differ from those written (checksum)")
                return [InstanceRef(**entry) for entry in entries], []
            except (OSError, ValueError, TypeError, KeyError) as error:
                log.warning("rebuilding the unreadable index cache %s: %s", cache_file, error)
    refs: list[InstanceRef] = []
    skipped: list[Skipped] = []
    for frame_id in with_progress(frames, description, enabled=len(frames) > PROGRESS_FROM):
        try:
            refs.extend(index_frame(root, frame_id, objects, min_valid_pixels))
        except DatasetError as error:
            if not skip_bad_frames:
                raise
            skipped.append((frame_id, None, str(error)))
            log.warning("skipping frame %s: %s", frame_id, error)
    if skipped:
        log.warning(
            "%d of %d frames under %s could not be read and were skipped",
            len(skipped),
            len(frames),
            root,
        )
    if cache_file is not None and not skipped:
        cache_file.parent.mkdir(parents=True, exist_ok=True)
        # A name of this process's own: DDP ranks index the same frames at once.
        tmp = cache_file.with_name(f"{cache_file.stem}.tmp-{os.getpid()}")
        entries = [ref.__dict__ for ref in refs]
        crc = zlib.crc32(json.dumps(entries).encode())
        tmp.write_text(json.dumps({"crc32": crc, "instances": entries}))
        tmp.replace(cache_file)
    return refs, skipped


class SymmetryDataset(Dataset):
    """One item per object instance with at least ``min_valid_pixels`` valid pixels.

    Args:
        root: dataset root in the YCB-Video layout.
        frames: root-relative frame ids.
        objects: the dataset's class models.
        config: sampling options.
        augmentation: training-time perturbations, or None for evaluation.
        seed: base seed; without augmentation, item ``i`` is the same on every call.
        skip_bad_frames: log and skip unreadable frames (``__getitem__`` then returns
            None, which :func:`symlit.data.collate.collate_samples` drops) instead of raising.
        cache_dir: where to cache the instance index, or None.
        prepare: work out the fixed part of every instance's samples once
            (:class:`PreparedInstances`), so that an item only draws the random part;
            False reads the item's frame for every item.
        prepared_dir: where the prepared instances are cached (built when missing), or
            None to keep them in memory only.
        prepare_workers: processes that build the prepared instances.
        classes: keep only the instances of these class ids (None: all).
    """

    def __init__(
        self,
        root: str | Path,
        frames: Sequence[str],
        objects: ObjectLibrary,
        config: SampleConfig,
        augmentation: Augmentation | None = None,
        seed: int = 0,
        skip_bad_frames: bool = False,
        cache_dir: str | Path | None = None,
        prepare: bool = False,
        prepared_dir: str | Path | None = None,
        prepare_workers: int = 0,
        classes: Collection[int] | None = None,
    ) -> None:
        self.root = Path(root)
        self.objects = objects
        self.config = config
        self.augmentation = augmentation
        self.seed = seed
        self.skip_bad_frames = skip_bad_frames
        #: The frames listed, in order.
        self.frames = list(frames)
        #: What was left out: unreadable frames (and instances, once observed).
        self.skipped: list[Skipped]
        self.instances, self.skipped = build_index(
            self.root,
            list(frames),
            objects,
            config.min_valid_pixels,
            skip_bad_frames,
            None if cache_dir is None else Path(cache_dir),
        )
        if classes is not None:
            self.instances = [ref for ref in self.instances if ref.class_id in classes]
        self.prepared: PreparedInstances | None = None
        if prepare:
            self.prepared = PreparedInstances.cached(
                None if prepared_dir is None else Path(prepared_dir),
                self.root,
                [(ref.frame, ref.instance) for ref in self.instances],
                objects,
                config,
                skip_bad_frames,
                prepare_workers,
            )
            self.skipped.extend(
                (frame, None, why) for frame, why in self.prepared.unreadable.items()
            )
        self._frame_cache: tuple[str, Frame] | None = None
        # Ground truth and visibility do not change between epochs: worked out once per
        # item (in each worker process).
        self._annotations: dict[int, InstanceAnnotation] = {}

    def __len__(self) -> int:
        return len(self.instances)

    def frame(self, frame_id: str) -> Frame:
        """A frame of the dataset, colour loaded; consecutive calls for one frame
        (evaluation order) decode its images once."""
        if self._frame_cache is None or self._frame_cache[0] != frame_id:
            frame = read_frame(self.root, frame_id, self.objects.num_classes)
            self._frame_cache = (frame_id, frame)
        return self._frame_cache[1]

    def observations(
        self, indices: Iterable[int] | None = None
    ) -> Iterator[tuple[InstanceRef, Frame, InstanceAnnotation]]:
        """Every indexed instance (or those at ``indices``) with its frame (no colour
        decoded) and ground truth.

        Instances of one frame share one :class:`Frame`. A frame that cannot be read raises,
        or is logged and its instances left out when ``skip_bad_frames``.
        """
        refs = self.instances if indices is None else [self.instances[i] for i in indices]
        frame: Frame | None = None
        for ref in refs:
            try:
                if frame is None or frame.frame_id != ref.frame:
                    frame = read_frame(self.root, ref.frame, self.objects.num_classes, False)
                model = self.objects[ref.class_id]
                annotation = annotate_instance(
                    frame, ref.instance, model, self.config.visibility_tolerance
                )
            except DatasetError as error:
                if not self.skip_bad_frames:
                    raise
                log.warning("skipping instance %d of frame %s: %s", ref.instance, ref.frame, error)
                self.skipped.append((ref.frame, ref.instance, str(error)))
                continue
            yield ref, frame, annotation

    def annotations(self) -> Iterator[tuple[InstanceRef, InstanceAnnotation]]:
        """Every indexed instance with its ground truth (no colour decoded, no sampling)."""
        for ref, _, annotation in self.observations():
            yield ref, annotation

    def _rng(self, index: int, draw: int | None) -> np.random.Generator:
        if self.augmentation is None:
            return np.random.default_rng([self.seed, index])
        if draw is None:  # indexed without the sampler's seed: a draw of torch's generator
            draw = int(torch.randint(2**62, ()))
        return np.random.default_rng([self.seed, index, draw])

    def __getitem__(self, key: int | tuple[int, int]) -> Sample | None:
        """Item ``index`` or ``(index, draw)``: ``draw`` seeds a training sample's random
        choices (:class:`symlit.data.sampler.FrameGroupedSampler` gives one per item)."""
        index, draw = key if isinstance(key, tuple) else (key, None)
        ref = self.instances[index]
        if self.prepared is not None:
            prepared = self.prepared[index]
            if prepared is None:  # its frame was reported unreadable when prepared
                log.warning("skipping instance %d of frame %s", ref.instance, ref.frame)
                return None
            return draw_sample(
                prepared, self.config.num_points, self._rng(index, draw), self.augmentation
            )
        try:
            frame = self.frame(ref.frame)
            model = self.objects[ref.class_id]
            annotation = self._annotations.get(index)
            if annotation is None:
                annotation = annotate_instance(
                    frame, ref.instance, model, self.config.visibility_tolerance
                )
                self._annotations[index] = annotation
            return build_sample(
                frame,
                ref.instance,
                model,
                self.config,
                self._rng(index, draw),
                self.augmentation,
                annotation,
            )
        except DatasetError as error:
            if not self.skip_bad_frames:
                raise
            log.warning("skipping instance %d of frame %s: %s", ref.instance, ref.frame, error)
            return None


#: Reads a frame by id, with its colour image when the flag is True.
FrameReader = Callable[[str, bool], Frame]


class FrameInstanceDataset(Dataset):
    """One item per instance of frames without ground truth: the frames to predict on.

    Items are the samples :class:`SymmetryDataset` would cut (same keys, no augmentation),
    with no planes and an unknown (NaN) occlusion. Instances with fewer than
    ``config.min_valid_pixels`` valid pixels are logged and listed in :attr:`skipped`; so
    are frames that cannot be read, when ``skip_bad_frames``.

    Args:
        frame_ids: the frames, in order.
        read: reads one frame (e.g. :func:`symlit.data.ycb.read_frame` with
            ``annotated=False``, or a frame already in memory).
        config: sampling options.
        seed: item ``i``'s points are chosen with the seed ``(seed, i)``.
        skip_bad_frames: log and skip unreadable frames instead of raising.
    """

    def __init__(
        self,
        frame_ids: Sequence[str],
        read: FrameReader,
        config: SampleConfig,
        seed: int,
        skip_bad_frames: bool,
    ) -> None:
        self.read = read
        self.config = config
        self.seed = seed
        self.instances: list[InstanceRef] = []
        #: What was left out.
        self.skipped: list[Skipped] = []
        for frame_id in with_progress(
            frame_ids, "Indexing frames", enabled=len(frame_ids) > PROGRESS_FROM
        ):
            try:
                frame = read(frame_id, False)
            except DatasetError as error:
                if not skip_bad_frames:
                    raise
                log.warning("skipping frame %s: %s", frame_id, error)
                self.skipped.append((frame_id, None, str(error)))
                continue
            refs, small = frame_instances(frame, config.min_valid_pixels)
            self.instances.extend(refs)
            for instance, count in small:
                why = (
                    f"{count} pixels with depth, fewer than data.min_valid_pixels = "
                    f"{config.min_valid_pixels}"
                )
                log.warning(
                    "skipping instance %d (label %d) of frame %s: %s",
                    instance,
                    frame.meta.label_value(instance),
                    frame_id,
                    why,
                )
                self.skipped.append((frame_id, instance, why))
        self._frame_cache: tuple[str, Frame] | None = None

    def __len__(self) -> int:
        return len(self.instances)

    def frame(self, frame_id: str) -> Frame:
        """A frame, colour loaded (the last one read is kept)."""
        if self._frame_cache is None or self._frame_cache[0] != frame_id:
            self._frame_cache = (frame_id, self.read(frame_id, True))
        return self._frame_cache[1]

    def __getitem__(self, index: int) -> Sample:
        ref = self.instances[index]
        frame = self.frame(ref.frame)
        annotation = unannotated_instance(frame, ref.instance)
        prepared = prepare_instance(frame, ref.instance, None, self.config, annotation)
        rng = np.random.default_rng([self.seed, index])
        return draw_sample(prepared, self.config.num_points, rng)
