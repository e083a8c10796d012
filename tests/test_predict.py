"""`symlit.predict` on the real sample frame, in both entry forms, and its bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import hydra
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from symlit.data.objects import ObjectLibrary
from symlit.data.rgbd import read_rgbd_frame
from symlit.data.ycb import DatasetError, read_camera
from symlit.evaluate import evaluate
from symlit.geometry import normal_angle_deg
from symlit.paths import CONFIG_DIR
from symlit.predict import predict

from .conftest import REPO_ROOT

SAMPLE = "data/sample/000002"


def compose_predict(*overrides: str, name: str = "predict") -> DictConfig:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(name, overrides=["data.num_workers=0", *overrides])


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """An untrained default network (21 classes) saved as ``symlit.train`` saves it."""
    torch.manual_seed(0)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config")
    module = hydra.utils.instantiate(cfg.model)
    module.model_config = OmegaConf.to_container(cfg.model, resolve=True)
    module.input_config = {"num_points": 256, "crop_size": 32}
    module.planes_per_class = [1] * 21
    state = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(state)
    path = tmp_path_factory.mktemp("ckpt") / "untrained.ckpt"
    torch.save(state, path)
    return path


def plain_frame_overrides(ycb_root: Path, mask: Path | None = None) -> list[str]:
    """The sample frame as a plain RGB-D frame: its label image as the instance mask."""
    intrinsics, depth_factor = read_camera(ycb_root / f"{SAMPLE}-meta.mat")
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    return [
        f"color={ycb_root / f'{SAMPLE}-color.png'}",
        f"depth={ycb_root / f'{SAMPLE}-depth.png'}",
        f"mask={mask or ycb_root / f'{SAMPLE}-label.png'}",
        f"intrinsics=[{fx},{fy},{cx},{cy}]",
        f"depth_scale={depth_factor}",
        f"class_ids=[{','.join(str(c) for c in range(1, 22))}]",
    ]


def instances_with_pixels(ycb_root: Path, least: int = 50) -> list[int]:
    label = cv2.imread(str(ycb_root / f"{SAMPLE}-label.png"), cv2.IMREAD_UNCHANGED)
    depth = cv2.imread(str(ycb_root / f"{SAMPLE}-depth.png"), cv2.IMREAD_UNCHANGED)
    values = [int(v) for v in np.unique(label) if v > 0]
    return [v for v in values if ((label == v) & (depth > 0)).sum() >= least]


def test_both_entry_forms_give_the_same_planes_with_an_overlay_per_frame(
    ycb_root, checkpoint, tmp_path
):
    layout = predict(
        compose_predict(
            f"ckpt_path={checkpoint}",
            "frames=image_sets/sample.txt",
            f"data.root={ycb_root}",
            f"out={tmp_path / 'layout'}",
        )
    )
    plain = predict(
        compose_predict(
            f"ckpt_path={checkpoint}",
            *plain_frame_overrides(ycb_root),
            f"data.root={ycb_root}",  # the class library of the layout form's run
            f"out={tmp_path / 'plain'}",
        )
    )
    classes = instances_with_pixels(ycb_root)
    assert [row["class_id"] for row in layout] == classes
    assert [row["class_id"] for row in plain] == classes
    assert {row["frame"] for row in layout} == {SAMPLE}
    assert any(row["planes"] for row in layout)
    for ours, theirs in zip(layout, plain, strict=True):
        assert ours["instance"] == theirs["instance"]
        assert ours["planes"] == theirs["planes"]
    written = (tmp_path / "layout" / "predictions.jsonl").read_text().splitlines()
    assert [json.loads(line) for line in written] == layout
    for overlay in (
        tmp_path / "layout" / "overlay_sample_000002.png",
        tmp_path / "plain" / "overlay_000002.png",
    ):
        image = cv2.imread(str(overlay))
        assert image is not None and image.shape == (480, 640, 3)


def test_geometric_prediction_is_what_evaluate_scores(ycb_root, tmp_path):
    rows = predict(
        compose_predict(
            "method=geometric",
            "frames=[sample/000002]",
            f"data.root={ycb_root}",
            f"out={tmp_path / 'predict'}",
            "views=[3d]",
        )
    )
    assert len(rows) == len(instances_with_pixels(ycb_root))
    assert all(0.0 <= plane["confidence"] <= 1.0 for row in rows for plane in row["planes"])
    assert len(list((tmp_path / "predict").glob("planes_sample_000002_*.png"))) == len(rows)
    assert not list((tmp_path / "predict").glob("overlay_*.png"))
    cfg = compose_predict(
        "method=geometric",
        "data=ycb",
        f"data.root={ycb_root}",
        "data.test_list=image_sets/sample.txt",
        "data.cache_dir=null",
        f"out={tmp_path / 'evaluate'}",
        "figures=0",
        name="evaluate",
    )
    evaluate(cfg)
    scored = (tmp_path / "evaluate" / "predictions.jsonl").read_text().splitlines()
    assert [json.loads(line) for line in scored] == rows


def test_float_depth_in_metres_reads_non_finite_values_as_no_reading(ycb_root, tmp_path):
    raw = cv2.imread(str(ycb_root / f"{SAMPLE}-depth.png"), cv2.IMREAD_UNCHANGED)
    metres = raw.astype(np.float32) / 10000.0
    metres[:10] = np.nan
    np.save(tmp_path / "depth.npy", metres)
    as_png = read_rgbd_frame(
        *(ycb_root / f"{SAMPLE}-{kind}.png" for kind in ("color", "depth", "label")),
        [1066.778, 1067.487, 312.9869, 241.3109],
        10000.0,
    )
    as_floats = read_rgbd_frame(
        ycb_root / f"{SAMPLE}-color.png",
        tmp_path / "depth.npy",
        ycb_root / f"{SAMPLE}-label.png",
        [1066.778, 1067.487, 312.9869, 241.3109],
        None,
    )
    assert (as_floats.depth[:10] == 0).all()
    np.testing.assert_allclose(as_floats.depth[10:], as_png.depth[10:], rtol=1e-6)
    assert as_floats.meta.label_values.tolist() == as_png.meta.label_values.tolist()


def write_image(path: Path, image: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), image)
    return path


def bad_input(ycb_root: Path, tmp_path: Path, checkpoint: Path, case: str) -> list[str]:
    """Overrides of one bad plain frame (the sample frame with one thing broken)."""
    overrides = plain_frame_overrides(ycb_root)
    label = cv2.imread(str(ycb_root / f"{SAMPLE}-label.png"), cv2.IMREAD_UNCHANGED)
    replace = {}
    if case == "mask size":
        replace["mask"] = write_image(tmp_path / "mask.png", label[:240])
    elif case == "empty mask":
        replace["mask"] = write_image(tmp_path / "mask.png", np.zeros_like(label))
    elif case == "8-bit depth":
        replace["depth"] = write_image(tmp_path / "depth.png", (label > 0).astype(np.uint8))
    elif case == "depth in mm as floats":
        np.save(tmp_path / "depth.npy", np.full(label.shape, 800.0, np.float32))
        replace["depth"] = tmp_path / "depth.npy"
    elif case == "no intrinsics":
        overrides = [o for o in overrides if not o.startswith("intrinsics=")]
    elif case == "no class ids":
        overrides = [o for o in overrides if not o.startswith("class_ids=")]
    overrides = [
        f"{o.split('=')[0]}={replace[o.split('=')[0]]}" if o.split("=")[0] in replace else o
        for o in overrides
    ]
    return [f"ckpt_path={checkpoint}", *overrides, f"out={tmp_path / 'out'}"]


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("mask size", ["mask.png", "(240, 640)", "(480, 640)"]),
        ("empty mask", ["mask.png", "no instance"]),
        ("8-bit depth", ["depth.png", "16-bit", "uint8"]),
        ("depth in mm as floats", ["depth.npy", "metres"]),
        ("no intrinsics", ["intrinsics", "[fx, fy, cx, cy]"]),
        ("no class ids", ["takes each instance's class", "class_ids="]),
    ],
)
def test_bad_input_is_named_before_any_work(ycb_root, tmp_path, checkpoint, case, expected):
    with pytest.raises((DatasetError, ValueError)) as caught:
        predict(compose_predict(*bad_input(ycb_root, tmp_path, checkpoint, case)))
    assert all(part in str(caught.value) for part in expected), str(caught.value)
    assert not (tmp_path / "out").exists()


def test_the_command_reports_bad_input_in_one_line(ycb_root, tmp_path, checkpoint):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "symlit.predict",
            *bad_input(ycb_root, tmp_path, checkpoint, "empty mask"),
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 1
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "mask.png" in errors[0] and "Traceback" not in result.stderr


def test_the_class_library_of_data_root_gives_an_older_checkpoint_its_templates(
    ycb_root, checkpoint, tmp_path
):
    """A checkpoint without class templates (as written before they held axes) predicts
    with those of ``data.root``'s class library, as evaluate scores it: each class with
    an annotated axis gets the posed axis; without the library, the network (no axis
    head) gives the axes searched in the frame: the can's within 5 degrees of its posed
    one."""
    layout = ["frames=image_sets/sample.txt", "views=[]"]
    rows = predict(
        compose_predict(
            f"ckpt_path={checkpoint}", *layout, f"data.root={ycb_root}", f"out={tmp_path / 'a'}"
        )
    )
    library = ObjectLibrary(
        ycb_root / "classes.txt", ycb_root / "symmetries.txt", ycb_root / "models", 0.004
    )
    has_axis = [library.axis_per_class()[row["class_id"] - 1] for row in rows]
    assert any(has_axis) and not all(has_axis)
    assert [len(row["axes"]) for row in rows] == [int(known) for known in has_axis]
    plain = predict(
        compose_predict(
            f"ckpt_path={checkpoint}", *plain_frame_overrides(ycb_root), f"out={tmp_path / 'b'}"
        )
    )
    assert [row["class_id"] for row in plain] == [row["class_id"] for row in rows]
    for posed, searched, known in zip(rows, plain, has_axis, strict=True):
        if known:
            first, second = (torch.tensor(row["axes"][0]["direction"]) for row in (posed, searched))
            assert float(normal_angle_deg(first, second)) < 5.0
