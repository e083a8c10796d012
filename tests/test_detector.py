"""The Python API (`symlit.Detector`) and the shipped model: the same planes as the
command, the model's file safe to open, and every bad argument named."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from symlit import Detector
from symlit.checkpoints import EXPORTED_KEYS, export_checkpoint, load_module, shipped_checkpoint
from symlit.data.ycb import DatasetError, read_camera
from symlit.export import main as export_main
from symlit.paths import CONFIG_DIR

from .conftest import REPO_ROOT

SAMPLE = "data/sample/000002"


@pytest.fixture(scope="module")
def detector() -> Detector:
    return Detector.from_checkpoint(device="cpu", overrides=["data.num_workers=0"])


@pytest.fixture(scope="module")
def sample(ycb_root: Path) -> dict:
    """The shared sample frame as arrays, its label image as the instance mask (value k is
    class k, so ``class_ids`` is 1..21)."""
    intrinsics, depth_factor = read_camera(ycb_root / f"{SAMPLE}-meta.mat")
    return {
        "color": cv2.imread(str(ycb_root / f"{SAMPLE}-color.png"))[..., ::-1].copy(),
        "depth": cv2.imread(str(ycb_root / f"{SAMPLE}-depth.png"), cv2.IMREAD_UNCHANGED),
        "mask": cv2.imread(str(ycb_root / f"{SAMPLE}-label.png"), cv2.IMREAD_UNCHANGED),
        "intrinsics": intrinsics,
        "depth_scale": float(depth_factor),
        "class_ids": list(range(1, 22)),
    }


def test_the_shipped_model_opens_with_weights_only_and_knows_the_ycb_classes():
    path = shipped_checkpoint()
    checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    assert set(checkpoint) <= {*EXPORTED_KEYS, "symlit_format", "provenance"}
    assert "optimizer_states" not in checkpoint and checkpoint["provenance"]["command"]
    module, settings = load_module("default")
    assert module.net.num_classes == 21 and len(module.class_names) == 21
    assert module.class_names[0] == "002_master_chef_can" and module.class_templates is not None
    assert settings == {"num_points": 1000, "crop_size": 64, "depth_gap": 0.01}  # experiment=ycb


def test_the_api_and_the_command_give_the_same_planes_on_the_sample_frame(
    detector, sample, ycb_root, tmp_path
):
    result = detector.detect(**sample, frame_id="000002")
    fx, fy, cx, cy = (sample["intrinsics"][i, j] for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
    command = [
        sys.executable,
        "-m",
        "symlit.predict",
        f"color={ycb_root / f'{SAMPLE}-color.png'}",
        f"depth={ycb_root / f'{SAMPLE}-depth.png'}",
        f"mask={ycb_root / f'{SAMPLE}-label.png'}",
        f"intrinsics=[{fx},{fy},{cx},{cy}]",
        f"depth_scale={sample['depth_scale']}",
        f"class_ids=[{','.join(map(str, sample['class_ids']))}]",
        "device=cpu",
        "views=[]",
        f"out={tmp_path}",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    done = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "ckpt_path=default: the shipped model" in done.stdout
    rows = [
        json.loads(line)
        for line in (tmp_path / "predictions.jsonl").read_text().split("\n")
        if line
    ]
    values = sorted(result.planes)
    assert values == [1, 3, 9, 11] and [row["class_id"] for row in rows] == values
    assert sum(len(planes) for planes in result.planes.values()) >= 4
    for row in rows:
        planes = result.planes[row["class_id"]]
        assert len(planes) == len(row["planes"])
        for plane, entry in zip(planes, row["planes"], strict=True):
            # The file rounds to 6 decimals.
            np.testing.assert_allclose(plane.normal, entry["normal"], atol=1e-6)
            np.testing.assert_allclose(plane.point, entry["point"], atol=1e-6)
            assert abs(plane.confidence - entry["confidence"]) <= 1e-6
        assert len(result.axes[row["class_id"]]) == len(row["axes"])
    assert all(
        abs(np.linalg.norm(p.normal) - 1) < 1e-5 for ps in result.planes.values() for p in ps
    )


def test_torch_tensors_and_a_camera_matrix_give_the_same_planes(detector, sample):
    numpy_result = detector.detect(**sample)
    as_tensors = {
        **sample,
        **{key: torch.from_numpy(np.ascontiguousarray(sample[key])) for key in ("color", "depth")},
        "mask": torch.from_numpy(sample["mask"].astype(np.int64)),
    }
    tensor_result = detector.detect(**as_tensors)
    for value, planes in numpy_result.planes.items():
        for a, b in zip(planes, tensor_result.planes[value], strict=True):
            np.testing.assert_array_equal(a.normal, b.normal)
            assert a.confidence == b.confidence


@pytest.mark.parametrize(
    ("change", "argument"),
    [
        ({"mask": lambda s: s["mask"][:240]}, "mask"),
        ({"mask": lambda s: np.zeros_like(s["mask"])}, "mask"),
        ({"mask": lambda s: s["mask"].astype(np.float32)}, "mask"),
        ({"color": lambda s: s["color"][:, :320]}, "color"),
        ({"color": lambda s: s["color"].astype(np.float32)}, "color"),
        ({"depth": lambda s: s["depth"][..., None].repeat(3, 2)}, "depth"),
        ({"depth_scale": lambda s: None}, "depth"),
        ({"intrinsics": lambda s: [np.nan, 1066.0, 320.0, 240.0]}, "intrinsics"),
        ({"intrinsics": lambda s: [1066.0, 320.0, 240.0]}, "intrinsics"),
        ({"class_ids": lambda s: [1, 2, 3]}, "class_ids"),
        ({"class_ids": lambda s: [40] * 21}, "class_ids"),
        ({"class_ids": lambda s: None}, "class_ids"),
    ],
)
def test_each_bad_argument_is_one_value_error_naming_it(detector, sample, change, argument):
    ((key, make),) = change.items()
    with pytest.raises(ValueError) as caught:
        detector.detect(**{**sample, key: make(sample)})
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"{argument}:"), message


def test_a_newer_or_foreign_checkpoint_is_one_clear_line(tmp_path):
    newer = tmp_path / "newer.ckpt"
    checkpoint = torch.load(shipped_checkpoint(), map_location="cpu", weights_only=True)
    torch.save({**checkpoint, "symlit_format": 99}, newer)
    with pytest.raises(DatasetError, match=r"newer.ckpt: checkpoint format 99, written by a newer"):
        Detector.from_checkpoint(newer)
    foreign = tmp_path / "foreign.ckpt"
    weights = dict(checkpoint["state_dict"])
    weights.pop(next(iter(weights)))
    torch.save({**checkpoint, "state_dict": weights}, foreign)
    with pytest.raises(DatasetError, match=r"foreign.ckpt: its weights do not fit the network"):
        load_module(foreign)


def test_an_exported_checkpoint_keeps_the_weights_and_priors_only(tmp_path):
    out = tmp_path / "exported.ckpt"
    exported = export_checkpoint(shipped_checkpoint(), out, command="test")
    assert out.is_file() and not list(tmp_path.glob(".*partial*"))
    assert (
        exported["provenance"]["command"] == "test"
        and len(exported["provenance"]["source_sha256"]) == 64
    )
    module, _ = load_module(out)
    shipped, settings = load_module("default")
    for name, value in shipped.state_dict().items():
        assert torch.equal(module.state_dict()[name], value)
    # A sample setting the source was trained with but did not store, given at export.
    gap = tmp_path / "gap.ckpt"
    export_main([str(out), str(gap), "--depth-gap", "0.02"])
    assert load_module(gap)[1] == {**settings, "depth_gap": 0.02}
    with pytest.raises(SystemExit):
        export_main([str(out), str(gap), "--depth-gap", "0"])


def test_the_shipped_templates_have_the_configured_model_points_and_export_redraws_them(
    ycb_root, tmp_path
):
    """The shipped model's class templates are those that ``--templates`` draws from the
    class library with ``conf/verification``'s count, with the meshes' grey levels:
    plain-frame detection, which has no library to adopt, registers the same templates as
    ``symlit.evaluate``."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        configured = compose("predict").inference.verification.templates.points
    shipped, _ = load_module("default")
    assert shipped.class_templates.points.shape[1] == configured
    out = tmp_path / "redrawn.ckpt"
    export_main([str(shipped_checkpoint()), str(out), "--templates", str(ycb_root)])
    redrawn = torch.load(out, map_location="cpu", weights_only=True)
    assert redrawn["provenance"]["class_templates"] == (
        f"{configured} model points per class, with the meshes' grey levels"
    )
    for name in ("points", "colours"):
        torch.testing.assert_close(
            redrawn["class_templates"][name], getattr(shipped.class_templates, name)
        )
    with pytest.raises(SystemExit):
        export_main([str(shipped_checkpoint()), str(out), "--templates", str(tmp_path)])


def test_a_detector_built_inside_a_hydra_application_leaves_its_state(sample):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3", job_name="app"):
        held = GlobalHydra.instance().hydra
        detector = Detector.geometric(["data.num_workers=0", "baseline.num_points=800"])
        assert GlobalHydra.instance().hydra is held
    small = {**sample, "mask": np.where(sample["mask"] == 1, 1, 0).astype(np.uint8)}
    result = detector.detect(**{**small, "class_ids": None})
    assert list(result.planes) == [1] and result.class_ids == {1: 0}
