"""SymmetryDataModule built from the real `conf/data/ycb.yaml` on the real sample."""

from __future__ import annotations

import gc
import logging
import shutil
import weakref
from pathlib import Path

import hydra
import numpy as np
import pytest
import torch

from symlit.data import DatasetError, SymmetryDataModule
from symlit.data.samples import depth_bulk
from symlit.errors import ConfigError, instantiate

from .conftest import compose_data_config


def make_datamodule(root: Path, *overrides: str) -> SymmetryDataModule:
    return hydra.utils.instantiate(compose_data_config(root, *overrides))


def gather_point_colours(batch: dict) -> torch.Tensor:
    """(B, N, 3) colour of each point's pixel, gathered from the padded crops."""
    rgb = batch["rgb"].flatten(2)  # (B, 3, H * W)
    index = batch["choose"][:, None, :].expand(-1, 3, -1)
    return rgb.gather(2, index).transpose(1, 2)


def test_batches_of_documented_shapes_with_two_workers(ycb_root):
    datamodule = make_datamodule(
        ycb_root, "data.batch_size=2", "data.num_workers=2", "data.crop_size=null"
    )
    datamodule.setup("fit")
    batches = list(datamodule.train_dataloader())
    assert len(batches) == 2  # the sample frame's 4 instances
    for batch in batches:
        batch_size, num_points = 2, 1000
        _, _, height, width = batch["rgb"].shape
        assert batch["points"].shape == (batch_size, num_points, 3)
        assert batch["points"].dtype == torch.float32
        assert batch["rgb"].shape[:2] == (batch_size, 3)
        assert batch["choose"].shape == (batch_size, num_points)
        assert batch["choose"].dtype == torch.int64
        assert int(batch["choose"].max()) < height * width
        assert batch["crop_size"].shape == (batch_size, 2)
        assert torch.all(batch["crop_size"] <= torch.tensor([height, width]))
        assert batch["plane_normals"].shape == (batch_size, 3, 3)
        assert batch["plane_points"].shape == (batch_size, 3, 3)
        assert batch["plane_mask"].shape == (batch_size, 3)
        assert batch["plane_mask"].dtype == torch.bool
        assert batch["circumference"].shape == (batch_size, 3)
        assert batch["visible_circumference"].shape == (batch_size, 3)
        assert batch["class_id"].shape == (batch_size,)
        assert batch["occlusion"].shape == (batch_size,)
        assert batch["axis"].shape == batch["axis_point"].shape == (batch_size, 3)
        assert batch["model_pose"].shape == (batch_size, 3, 4)
        # The pose's rotation is proper; the axis (where there is one) passes through the
        # planes' point, the annotation's centre, the augmentation's shift included.
        rotations = batch["model_pose"][..., :3]
        torch.testing.assert_close(
            torch.linalg.det(rotations), torch.ones(batch_size), atol=1e-4, rtol=0
        )
        has_axis = batch["has_axis"]
        torch.testing.assert_close(
            batch["axis_point"][has_axis], batch["plane_points"][has_axis][:, 0], atol=1e-5, rtol=0
        )
        assert len(batch["frame"]) == batch_size
        # Real planes are unit, padded ones zero.
        norms = batch["plane_normals"].norm(dim=-1)
        real = norms[batch["plane_mask"]]
        torch.testing.assert_close(real, torch.ones_like(real))
        assert torch.all(norms[~batch["plane_mask"]] == 0)
    classes = sorted(int(c) for batch in batches for c in batch["class_id"])
    assert classes == [1, 3, 9, 11]
    plane_counts = {
        int(class_id): int(mask.sum())
        for batch in batches
        for class_id, mask in zip(batch["class_id"], batch["plane_mask"], strict=True)
    }
    assert plane_counts == {1: 1, 3: 3, 9: 3, 11: 1}


def test_a_data_module_and_its_training_loader_are_freed_without_the_garbage_collector(
    ycb_root,
):
    """No reference cycle keeps them: their persistent workers stop when the last
    reference goes (a cycle left them to a later collection, whose worker shutdown
    waited out two 5 s timeouts)."""
    datamodule = make_datamodule(ycb_root, "data.batch_size=2", "data.num_workers=0")
    datamodule.setup("fit")
    loader = datamodule.train_dataloader()
    assert len(list(loader)) == 2
    owner, held = weakref.ref(datamodule), weakref.ref(loader)
    collecting = gc.isenabled()
    gc.disable()
    try:
        del datamodule, loader
        assert owner() is None and held() is None
    finally:
        if collecting:
            gc.enable()


