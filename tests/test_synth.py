"""The synthetic generator, checked through the real YCB-Video reader."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io
import torch
from hydra import compose, initialize_config_dir
from scipy.spatial import cKDTree

from symlit.data import (
    DatasetError,
    ObjectLibrary,
    SampleConfig,
    build_sample,
    read_frame,
    read_frame_list,
)
from symlit.data.samples import annotate_instance
from symlit.errors import instantiate
from symlit.geometry import plane_from_normal_point, reflect_points, transform_points
from symlit.paths import CONFIG_DIR
from symlit.synth import generate_dataset
from symlit.synth.__main__ import main as synth_main
from symlit.synth.datamodule import synth_cache_key
from symlit.synth.shapes import PointModel, procedural_library

from .conftest import REPO_ROOT


def composed(config_name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


@pytest.fixture(scope="module")
def synth_cfg():
    """The real `conf/synth.yaml` (scene and reader settings)."""
    return composed("synth", "out=unused")


@pytest.fixture(scope="module")
def clean_dataset(tmp_path_factory, synth_cfg) -> Path:
    """A small procedural dataset rendered with the sensor noise off."""
    out = tmp_path_factory.mktemp("clean")
    scene = instantiate(synth_cfg.scene, noise=False)
    generate_dataset(out, scenes=4, frames_per_scene=2, seed=3, config=scene, progress=False)
    return out


def all_frames(root: Path) -> list[str]:
    return [
        f
        for split in ("train", "val", "test")
        for f in read_frame_list(root / "image_sets" / f"{split}.txt")
    ]


def test_layout_and_splits(clean_dataset):
    assert (clean_dataset / "classes.txt").read_text().splitlines()[0] == "box_cereal"
    names = (clean_dataset / "classes.txt").read_text().split()
    for name in names:
        assert (clean_dataset / "models" / name / "points.xyz").is_file()
    splits = {
        s: read_frame_list(clean_dataset / "image_sets" / f"{s}.txt")
        for s in ("train", "val", "test")
    }
    assert sum(len(v) for v in splits.values()) == 8
    scenes = {s: {f.split("/")[1] for f in frames} for s, frames in splits.items()}
    assert not (scenes["train"] & scenes["val"]) and not (scenes["train"] & scenes["test"])
    meta = scipy.io.loadmat(clean_dataset / "data/0000/000001-meta.mat")
    assert {"cls_indexes", "poses", "intrinsic_matrix", "factor_depth"} <= set(meta)


def test_round_trip_points_lie_on_the_posed_shapes(clean_dataset, synth_cfg):
    objects = ObjectLibrary(
        clean_dataset / "classes.txt",
        clean_dataset / "symmetries.txt",
        clean_dataset / "models",
        synth_cfg.reader.circumference_band,
    )
    shapes = {shape.name: shape for shape in procedural_library()}
    config = SampleConfig(
        1000,
        synth_cfg.reader.min_valid_pixels,
        synth_cfg.reader.visibility_tolerance,
        synth_cfg.reader.depth_window,
        synth_cfg.reader.depth_window_scale,
    )
    checked = 0
    surfaces: dict[str, cKDTree] = {}
    for frame_id in all_frames(clean_dataset):
        frame = read_frame(clean_dataset, frame_id, objects.num_classes)
        renderer_occlusion = scipy.io.loadmat(clean_dataset / f"{frame_id}-meta.mat")["occlusion"]
        for instance, class_id in enumerate(frame.meta.class_ids.tolist()):
            model = objects[class_id]
            gt = annotate_instance(frame, instance, model, config.visibility_tolerance)
            assert abs(gt.occlusion - renderer_occlusion[instance, 0]) <= 0.05, frame_id
            if gt.valid_pixels < config.min_valid_pixels:
                continue
            sample = build_sample(frame, instance, model, config, np.random.default_rng(0))
            # Compare with the shape's dense surface, not its sparse written model points:
            # the points taken into the model frame, against a k-d tree of it per shape.
            if model.name not in surfaces:
                surfaces[model.name] = cKDTree(shapes[model.name].sample(0.001).points)
            pose = torch.as_tensor(frame.meta.poses[instance], dtype=torch.float64)
            local = (sample["points"].double() - pose[:, 3]) @ pose[:, :3]
            error, _ = surfaces[model.name].query(local.numpy())
            assert float(np.median(error)) < 0.003, (frame_id, model.name)
            checked += 1
    assert checked >= 15


@pytest.mark.parametrize("shape", procedural_library(), ids=lambda s: s.name)
def test_procedural_planes_map_each_shape_onto_itself(clean_dataset, shape, synth_cfg):
    objects = ObjectLibrary(
        clean_dataset / "classes.txt",
        clean_dataset / "symmetries.txt",
        clean_dataset / "models",
        synth_cfg.reader.circumference_band,
    )
    model = objects[objects.names.index(shape.name) + 1]
    assert model.num_planes == len(shape.symmetry.normals)
    for normal, point in zip(model.plane_normals, model.plane_points, strict=True):
        mirrored = reflect_points(model.points, plane_from_normal_point(normal, point))
        error = torch.cdist(mirrored, model.points).min(dim=1).values
        assert float(error.median()) < 0.001, shape.name
    if model.num_planes == 0 and shape.kind in ("step", "ell"):
        # Shapes without planes really have none among the coordinate planes: a good part
        # of the mirrored shape lands off the shape.
        for normal in torch.eye(3):
            plane = plane_from_normal_point(normal, model.points.mean(dim=0))
            error = torch.cdist(reflect_points(model.points, plane), model.points).min(dim=1)
            assert float(error.values.quantile(0.9)) > 0.005, shape.name


def test_same_seed_gives_byte_identical_files(tmp_path, synth_cfg, capsys):
    scene = instantiate(synth_cfg.scene)
    first, second, other = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    generate_dataset(first, 3, 1, seed=7, config=scene, workers=1, progress=False)
    generate_dataset(second, 3, 1, seed=7, config=scene, workers=2, progress=True)
    # Without a terminal the pool's progress is a line in the log, not a bar drawn at the end.
    assert "Rendering 3 frames: 3/3 (100%)" in capsys.readouterr().err
    generate_dataset(other, 1, 1, seed=8, config=scene, workers=1, progress=False)
    files = sorted(p.relative_to(first) for p in first.rglob("*") if p.is_file())
    assert len(files) > 20
    assert files == sorted(p.relative_to(second) for p in second.rglob("*") if p.is_file())
    for relative in files:
        assert (first / relative).read_bytes() == (second / relative).read_bytes(), relative
    color = "data/0000/000001-color.png"
    assert (first / color).read_bytes() != (other / color).read_bytes()


def test_png_compression_changes_file_sizes_not_pixels(tmp_path, synth_cfg):
    scene = instantiate(synth_cfg.scene)
    stored, packed = tmp_path / "stored", tmp_path / "packed"
    generate_dataset(stored, 2, 1, seed=7, config=scene, progress=False, png_compression=0)
    generate_dataset(packed, 2, 1, seed=7, config=scene, progress=False, png_compression=9)
    for suffix in ("color", "depth", "label"):
        relative = f"data/0001/000001-{suffix}.png"
        a = cv2.imread(str(stored / relative), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(packed / relative), cv2.IMREAD_UNCHANGED)
        assert a.dtype == b.dtype and np.array_equal(a, b), relative
    for suffix in ("color", "depth"):
        relative = f"data/0001/000001-{suffix}.png"
        assert (stored / relative).stat().st_size > 1.5 * (packed / relative).stat().st_size
    with pytest.raises(ValueError, match="png_compression"):
        generate_dataset(tmp_path / "bad", 1, 1, seed=7, config=scene, png_compression=10)


def test_noise_degrades_depth_like_a_sensor(tmp_path, synth_cfg):
    scene = synth_cfg.scene
    clean, noisy = tmp_path / "clean", tmp_path / "noisy"
    generate_dataset(clean, 1, 1, 5, instantiate(scene, noise=False), progress=False)
    generate_dataset(noisy, 1, 1, 5, instantiate(scene), progress=False)
    a = read_frame(clean, "data/0000/000001")
    b = read_frame(noisy, "data/0000/000001")
    both = (a.depth > 0) & (b.depth > 0)
    difference = (b.depth - a.depth)[both]
    expected = scene["depth_noise"] * float(np.mean(a.depth[both] ** 2))
    assert 0.5 * expected < float(difference.std()) < 2.0 * expected
    lost = (a.depth > 0) & (b.depth == 0)
    assert lost.sum() > 100  # holes at depth edges
    assert np.array_equal(a.label, b.label)


def test_the_ycb_video_sensor_preset(tmp_path, synth_cfg):
    """`scene=ycb_video`: whole-millimetre depth, smoother than the default sensor's, and
    object colours that vary within an object and say nothing about its class."""
    preset = composed("synth", "out=unused", "scene=ycb_video").scene
    assert preset.depth_quantum == 0.001 and preset.random_colors
    default, real = tmp_path / "default", tmp_path / "real"
    # Seed 6: class 7 is in view in all three scenes.
    generate_dataset(default, 3, 1, 6, instantiate(synth_cfg.scene), progress=False)
    generate_dataset(real, 3, 1, 6, instantiate(preset), progress=False)
    roughness, spread, means = {}, {}, {}
    for name, root in (("default", default), ("real", real)):
        for scene in range(3):
            frame = read_frame(root, f"data/{scene:04d}/000001")
            if name == "real":
                millimetres = frame.depth[frame.depth > 0] * 1000
                assert np.allclose(millimetres, np.rint(millimetres), atol=1e-6)
            rows = np.where(frame.depth > 0, frame.depth, np.nan)
            second = np.abs(rows[:, 2:] - 2 * rows[:, 1:-1] + rows[:, :-2])
            roughness.setdefault(name, []).append(np.nanmean(second[second < 0.01]))
            for class_id in frame.meta.class_ids.tolist():
                pixels = frame.color[frame.label == class_id].astype(float)
                if len(pixels) >= 200:
                    spread.setdefault(name, []).append(pixels.std(axis=0).mean())
                if class_id == 7:
                    means.setdefault(name, []).append(pixels.mean(axis=0))
    # The same layouts and cameras (same seed): only the appearance and the sensor differ.
    assert np.mean(roughness["real"]) < 0.7 * np.mean(roughness["default"])
    assert np.median(spread["real"]) > 1.5 * np.median(spread["default"])
    # Class 7's mean chromaticity (shading divided out) moves between scenes with random
    # colours; without them it is the class colour's.
    moved = {
        name: np.ptp(np.stack([v / v.sum() for v in values]), axis=0).max()
        for name, values in means.items()
    }
    assert len(means["real"]) == 3 and moved["real"] > 0.04
    assert moved["default"] < 0.01


def test_real_models_render_through_the_same_reader(tmp_path, ycb_root, synth_cfg):
    """YCB-Video's sparse model points (1 to 9 mm apart) rendered as surfels: read-back points
    lie on the surface (distance to the nearest model point's tangent plane) and near the
    points themselves."""
    out = tmp_path / "real"
    generate_dataset(
        out,
        2,
        1,
        seed=1,
        config=instantiate(synth_cfg.scene, noise=False),
        models_root=ycb_root / "models",
        symmetries=ycb_root / "symmetries.txt",
        progress=False,
    )
    assert (out / "classes.txt").read_text() == (ycb_root / "classes.txt").read_text()
    objects = ObjectLibrary(out / "classes.txt", out / "symmetries.txt", out / "models", 0.004)
    config = SampleConfig(
        1000,
        50,
        synth_cfg.reader.visibility_tolerance,
        synth_cfg.reader.depth_window,
        synth_cfg.reader.depth_window_scale,
    )
    checked = 0
    for frame_id in all_frames(out):
        frame = read_frame(out, frame_id, objects.num_classes)
        renderer_occlusion = scipy.io.loadmat(out / f"{frame_id}-meta.mat")["occlusion"]
        for instance, class_id in enumerate(frame.meta.class_ids.tolist()):
            model = objects[class_id]
            gt = annotate_instance(frame, instance, model, config.visibility_tolerance)
            assert abs(gt.occlusion - renderer_occlusion[instance, 0]) <= 0.05, model.name
            if gt.valid_pixels < 50:
                continue
            sample = build_sample(frame, instance, model, config, np.random.default_rng(0))
            pose = torch.as_tensor(frame.meta.poses[instance], dtype=torch.float32)
            posed = transform_points(model.points, pose[:, :3], pose[:, 3])
            distance, nearest = torch.cdist(sample["points"], posed).min(dim=1)
            assert float(distance.median()) < 0.005, model.name
            normals = (
                torch.from_numpy(
                    PointModel(model.name, model.points.double().numpy(), None, (0, 0, 0))
                    .sample()
                    .normals
                ).float()
                @ pose[:, :3].T
            )
            off_surface = ((sample["points"] - posed[nearest]) * normals[nearest]).sum(1).abs()
            assert float(off_surface.median()) < 0.001, model.name
            checked += 1
    assert checked >= 5


def test_synth_command_writes_a_readable_dataset(tmp_path, capsys):
    out = tmp_path / "cli"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "symlit.synth",
            f"out={out}",
            "scenes=3",
            "frames_per_scene=1",
            "seed=0",
            "workers=1",
        ],
        cwd=REPO_ROOT,
        check=True,
        capture_output=True,
        text=True,
    )
    frames = read_frame_list(out / "image_sets/train.txt")
    assert read_frame(out, frames[0]).meta.class_ids.size >= 1
    # Models without their symmetries: one line on stderr, exit status 1 (in this process).
    with pytest.raises(SystemExit) as exited:
        synth_main(composed("synth", f"out={out}", "scenes=1", f"models_root={out}/models"))
    assert exited.value.code == 1
    assert "symmetries" in capsys.readouterr().err


def test_synthetic_datamodule_renders_once_and_rerenders_on_change(tmp_path):
    def datamodule(*overrides):
        cfg = composed(
            "stats",
            f"data.cache_dir={tmp_path}",
            "data.scenes=3",
            "data.frames_per_scene=1",
            "data.num_workers=0",
            "data.render_workers=1",
            *overrides,
        )
        return instantiate(cfg.data)

    first = datamodule()
    assert not first.is_rendered
    first.prepare_data()
    first.setup("fit")
    assert len(first.datasets["fit"]) > 0
    batch = next(iter(first.train_dataloader()))
    assert batch["points"].shape[1:] == (1000, 3)
    stamp = (first.root / "synth.json").stat().st_mtime_ns
    again = datamodule()
    assert again.root == first.root and again.is_rendered
    again.prepare_data()
    assert (again.root / "synth.json").stat().st_mtime_ns == stamp
    changed = datamodule("data.scene.depth_noise=0.002")
    assert changed.root != first.root and not changed.is_rendered


def test_the_cache_key_follows_the_models_contents_not_their_place_or_times(tmp_path, ycb_root):
    """The same model files elsewhere, written anew, keep the rendered dataset; a changed
    model file renders a new one; a missing models folder is named before any work."""
    scene = instantiate(composed("stats").data.scene)

    def key(models: Path) -> str:
        return synth_cache_key(1, 1, 0, scene, models, ycb_root / "symmetries.txt", None, 0)

    copy = tmp_path / "models"
    shutil.copytree(ycb_root / "models", copy)
    assert key(copy) == key(ycb_root / "models")
    points = next(copy.rglob("points.xyz"))
    points.write_text(points.read_text() + "0 0 0\n")
    assert key(copy) != key(ycb_root / "models")
    cfg = composed("stats", f"data.cache_dir={tmp_path}", f"data.models_root={tmp_path}/none")
    missing = f"data.models_root={tmp_path}/none: no such file or folder"
    with pytest.raises(DatasetError) as failed:
        instantiate(cfg.data, symmetries=str(ycb_root / "symmetries.txt"))
    assert str(failed.value) == missing


def test_default_dataset_spreads_over_the_occlusion_bins(tmp_path, synth_cfg):
    """A smaller render with the default scene settings fills every bin (the full default
    dataset's counts come from `python -m symlit.data.stats`)."""
    out = tmp_path / "bins"
    stats = generate_dataset(
        out, 15, 2, seed=11, config=instantiate(synth_cfg.scene), workers=1, progress=False
    )
    occlusion = np.array([s["occlusion"] for s in stats])
    edges = composed("stats").bins.occlusion
    shares = np.bincount(np.digitize(occlusion, edges), minlength=3) / len(occlusion)
    assert np.all(shares >= 0.10), shares
