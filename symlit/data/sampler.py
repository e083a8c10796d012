"""The training order, resumable mid-epoch: a seeded sampler and the loader that counts.

A run killed inside an epoch resumes to the same result only if it sees the same batches
from where it stopped. :class:`FrameGroupedSampler` draws an epoch's order *and* each
item's augmentation seed from one generator, so what an item becomes does not depend on
which worker loads it; :class:`ResumableLoader` records the generator's state at the
epoch's start and the batches it has handed out, and Lightning saves that with every
checkpoint and gives it back on resume (its loops restore a loader that has
``state_dict`` / ``load_state_dict``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from torch.utils.data import DataLoader, Sampler

from symlit.data.dataset import InstanceRef

#: An item key: the dataset index and the seed of its augmentation.
ItemKey = tuple[int, int]


class FrameGroupedSampler(Sampler[ItemKey]):
    """Random order that keeps each frame's instances together, with a seed per item.

    Frames are shuffled, and so are the instances within each frame; since a dataset item
    re-uses the frame it read last, each frame's images are then decoded once per epoch
    instead of once per instance. Each item comes with a 62-bit seed for its random
    sample (:meth:`symlit.data.dataset.SymmetryDataset.__getitem__` takes the pair).

    Args:
        instances: the dataset's index.
        generator: draws the order and the seeds (a new draw every epoch).
    """

    def __init__(self, instances: Sequence[InstanceRef], generator: torch.Generator) -> None:
        self.groups: dict[str, list[int]] = {}
        for index, ref in enumerate(instances):
            self.groups.setdefault(ref.frame, []).append(index)
        self.frames = list(self.groups)
        self.generator = generator
        self.size = len(instances)
        #: The generator's state before the current epoch's draws (None before the first).
        self.epoch_start: torch.Tensor | None = None
        #: Items of the next epoch to leave out (a resumed epoch's first ones), then 0.
        self.skip = 0

    def __len__(self) -> int:
        return self.size

    def __iter__(self) -> Iterator[ItemKey]:
        self.epoch_start = self.generator.get_state()
        order = []
        for f in torch.randperm(len(self.frames), generator=self.generator).tolist():
            members = self.groups[self.frames[f]]
            order += [
                members[m] for m in torch.randperm(len(members), generator=self.generator).tolist()
            ]
        seeds = torch.randint(2**62, (len(order),), generator=self.generator).tolist()
        skip, self.skip = self.skip, 0
        yield from zip(order[skip:], seeds[skip:], strict=True)


class ResumableLoader(DataLoader):
    """A training loader whose place in the epoch is part of every checkpoint.

    Args:
        dataset: indexed by the :class:`FrameGroupedSampler`'s keys.
        sampler: the order.
        epoch_length: the batches an epoch really takes (e.g. the trainer's
            ``num_training_batches`` under ``limit_train_batches``); None: all of them.
        **kwargs: the other DataLoader arguments.
    """

    def __init__(
        self,
        dataset: Any,
        sampler: Sampler,
        epoch_length: Callable[[], int | float | None] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(dataset, sampler=sampler, **kwargs)
        self.epoch_length = epoch_length
        self.delivered = 0  # batches of the current epoch handed out
        self._resume_at = 0  # ... and where a resumed epoch starts counting

    @property
    def order(self) -> FrameGroupedSampler | None:
        # Lightning swaps in its own sampler under DDP; then the epoch restarts on resume.
        return self.sampler if isinstance(self.sampler, FrameGroupedSampler) else None

    def __iter__(self) -> Iterator[Any]:
        # A generator: the count starts when the epoch does, not when Lightning asks early.
        self.delivered, self._resume_at = self._resume_at, 0
        for batch in super().__iter__():
            self.delivered += 1
            yield batch

    def _finished(self) -> bool:
        length = self.epoch_length() if self.epoch_length is not None else None
        if length is None or length == float("inf"):
            length = len(self)
        return self.delivered >= min(length, len(self))

    def state_dict(self) -> dict[str, Any]:
        """Where the order stands: the epoch's start state and the batches handed out."""
        order = self.order
        if order is None:
            return {}
        if order.epoch_start is None or self._finished():
            # Between epochs: the next one draws from the generator as it is now.
            return {"generator": order.generator.get_state(), "batches": 0}
        return {"generator": order.epoch_start, "batches": self.delivered}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Continue the order of :meth:`state_dict`'s epoch after its delivered batches."""
        order = self.order
        if order is None or not state_dict:
            return
        order.generator.set_state(state_dict["generator"])
        batches = int(state_dict["batches"])
        order.skip = batches * int(self.batch_size or 1)
        self._resume_at = batches