def test_choose_gathers_each_points_own_pixel_after_padding(ycb_root):
    datamodule = make_datamodule(
        ycb_root, "data.batch_size=4", "data.num_workers=0", "data.crop_size=null"
    )
    datamodule.setup("test")
    dataset = datamodule.datasets["test"]
    batch = next(iter(datamodule.test_dataloader()))
    assert len({tuple(s.tolist()) for s in batch["crop_size"]}) > 1  # crops really differ
    colours = gather_point_colours(batch)
    for b in range(4):
        sample = dataset[b]
        width = sample["rgb"].shape[2]
        own = sample["rgb"].flatten(1)[:, sample["choose"]].T
        torch.testing.assert_close(colours[b], own)
        assert sample["rgb"].shape[1:] == tuple(batch["crop_size"][b].tolist())
        assert int(sample["choose"].max()) < sample["rgb"].shape[1] * width


def test_resized_crops_share_one_size(ycb_root):
    datamodule = make_datamodule(
        ycb_root, "data.batch_size=4", "data.num_workers=0", "data.crop_size=64"
    )
    datamodule.setup("test")
    batch = next(iter(datamodule.test_dataloader()))
    assert batch["rgb"].shape == (4, 3, 64, 64)
    assert int(batch["choose"].max()) < 64 * 64


def test_evaluation_samples_are_deterministic_and_training_ones_seeded(ycb_root):
    first = make_datamodule(ycb_root, "data.num_workers=0")
    first.setup()
    test_set = first.datasets["test"]
    torch.testing.assert_close(test_set[0]["points"], test_set[0]["points"])

    def training_points(seed: int) -> torch.Tensor:
        datamodule = make_datamodule(ycb_root, "data.num_workers=0", f"data.seed={seed}")
        datamodule.setup("fit")
        torch.manual_seed(seed)
        return torch.cat([batch["points"] for batch in datamodule.train_dataloader()])

    torch.testing.assert_close(training_points(3), training_points(3))
    assert not torch.allclose(training_points(3), training_points(4))
    # Augmented training points differ from the clean evaluation points of an instance.
    train_set = first.datasets["fit"]
    assert not torch.allclose(train_set[0]["points"], test_set[0]["points"])


def test_second_read_of_an_item_reuses_its_ground_truth_unchanged(ycb_root):
    datamodule = make_datamodule(ycb_root, "data.num_workers=0")
    datamodule.setup("test")
    dataset = datamodule.datasets["test"]
    first = dataset[1]
    assert set(dataset._annotations) == {1}
    second = dataset[1]  # from the stored annotation
    for key, value in first.items():
        if isinstance(value, torch.Tensor):
            torch.testing.assert_close(second[key], value, msg=key)
    assert 0 <= float(first["occlusion"]) <= 1 and bool(first["plane_mask"].any())


def test_translation_noise_moves_the_planes_with_the_points(ycb_root):
    clean = make_datamodule(ycb_root, "data.num_workers=0", "data.augmentation=null")
    clean.setup("fit")
    noisy = make_datamodule(
        ycb_root,
        "data.num_workers=0",
        "data.augmentation.depth_noise=0",
        "data.augmentation.translation_noise=0.05",
    )
    noisy.setup("fit")
    for index in range(4):
        a, b = clean.datasets["fit"][index], noisy.datasets["fit"][index]
        shift = (b["plane_points"] - a["plane_points"])[a["plane_mask"]]
        assert float(shift.norm(dim=-1).max()) > 0  # really moved
        # The planes moved by the same vector as every point (same pixels chosen).
        torch.testing.assert_close(shift, shift[:1].expand_as(shift))


def test_bad_frames_are_skipped_or_raised_by_the_switch(ycb_copy, caplog):
    (ycb_copy / "data/broken").mkdir()
    (ycb_copy / "data/broken/000001-meta.mat").write_bytes(b"junk")
    (ycb_copy / "image_sets/mixed.txt").write_text("broken/000001\nsample/000002\n")
    lists = ["data.train_list=image_sets/mixed.txt", "data.num_workers=0"]
    with caplog.at_level(logging.WARNING):
        datamodule = make_datamodule(ycb_copy, *lists, "data.skip_bad_frames=true")
        datamodule.setup("fit")
    assert len(datamodule.datasets["fit"]) == 4
    assert "broken/000001" in caplog.text
    strict = make_datamodule(ycb_copy, *lists, "data.skip_bad_frames=false")
    with pytest.raises(DatasetError, match=r"broken/000001-meta\.mat"):
        strict.setup("fit")


