"""The BOP format: the shared real frames exported, checked against the published format
field by field with plain `json`, and read back to the same ground truth and Table 1."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import hydra
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from scipy.spatial import cKDTree

from symlit.data.bop import convert_bop, export_bop, model_offset, read_ply_vertices
from symlit.data.bop_planes import model_planes
from symlit.data.inspect import inspect_frames
from symlit.data.ycb import DatasetError, read_frame_list, read_model_points, read_symmetries
from symlit.evaluate import evaluate
from symlit.paths import CONFIG_DIR
from symlit.synth import generate_dataset

from .conftest import train_config_here

FRAMES = "image_sets/real_val.txt"


@pytest.fixture(scope="module")
def exported(ycb_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bop") / "ycbv"
    export_bop(ycb_root, out, read_frame_list(ycb_root / FRAMES))
    return out


@pytest.fixture(scope="module")
def read_back(ycb_root, exported, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("back") / "ycb"
    convert_bop(
        exported,
        "test",
        out,
        "test_targets_bop19.json",
        ycb_root / "classes.txt",
        ycb_root / "symmetries.txt",
        ycb_root / "models",
    )
    return out


def floats(value, count: int) -> bool:
    return (
        isinstance(value, list)
        and len(value) == count
        and all(isinstance(v, int | float) for v in value)
    )


def test_the_exported_files_follow_the_bop_format(exported, ycb_root):
    targets = json.loads((exported / "test_targets_bop19.json").read_text())
    assert targets and all(set(t) == {"im_id", "inst_count", "obj_id", "scene_id"} for t in targets)
    assert sum(t["inst_count"] for t in targets) == 50
    info = json.loads((exported / "models" / "models_info.json").read_text())
    assert sorted(int(k) for k in info) == list(range(1, 22))
    for obj_id, entry in info.items():
        keys = {"diameter", *(f"{k}_{a}" for k in ("min", "size") for a in "xyz")}
        assert keys <= set(entry) <= keys | {"symmetries_continuous", "symmetries_discrete"}
        vertices = read_ply_vertices(exported / "models" / f"obj_{int(obj_id):06d}.ply")
        # Millimetres, centred on the bounding box, the box as models_info says.
        low, high = vertices.min(0), vertices.max(0)
        assert np.abs((low + high) / 2).max() < 1e-3
        assert np.allclose(low, [entry["min_x"], entry["min_y"], entry["min_z"]], atol=1e-3)
        assert 20 < entry["diameter"] < 500
        for turn in entry.get("symmetries_discrete", []):
            matrix = np.array(turn).reshape(4, 4)
            assert np.allclose(matrix[:3, :3] @ matrix[:3, :3].T, np.eye(3), atol=1e-6)
            assert np.allclose(matrix[3], [0, 0, 0, 1])
        for axis in entry.get("symmetries_continuous", []):
            assert set(axis) == {"axis", "offset"} and floats(axis["axis"], 3)
    assert "symmetries_continuous" in info["1"]  # the master chef can
    scenes = sorted((exported / "test").iterdir())
    assert [s.name for s in scenes] == ["000001", "000002"]
    for scene in scenes:
        camera = json.loads((scene / "scene_camera.json").read_text())
        gt = json.loads((scene / "scene_gt.json").read_text())
        gt_info = json.loads((scene / "scene_gt_info.json").read_text())
        assert set(camera) == set(gt) == set(gt_info)
        for image, entry in camera.items():
            assert set(entry) == {"cam_K", "depth_scale"} and floats(entry["cam_K"], 9)
            assert entry["depth_scale"] == pytest.approx(0.1)  # YCB-Video's 1/10 mm
            assert (scene / "rgb" / f"{int(image):06d}.png").is_file()
            depth = cv2.imread(str(scene / "depth" / f"{int(image):06d}.png"), -1)
            assert depth.dtype == np.uint16
            for number, (pose, meta) in enumerate(zip(gt[image], gt_info[image], strict=True)):
                assert set(pose) == {"obj_id", "cam_R_m2c", "cam_t_m2c"}
                rotation = np.array(pose["cam_R_m2c"]).reshape(3, 3)
                assert np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-5)
                assert 300 < np.linalg.norm(pose["cam_t_m2c"]) < 2000  # mm
                assert set(meta) == {
                    "bbox_obj", "bbox_visib", "px_count_all", "px_count_valid",
                    "px_count_visib", "visib_fract",
                }  # fmt: skip
                assert 0 <= meta["visib_fract"] <= 1
                assert meta["px_count_visib"] <= meta["px_count_all"]
                mask = cv2.imread(
                    str(scene / "mask_visib" / f"{int(image):06d}_{number:06d}.png"), 0
                )
                assert set(np.unique(mask)) <= {0, 255}
                assert int((mask > 0).sum()) == meta["px_count_visib"]


def inspected(root: Path, frames: str) -> dict[tuple, dict]:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("inspect", overrides=[f"root={root}", f"frames={frames}"])
    entries = inspect_frames(cfg)[0]
    return {(e["frame"].split("/", 1)[1], e["class_id"]): e for e in entries}


def test_read_back_the_instances_have_the_same_ground_truth(ycb_root, read_back):
    original = inspected(ycb_root, FRAMES)
    back = inspected(read_back, "image_sets/test.txt")
    assert sorted(original) == sorted(back) and len(back) == 50
    for key, entry in original.items():
        other = back[key]
        assert other["valid_points"] == entry["valid_points"]
        assert abs(other["occlusion"] - entry["occlusion"]) <= 1.5 / 2620  # a point at most
        for plane, moved in zip(entry["planes"], other["planes"], strict=True):
            normal = np.array(plane["normal"])
            np.testing.assert_allclose(moved["normal"], normal, atol=2e-6)
            assert abs((np.array(moved["point"]) - plane["point"]) @ normal) < 2e-6
        assert (entry["axis"] is None) == (other["axis"] is None)
        # BOP's visible fraction beside ours (its silhouette is the hull of the model).
        assert 0 <= other["bop_visib_fract"] <= 1 and "bop_visib_fract" not in entry


def test_one_predictions_file_scores_the_same_table_on_both(ycb_root, read_back, tmp_path):
    """Predictions made from the ground truth (each plane tilted a little) for the original
    frames, scored on them and, with the frame ids of the BOP split, on the frames read
    back from BOP: the same Table 1."""
    rng = np.random.default_rng(0)
    rows = []
    for (frame, class_id), entry in inspected(ycb_root, FRAMES).items():
        planes = []
        for plane in entry["planes"]:
            normal = np.array(plane["normal"]) + rng.normal(0, 0.15, 3)
            planes.append({
                "normal": (normal / np.linalg.norm(normal)).tolist(),
                "point": (np.array(plane["point"]) + rng.normal(0, 0.01, 3)).tolist(),
                "confidence": float(rng.uniform()),
            })  # fmt: skip
        rows.append({"frame": f"data/{frame}", "class_id": class_id, "planes": planes})
    for name, root, listing, prefix in (
        ("ycb", ycb_root, FRAMES, "data/"),
        ("bop", read_back, "image_sets/test.txt", "data_test/"),
    ):
        path = tmp_path / f"{name}.jsonl"
        lines = [json.dumps({**row, "frame": prefix + row["frame"][5:]}) for row in rows]
        path.write_text("\n".join(lines) + "\n")
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose(
                "evaluate",
                overrides=[
                    f"predictions={path}",
                    "data=ycb",
                    f"data.root={root}",
                    f"data.classes={root / 'classes.txt'}",
                    f"data.symmetries={root / 'symmetries.txt'}",
                    f"data.test_list={listing}",
                    "data.num_workers=0",
                    "metrics=[]",
                    f"out={tmp_path / name}",
                ],
            )
        evaluate(cfg)
    first = json.loads((tmp_path / "ycb" / "metrics.json").read_text())
    second = json.loads((tmp_path / "bop" / "metrics.json").read_text())
    assert 0.2 < first["all"]["0.01"]["pxr"] < 0.9  # neither all right nor all wrong
    for occlusion in ("occ_lt60", "occ_60_80", "occ_ge80", "all"):
        assert first[occlusion].keys() == second[occlusion].keys()
        for threshold, row in first[occlusion].items():
            assert row == pytest.approx(second[occlusion][threshold], abs=1e-6), occlusion


def test_the_offset_moves_the_planes_onto_the_recentred_models(ycb_root, exported):
    """Each class: the annotation moved by the derived offset reflects the BOP model onto
    itself as well as the original annotation reflects the original model (median
    nearest-neighbour error within 0.1 mm of each other)."""
    names = (ycb_root / "classes.txt").read_text().split()
    annotation = read_symmetries(ycb_root / "symmetries.txt", len(names))

    def reflection_error(points: np.ndarray, normals: np.ndarray, centre: np.ndarray) -> float:
        tree = cKDTree(points)
        errors = []
        for normal in normals:
            mirrored = points - 2 * ((points - centre) @ normal)[:, None] * normal
            errors.append(np.median(tree.query(mirrored)[0]))
        return float(np.max(errors)) if errors else 0.0

    for obj_id, name in enumerate(names, start=1):
        original = read_model_points(ycb_root / "models" / name / "points.xyz").astype(np.float64)
        bop = read_ply_vertices(exported / "models" / f"obj_{obj_id:06d}.ply") / 1000
        offset = model_offset(bop, original)
        symmetry = annotation[obj_id - 1]
        normals = np.asarray(symmetry.normals).reshape(-1, 3)
        before = reflection_error(original, normals, np.asarray(symmetry.center))
        after = reflection_error(bop, normals, np.asarray(symmetry.center) - offset)
        assert abs(after - before) < 1e-4, (name, before, after)


def test_bad_bop_files_are_named_before_the_frames_are_written(exported, tmp_path):
    root = tmp_path / "broken"
    root.mkdir()
    for item in ("models", "test"):
        (root / item).symlink_to(exported / item)
    (root / "test_targets_bop19.json").write_text(
        json.dumps([{"scene_id": 1, "im_id": 999, "obj_id": 1, "inst_count": 1}])
    )
    with pytest.raises(DatasetError, match=r"scene_camera\.json: no entry for image 999"):
        convert_bop(root, "test", tmp_path / "out", "test_targets_bop19.json")
    assert not (tmp_path / "out" / "test").exists()


def test_data_bop_reads_a_bop_dataset_through_the_configs(ycb_root, exported, tmp_path):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "evaluate",
            overrides=[
                "data=bop",
                f"data.root={exported.parent}",
                f"data.dataset={exported.name}",
                "data.train_split=null",
                f"data.classes={ycb_root / 'classes.txt'}",
                f"data.symmetries={ycb_root / 'symmetries.txt'}",
                f"data.ycb_models={ycb_root / 'models'}",
                f"data.cache_dir={tmp_path}",
                "data.num_workers=0",
            ],
        )
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("test")
    dataset = datamodule.datasets["test"]
    assert len(dataset) == 50 and dataset.frames[0].startswith("data_test/0001/")
    sample = dataset[0]
    assert sample["points"].shape == (1000, 3) and bool(sample["plane_mask"].any())


def test_planes_found_on_a_complete_box_are_its_three_mid_planes():
    """A 12 x 8 x 5 cm box, its surface sampled: three planes, normal to its edges, through
    its centre; the box with a quarter cut away (an L in plan): only the plane across its
    height."""
    rng = np.random.default_rng(0)
    size = np.array([0.12, 0.08, 0.05])
    face = rng.integers(0, 6, 6000)
    points = (rng.uniform(size=(6000, 3)) - 0.5) * size
    axis = face // 2
    points[np.arange(6000), axis] = np.where(face % 2, 0.5, -0.5) * size[axis]
    points += [0.3, -0.1, 0.05]
    found = model_planes(points)
    assert len(found.normals) == 3
    assert np.allclose(np.sort(np.abs(found.normals).max(1)), 1.0, atol=1e-3)
    assert np.allclose(found.center, [0.3, -0.1, 0.05], atol=1e-3)
    cut = points[~((points[:, 0] > 0.3) & (points[:, 1] > -0.1))]
    (normal,) = model_planes(cut).normals
    assert abs(normal[2]) > 0.999


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        ("obj_id", r"scene_gt\.json: image 1: obj_id \[99\] has no model"),
        ("mask", r"000001_000000\.png: expected a mask of the depth's size"),
    ],
)
def test_a_pose_of_an_unknown_object_or_a_mask_of_another_size_is_named(
    exported, tmp_path, damage, expected
):
    root = tmp_path / "broken"
    (root / "test").mkdir(parents=True)
    (root / "models").symlink_to(exported / "models")
    scene = root / "test" / "000001"
    scene.symlink_to(exported / "test" / "000001", target_is_directory=True)
    if damage == "obj_id":
        scene.unlink()
        shutil.copytree(exported / "test" / "000001", scene, symlinks=True)
        gt = json.loads((scene / "scene_gt.json").read_text())
        gt["1"][0]["obj_id"] = 99
        (scene / "scene_gt.json").write_text(json.dumps(gt))
    else:
        scene.unlink()
        shutil.copytree(exported / "test" / "000001", scene)
        cv2.imwrite(str(scene / "mask_visib" / "000001_000000.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(DatasetError, match=expected):
        convert_bop(root, "test", tmp_path / "out")


def test_training_and_validation_run_on_a_bop_root(tmp_path):
    """Procedural renders exported as a BOP dataset (train_pbr and val splits, their own
    annotation): symlit.train with data=bop trains and validates on it."""
    renders = tmp_path / "renders"
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        scene = hydra.utils.instantiate(compose("synth", overrides=["out=unused"]).scene)
    generate_dataset(renders, scenes=4, frames_per_scene=2, seed=1, config=scene, progress=False)
    bop = tmp_path / "bop"
    for listing, split in (("train", "train_pbr"), ("val", "val")):
        frames = read_frame_list(renders / "image_sets" / f"{listing}.txt")
        export_bop(renders, bop / "renders", frames, split)
    overrides = [
        "data=bop",
        f"data.root={bop}",
        "data.dataset=renders",
        "data.train_split=train_pbr",
        "data.val_split=val",
        "data.test_split=null",
        "data.targets=null",
        f"data.classes={renders / 'classes.txt'}",
        f"data.symmetries={renders / 'symmetries.txt'}",
        f"data.ycb_models={renders / 'models'}",
        f"data.cache_dir={tmp_path / 'cache'}",
        "data.num_workers=0",
        "data.crop_size=32",
        "data.num_points=256",
        "trainer.max_epochs=1",
        "+trainer.limit_train_batches=2",
        "+trainer.num_sanity_val_steps=0",
    ]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
    metrics = train_config_here(cfg, tmp_path / "run")
    assert metrics["val_planes/all/pxr@0.01"] >= 0 and metrics["global_step"] >= 1
    converted = next((tmp_path / "cache" / "bop").glob("*/image_sets/train_pbr.txt"))
    assert read_frame_list(converted)[0].startswith("data_train_pbr/")
