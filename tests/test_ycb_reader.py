"""The YCB-Video reader on the real sample frame, and its errors on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import torch
from hydra import compose, initialize_config_dir

from symlit.data import DatasetError, MissingFileError, ObjectLibrary, read_frame
from symlit.data.inspect import inspect_frames
from symlit.data.inspect import main as inspect_main
from symlit.data.samples import SampleConfig, annotate_instance, build_sample, densefusion_bbox
from symlit.data.ycb import (
    read_classes,
    read_frame_list,
    read_meta,
    read_model_points,
    read_symmetries,
)
from symlit.frame_ids import normalise_frame_id
from symlit.geometry import plane_from_normal_point, reflect_points, transform_points
from symlit.paths import CONFIG_DIR

from .conftest import REPO_ROOT, compose_data_config

SAMPLE = "data/sample/000002"


@pytest.fixture(scope="module")
def data_cfg(ycb_root: Path):
    return compose_data_config(ycb_root)


@pytest.fixture(scope="module")
def objects(data_cfg) -> ObjectLibrary:
    return ObjectLibrary(
        data_cfg.classes, data_cfg.symmetries, data_cfg.models_root, data_cfg.circumference_band
    )


@pytest.fixture(scope="module")
def sample_frame(ycb_root: Path, objects: ObjectLibrary):
    return read_frame(ycb_root, SAMPLE, objects.num_classes)


def posed_model(frame, instance: int, objects: ObjectLibrary) -> torch.Tensor:
    pose = torch.as_tensor(frame.meta.poses[instance], dtype=torch.float32)
    model = objects[int(frame.meta.class_ids[instance])]
    return transform_points(model.points, pose[:, :3], pose[:, 3])


def nearest_distance(source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return torch.cdist(source, target).min(dim=1).values


def test_sample_frame_is_read_with_its_own_meta(sample_frame):
    assert sample_frame.meta.class_ids.tolist() == [1, 3, 9, 11]
    assert sample_frame.meta.poses.shape == (4, 3, 4)
    assert sample_frame.meta.depth_factor == 10000
    assert sample_frame.meta.intrinsics[0, 0] == pytest.approx(1066.778)
    assert sample_frame.color.shape == (480, 640, 3)
    assert sample_frame.depth.dtype == np.float32
    assert 0.5 < float(np.median(sample_frame.depth[sample_frame.depth > 0])) < 2.0


def test_backprojected_points_lie_on_the_posed_models(sample_frame, objects, data_cfg):
    config = SampleConfig(
        data_cfg.num_points,
        data_cfg.min_valid_pixels,
        data_cfg.visibility_tolerance,
        data_cfg.depth_window,
        data_cfg.depth_window_scale,
    )
    for instance, class_id in enumerate(sample_frame.meta.class_ids.tolist()):
        sample = build_sample(
            sample_frame, instance, objects[class_id], config, np.random.default_rng(0)
        )
        assert sample["points"].shape == (data_cfg.num_points, 3)
        error = nearest_distance(sample["points"], posed_model(sample_frame, instance, objects))
        assert float(error.median()) < 0.01, objects[class_id].name


def test_posed_planes_reflect_the_posed_models_onto_themselves(sample_frame, objects, data_cfg):
    for instance, class_id in enumerate(sample_frame.meta.class_ids.tolist()):
        gt = annotate_instance(
            sample_frame, instance, objects[class_id], data_cfg.visibility_tolerance
        )
        model = posed_model(sample_frame, instance, objects)
        assert gt.plane_normals.shape[0] >= 1
        for normal, point in zip(gt.plane_normals, gt.plane_points, strict=True):
            mirrored = reflect_points(model, plane_from_normal_point(normal, point))
            error = nearest_distance(mirrored, model)
            assert float(error.median()) < 0.01, objects[class_id].name


def test_gt_plane_point_is_rotated_centre_plus_translation(sample_frame, objects, data_cfg):
    # The authors' code placed it at c + t; DESIGN.md asks for R c + t.
    gt = annotate_instance(sample_frame, 3, objects[11], data_cfg.visibility_tolerance)
    pose = sample_frame.meta.poses[3]
    center = objects[11].plane_points[0].double().numpy()
    np.testing.assert_allclose(gt.plane_points[0], pose[:, :3] @ center + pose[:, 3], atol=1e-6)


def test_occlusion_degrees_of_the_sample_frame(sample_frame, objects, data_cfg):
    for instance, class_id in enumerate(sample_frame.meta.class_ids.tolist()):
        gt = annotate_instance(
            sample_frame, instance, objects[class_id], data_cfg.visibility_tolerance
        )
        assert 0.3 <= gt.occlusion <= 1.0, objects[class_id].name
        # The seen part of every cut is a part of it.
        assert torch.all(gt.visible_circumference <= gt.circumference + 1e-6)
        assert torch.all(gt.circumference > 0.1)


def test_circumference_of_the_can_is_its_rim(objects):
    # 002_master_chef_can's plane is perpendicular to its axis: its cut is the can's
    # circular cross-section, 2 pi r with the radius measured from the model itself.
    model = objects[1]
    radial = model.points - model.plane_points[0]
    radial = radial - (radial @ model.plane_normals[0])[:, None] * model.plane_normals[0]
    near = model.near_plane[0]
    radius = float(radial[near].norm(dim=1).median())
    assert float(model.circumference[0]) == pytest.approx(2 * np.pi * radius, rel=0.02)


def test_densefusion_crop_grows_to_the_ladder_and_stays_inside():
    mask = np.zeros((480, 640), dtype=bool)
    mask[10:60, 600:630] = True  # 50 x 30 near the right edge
    row_min, row_max, col_min, col_max = densefusion_bbox(mask)
    assert (row_max - row_min, col_max - col_min) == (80, 40)
    assert row_min >= 0 and col_max <= 640
    assert mask[row_min:row_max, col_min:col_max].sum() == mask.sum()


def test_frame_lists_accept_both_conventions(tmp_path):
    listing = tmp_path / "list.txt"
    listing.write_text("0048/000001\ndata/0048/000002\ndata_syn/000123\n\n# comment\n")
    assert read_frame_list(listing) == ["data/0048/000001", "data/0048/000002", "data_syn/000123"]
    assert normalise_frame_id("sample/000002") == SAMPLE


def test_single_instance_meta_with_dropped_singleton_dimension(tmp_path, ycb_root):
    meta = scipy.io.loadmat(ycb_root / "data/sample/000002-meta.mat")
    path = tmp_path / "one-meta.mat"
    scipy.io.savemat(
        path,
        {
            "cls_indexes": meta["cls_indexes"][:1],
            "poses": meta["poses"][:, :, 0],  # 3 x 4, as MATLAB stores a 3 x 4 x 1 array
            "intrinsic_matrix": meta["intrinsic_matrix"],
            "factor_depth": meta["factor_depth"],
        },
    )
    parsed = read_meta(path, num_classes=21)
    assert parsed.poses.shape == (1, 3, 4)
    np.testing.assert_allclose(parsed.poses[0], meta["poses"][:, :, 0])


# --- bad input: every error names the file (and the field or value) -------------------


def load_sample_meta(root: Path) -> tuple[Path, dict]:
    """The sample frame's meta file and its fields, to be changed and saved back."""
    path = root / "data/sample/000002-meta.mat"
    return path, {k: v for k, v in scipy.io.loadmat(path).items() if not k.startswith("__")}