def test_frame_that_breaks_after_indexing_is_dropped_from_its_batch(ycb_copy, caplog):
    datamodule = make_datamodule(ycb_copy, "data.num_workers=0", "data.batch_size=4")
    datamodule.setup("test")
    (ycb_copy / "data/sample/000002-color.png").write_bytes(b"broken after indexing")
    with caplog.at_level(logging.WARNING):
        batches = list(datamodule.test_dataloader())
    assert batches == [None]
    assert "000002-color.png" in caplog.text


def test_observations_skip_a_frame_that_breaks_after_indexing(ycb_copy, caplog):
    datamodule = make_datamodule(ycb_copy, "data.num_workers=0")
    datamodule.setup("test")
    dataset = datamodule.datasets["test"]
    assert [ref.instance for ref, _, _ in dataset.observations([2, 0])] == [2, 0]
    (ycb_copy / "data/sample/000002-depth.png").write_bytes(b"broken after indexing")
    with caplog.at_level(logging.WARNING):
        assert list(dataset.observations()) == []
    assert "000002-depth.png" in caplog.text
    dataset.skip_bad_frames = False
    with pytest.raises(DatasetError, match=r"000002-depth\.png"):
        next(dataset.observations())


def test_small_instances_are_skipped(ycb_root):
    datamodule = make_datamodule(ycb_root, "data.num_workers=0", "data.min_valid_pixels=20000")
    datamodule.setup("test")
    kept = {ref.class_id: ref.valid_pixels for ref in datamodule.datasets["test"].instances}
    assert set(kept) == {1, 3, 11}  # 010_potted_meat_can has 15810 valid pixels
    assert all(count >= 20000 for count in kept.values())


def test_instance_index_is_cached_and_reused(ycb_root, tmp_path, monkeypatch):
    overrides = ("data.num_workers=0", f"data.cache_dir={tmp_path}")
    make_datamodule(ycb_root, *overrides).setup("test")
    cached = list((tmp_path / "index").glob("index-*.json"))
    assert len(cached) == 1

    def fail(*args, **kwargs):
        raise AssertionError("frames were re-read despite a cached index")

    monkeypatch.setattr("symlit.data.dataset.index_frame", fail)
    again = make_datamodule(ycb_root, *overrides)
    again.setup("test")
    assert len(again.datasets["test"]) == 4


def test_frame_grouped_sampler_is_a_seeded_permutation_keeping_frames_together():
    from symlit.data.dataset import InstanceRef
    from symlit.data.sampler import FrameGroupedSampler

    refs = [InstanceRef(f"data/{f:04d}/000001", i, i + 1, 100) for f in range(6) for i in range(3)]
    keys = [list(FrameGroupedSampler(refs, torch.Generator().manual_seed(s))) for s in (0, 0, 1)]
    orders = [[index for index, _ in run] for run in keys]
    assert sorted(orders[0]) == list(range(len(refs)))
    assert keys[0] == keys[1] and orders[0] != orders[2]
    assert len({seed for _, seed in keys[0]}) == len(refs)  # a seed per item
    frames = [refs[i].frame for i in orders[0]]
    runs = [frames[k] for k in range(len(frames)) if k == 0 or frames[k] != frames[k - 1]]
    assert len(runs) == 6  # each frame's instances come in one run


def test_prepared_instances_give_the_samples_cut_from_the_frames(ycb_root, tmp_path):
    overrides = ("data.num_workers=0", f"data.cache_dir={tmp_path}")
    prepared = make_datamodule(ycb_root, *overrides, "data.prepare_instances=true")
    direct = make_datamodule(ycb_root, *overrides, "data.prepare_instances=false")
    prepared.setup("fit")
    direct.setup("fit")
    # One store: both splits list the same frames here.
    assert len(list((tmp_path / "instances").iterdir())) == 1
    for split in ("fit", "validate"):
        a, b = prepared.datasets[split], direct.datasets[split]
        assert a.prepared is not None and b.prepared is None
        for index in range(len(a)):
            torch.manual_seed(index)  # the training augmentation's draw
            first = a[index]
            torch.manual_seed(index)
            second = b[index]
            for key, value in first.items():
                if isinstance(value, torch.Tensor):
                    assert torch.equal(value, second[key]), (split, index, key)
                else:
                    assert value == second[key]


