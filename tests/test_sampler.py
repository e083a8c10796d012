"""The training order resumed inside an epoch: the batches an uninterrupted run sees."""

from __future__ import annotations

import itertools

import pytest
import torch
from torch.utils.data import Dataset

from symlit.data.dataset import InstanceRef
from symlit.data.sampler import FrameGroupedSampler, ResumableLoader

REFS = [InstanceRef(f"data/{f:04d}/000001", i, i + 1, 100) for f in range(7) for i in range(3)]


class KeyDataset(Dataset):
    """Each item is its key: (index, augmentation seed)."""

    def __len__(self) -> int:
        return len(REFS)

    def __getitem__(self, key: tuple[int, int]) -> torch.Tensor:
        return torch.tensor(key)


def make_loader(workers: int = 0, epoch_length=None) -> ResumableLoader:
    """A fresh process's loader: the same seed, nothing consumed yet."""
    return ResumableLoader(
        KeyDataset(),
        sampler=FrameGroupedSampler(REFS, torch.Generator().manual_seed(3)),
        epoch_length=epoch_length,
        batch_size=4,
        num_workers=workers,
        persistent_workers=workers > 0,
    )


def epochs(loader: ResumableLoader, count: int, limit: int | None = None) -> list[list]:
    """``count`` epochs of batches (as lists), each cut after ``limit`` batches."""
    return [[b.tolist() for b in itertools.islice(loader, limit)] for _ in range(count)]


@pytest.mark.parametrize("workers", [0, 2])
def test_a_loader_resumed_inside_an_epoch_gives_the_rest_of_it_and_the_next(workers):
    reference = epochs(make_loader(workers), 3)
    assert len(reference[0]) == 6 and reference[0] != reference[1]  # 21 items, batches of 4
    first = make_loader(workers)
    seen = epochs(first, 1)
    seen.append([b.tolist() for b in itertools.islice(first, 2)])  # killed after 2 batches
    state = first.state_dict()
    assert state["batches"] == 2
    second = make_loader(workers)
    second.load_state_dict(state)
    iterator = iter(second)
    seen[1] += [next(iterator).tolist()]  # one more, then killed again
    third = make_loader(workers)
    third.load_state_dict(second.state_dict())
    assert second.state_dict()["batches"] == 3  # counted from the epoch's start
    seen[1] += epochs(third, 1)[0]
    seen += epochs(third, 1)
    assert seen == reference


def test_a_state_saved_between_epochs_starts_the_next_epoch():
    reference = epochs(make_loader(), 3)
    before = make_loader().state_dict()  # before any epoch: the first one in full
    fresh = make_loader()
    fresh.load_state_dict(before)
    assert epochs(fresh, 1) == reference[:1]
    first = make_loader()
    epochs(first, 2)
    resumed = make_loader()
    resumed.load_state_dict(first.state_dict())
    assert epochs(resumed, 1) == reference[2:]


def test_an_epoch_cut_by_a_batch_limit_counts_as_finished():
    """Under ``limit_train_batches`` an epoch ends before the sampler does; the epoch's
    length comes from the trainer."""
    reference = epochs(make_loader(epoch_length=lambda: 3), 3, limit=3)
    first = make_loader(epoch_length=lambda: 3)
    epochs(first, 1, limit=3)
    resumed = make_loader(epoch_length=lambda: 3)
    resumed.load_state_dict(first.state_dict())
    assert epochs(resumed, 2, limit=3) == reference[1:]


def test_items_keep_their_augmentation_seed_whatever_worker_loads_them():
    one = [b.tolist() for b in make_loader(0)]
    two = [b.tolist() for b in make_loader(2)]
    assert one == two
    seeds = [seed for batch in one for _, seed in batch]
    assert len(set(seeds)) == len(REFS)