def test_missing_frame_file_names_it(ycb_copy):
    (ycb_copy / "data/sample/000002-depth.png").unlink()
    with pytest.raises(MissingFileError, match=r"000002-depth\.png.*not found"):
        read_frame(ycb_copy, SAMPLE)


def test_unreadable_image_names_it(ycb_copy):
    (ycb_copy / "data/sample/000002-color.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"000002-color\.png.*cannot be decoded"):
        read_frame(ycb_copy, SAMPLE)


def test_depth_of_the_wrong_type_names_it(ycb_copy):
    import cv2

    path = ycb_copy / "data/sample/000002-depth.png"
    cv2.imwrite(str(path), np.zeros((480, 640), dtype=np.uint8))
    with pytest.raises(DatasetError, match=r"000002-depth\.png.*16-bit"):
        read_frame(ycb_copy, SAMPLE)


def test_unreadable_meta_names_it(ycb_copy):
    (ycb_copy / "data/sample/000002-meta.mat").write_bytes(b"\x00garbage")
    with pytest.raises(DatasetError, match=r"000002-meta\.mat.*MATLAB"):
        read_frame(ycb_copy, SAMPLE)


@pytest.mark.parametrize("field", ["cls_indexes", "poses", "intrinsic_matrix", "factor_depth"])
def test_meta_without_a_field_names_file_and_field(ycb_copy, field):
    path, meta = load_sample_meta(ycb_copy)
    del meta[field]
    scipy.io.savemat(path, meta)
    with pytest.raises(DatasetError, match=rf"000002-meta\.mat.*missing field\(s\) {field}"):
        read_frame(ycb_copy, SAMPLE)


def test_meta_with_mismatched_poses_names_the_field(ycb_copy):
    path, meta = load_sample_meta(ycb_copy)
    meta["poses"] = meta["poses"][:, :, :2]
    scipy.io.savemat(path, meta)
    with pytest.raises(DatasetError, match=r"000002-meta\.mat.*'poses'.*\(3, 4, 4\)"):
        read_frame(ycb_copy, SAMPLE)


def test_class_id_absent_from_classes_file_names_both(ycb_copy):
    path, meta = load_sample_meta(ycb_copy)
    meta["cls_indexes"] = np.array([[1], [3], [9], [30]], dtype=np.uint8)
    scipy.io.savemat(path, meta)
    with pytest.raises(DatasetError, match=r"000002-meta\.mat.*\[30\].*classes file"):
        read_frame(ycb_copy, SAMPLE, num_classes=21)
    objects = ObjectLibrary(
        ycb_copy / "classes.txt", ycb_copy / "symmetries.txt", ycb_copy / "models", 0.004
    )
    with pytest.raises(DatasetError, match=r"classes\.txt"):
        objects[30]


def test_malformed_annotation_files_name_the_file_and_line(tmp_path, ycb_root):
    with pytest.raises(MissingFileError, match=r"classes\.txt.*not found"):
        read_classes(tmp_path / "classes.txt")
    bad = tmp_path / "symmetries.txt"
    bad.write_text("0 0 0\n1 0 0\n0 0\n0 0 0\n0 0 0\n")
    with pytest.raises(DatasetError, match=r"symmetries\.txt:3: expected 3 numbers"):
        read_symmetries(bad)
    with pytest.raises(DatasetError, match=r"symmetries\.txt: expected 20 blocks"):
        read_symmetries(ycb_root / "symmetries.txt", num_classes=20)
    points = tmp_path / "points.xyz"
    points.write_text("0.1 0.2\n0.3 0.4\n")
    with pytest.raises(DatasetError, match=r"points\.xyz: expected M x 3"):
        read_model_points(points)


def run_inspect(root: Path, frames: str = "image_sets/sample.txt") -> subprocess.CompletedProcess:
    """`python -m symlit.data.inspect root=ROOT frames=FRAMES`, as a user runs it."""
    return subprocess.run(
        [sys.executable, "-m", "symlit.data.inspect", f"root={root}", f"frames={frames}"],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
    )


def test_inspect_command_prints_the_ground_truth(ycb_root):
    result = run_inspect(ycb_root)
    assert result.returncode == 0, result.stderr
    entries = json.loads(result.stdout)
    assert [e["class_id"] for e in entries] == [1, 3, 9, 11]
    for entry in entries:
        assert entry["frame"] == SAMPLE
        assert entry["valid_points"] >= 50
        assert 0.3 <= entry["occlusion"] <= 1.0
        for plane in entry["planes"]:
            assert set(plane) >= {"normal", "point", "circumference", "visible_circumference"}
            assert np.linalg.norm(plane["normal"]) == pytest.approx(1.0, abs=1e-5)
            assert 0.5 < plane["point"][2] < 1.5  # metres in front of the camera
    assert [len(e["planes"]) for e in entries] == [1, 3, 3, 1]
    # The can's rotation axis: through the annotation's centre (its plane's point) and
    # along the normal of its one plane, the cross-section; the others have none.
    can = entries[0]
    assert [e["axis"] is None for e in entries] == [False, True, True, True]
    assert np.linalg.norm(can["axis"]["direction"]) == pytest.approx(1.0, abs=1e-5)
    assert can["axis"]["point"] == pytest.approx(can["planes"][0]["point"], abs=1e-5)
    assert abs(np.dot(can["axis"]["direction"], can["planes"][0]["normal"])) == pytest.approx(
        1.0, abs=1e-4
    )


def compose_inspect(root: Path, frames: str):
    """The config of `python -m symlit.data.inspect root=ROOT frames=FRAMES`."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("inspect", overrides=[f"root={root}", f"frames={frames}"])


def inspect_here(root: Path, frames: str = "image_sets/sample.txt") -> list[dict]:
    """The entries `symlit.data.inspect` prints, computed in this process."""
    return inspect_frames(compose_inspect(root, frames))[0]


def test_inspect_reports_a_missing_list_in_one_line(ycb_root, capsys):
    with pytest.raises(SystemExit) as exited:
        inspect_main(compose_inspect(ycb_root, "missing.txt"))
    assert exited.value.code == 1
    assert "missing.txt not found" in capsys.readouterr().err