def test_prepared_instances_are_reused_and_rebuilt_when_a_frame_changes(
    ycb_copy, tmp_path, monkeypatch
):
    import os

    cache = tmp_path / "cache"
    overrides = ("data.num_workers=0", f"data.cache_dir={cache}", "data.val_list=null")
    make_datamodule(ycb_copy, *overrides).setup("fit")
    (store,) = (cache / "instances").iterdir()
    # A killed run's partial store is removed when the store is next written.
    stale = store.with_name(f"{store.name}.partial-999999999")
    stale.mkdir()
    shutil.rmtree(store)
    make_datamodule(ycb_copy, *overrides).setup("fit")
    assert list((cache / "instances").iterdir()) == [store]

    def fail(*args, **kwargs):
        raise AssertionError("instances were prepared again despite the cache")

    with monkeypatch.context() as patch:
        patch.setattr("symlit.data.prepared.prepare_instance", fail)
        again = make_datamodule(ycb_copy, *overrides)
        again.setup("fit")
        assert again.datasets["fit"][0]["points"].shape == (1000, 3)
    color = ycb_copy / "data/sample/000002-color.png"
    os.utime(color, ns=(color.stat().st_atime_ns, color.stat().st_mtime_ns + 10**9))
    make_datamodule(ycb_copy, *overrides).setup("fit")
    assert len(list((cache / "instances").iterdir())) == 2


def test_a_frame_unreadable_when_preparing_is_reported_and_its_instances_skipped(
    ycb_copy, tmp_path, caplog
):
    overrides = ("data.num_workers=0", f"data.cache_dir={tmp_path}", "data.val_list=null")
    (ycb_copy / "data/sample/000002-color.png").write_bytes(b"broken before preparing")
    with caplog.at_level(logging.WARNING):
        datamodule = make_datamodule(ycb_copy, *overrides)
        # The split's only frame: nothing to train on, said with the frame's reason.
        expected = r"data\.train_list=.*1 of its 1 frame\(s\) could not be read, e\.g\. .*-color"
        with pytest.raises(DatasetError, match=expected):
            datamodule.setup("fit")
        assert "000002-color.png" in caplog.text
    assert not (tmp_path / "instances").exists()  # retried by the next run
    strict = make_datamodule(ycb_copy, *overrides, "data.skip_bad_frames=false")
    with pytest.raises(DatasetError, match=r"000002-color\.png"):
        strict.setup("fit")


def test_held_out_classes_leave_training_and_make_their_own_test_split(ycb_root):
    everything = make_datamodule(ycb_root, "data.num_workers=0", "data.prepare_instances=false")
    everything.setup()
    classes = [ref.class_id for ref in everything.datasets["test"].instances]
    held = everything.objects.names[classes[0] - 1]
    overrides = (
        "data.num_workers=0",
        "data.prepare_instances=false",
        f"data.holdout_classes=[{held}]",
    )
    kept = {c for c in classes if c != classes[0]}
    for test_classes, expected in (
        ("all", set(classes)),
        ("seen", kept),
        ("holdout", {classes[0]}),
    ):
        datamodule = make_datamodule(ycb_root, *overrides, f"data.test_classes={test_classes}")
        datamodule.setup()
        for split in ("fit", "validate"):
            assert {ref.class_id for ref in datamodule.datasets[split].instances} == kept
        assert {ref.class_id for ref in datamodule.datasets["test"].instances} == expected
    wrong = make_datamodule(ycb_root, "data.num_workers=0", "data.holdout_classes=[no_such]")
    with pytest.raises(ConfigError, match=r"data\.holdout_classes: 'no_such' is not a class of"):
        wrong.setup("fit")
    with pytest.raises(ConfigError, match=r"data\.holdout_classes: expected a list of classes"):
        instantiate(compose_data_config(ycb_root, "data.test_classes=holdout"))


def test_prepared_instances_from_workers_keep_no_shared_tensor(ycb_root):
    """Each tensor a worker shares holds a file descriptor while it lives; a split's
    thousands of prepared instances are kept until packed (5080 of them ran out of
    descriptors), so each is copied out on arrival."""
    from symlit.data.objects import ObjectLibrary
    from symlit.data.prepared import _owned
    from symlit.data.samples import SampleConfig, prepare_instance
    from symlit.data.ycb import read_frame

    objects = ObjectLibrary(
        ycb_root / "classes.txt", ycb_root / "symmetries.txt", ycb_root / "models", 0.004
    )
    frame = read_frame(ycb_root, "data/sample/000002", objects.num_classes)
    config = SampleConfig(1000, 50, 0.01, 64, 2.5, 64)
    item = prepare_instance(frame, 0, objects[int(frame.meta.class_ids[0])], config)
    for value in vars(item.annotation).values():
        if isinstance(value, torch.Tensor):
            value.share_memory_()
    owned = _owned(item)
    tensors = [v for v in vars(owned.annotation).values() if isinstance(v, torch.Tensor)]
    assert len(tensors) >= 6 and not any(t.is_shared() for t in tensors)
    assert torch.equal(owned.annotation.pose, item.annotation.pose)


def test_training_batches_do_not_depend_on_the_worker_count(ycb_root):
    """Workers draw nothing (the order seeds each item): any worker count, one stream."""
    epochs = []
    for workers in (0, 2):
        datamodule = make_datamodule(ycb_root, "data.batch_size=2", f"data.num_workers={workers}")
        datamodule.setup("fit")
        epochs.append(list(datamodule.train_dataloader()))
    assert len(epochs[0]) == len(epochs[1]) == 2
    for alone, parallel in zip(*epochs, strict=True):
        assert alone.keys() == parallel.keys()
        for key, value in alone.items():
            if isinstance(value, torch.Tensor):
                assert torch.equal(value, parallel[key]), key


def test_depth_gap_drops_label_pixels_off_the_objects_depth():
    """A patch at 1.00 to 1.02 m with a label bleeding onto the table 30 cm behind and onto
    an occluder 10 cm in front: with a 1 cm gap only the patch is left, without one all."""
    depth = np.full((40, 40), 1.3, dtype=np.float32)
    depth[10:30, 10:30] = np.linspace(1.0, 1.02, 20, dtype=np.float32)[None]
    depth[10:12, 10:30] = 0.9
    mask = np.zeros((40, 40), dtype=bool)
    mask[9:31, 9:31] = True
    kept = depth_bulk(mask, depth, 0.01)
    assert np.array_equal(kept, mask & (depth >= 0.99) & (depth <= 1.03))
    assert kept.sum() == 18 * 20
    assert np.array_equal(depth_bulk(mask, depth, 0.5), mask)


def test_registered_classes_keep_their_whole_labels_under_a_depth_gap(ycb_root):
    """The real sample frame's labels bleed: a 1 cm gap drops pixels of its instances but
    none of those whose class is in whole_label_classes (the classes the inference
    registers a model of), which keep exactly the gap-free sample's pixels."""
    from symlit.data.objects import ObjectLibrary
    from symlit.data.samples import SampleConfig, prepare_instance
    from symlit.data.ycb import read_frame

    objects = ObjectLibrary(
        ycb_root / "classes.txt", ycb_root / "symmetries.txt", ycb_root / "models", 0.004
    )
    frame = read_frame(ycb_root, "data/sample/000002", objects.num_classes)
    classes = [int(value) for value in frame.meta.class_ids]
    whole = SampleConfig(1000, 50, 0.01, 64, 2.5, 64)
    cut = SampleConfig(1000, 50, 0.01, 64, 2.5, 64, depth_gap=0.01)
    kept = SampleConfig(
        1000, 50, 0.01, 64, 2.5, 64, depth_gap=0.01, whole_label_classes=frozenset(classes[:2])
    )
    dropped = []
    for instance, class_id in enumerate(classes):
        model = objects[class_id]
        pixels = {
            name: len(prepare_instance(frame, instance, model, config).rows)
            for name, config in (("whole", whole), ("cut", cut), ("kept", kept))
        }
        dropped.append(pixels["whole"] - pixels["cut"])
        expected = pixels["whole"] if class_id in classes[:2] else pixels["cut"]
        assert pixels["kept"] == expected, (instance, pixels)
    assert all(count >= 0 for count in dropped) and sum(dropped[:2]) > 0, dropped
