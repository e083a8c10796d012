"""Bad input stops with one message naming the file or key, before any output is written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import torch
from hydra import compose, initialize_config_dir

from symlit.data.dataset import SymmetryDataset
from symlit.data.objects import ObjectLibrary
from symlit.data.samples import SampleConfig
from symlit.data.ycb import DatasetError, read_frame
from symlit.errors import ConfigError
from symlit.evaluate import evaluate
from symlit.paths import CONFIG_DIR
from symlit.train import check_finite, train

from .conftest import TINY
from .test_metrics import PAPER_BIN_KEYS

SAMPLE = "data/sample/000002"


def sample_meta(root: Path) -> tuple[Path, dict]:
    path = root / f"{SAMPLE}-meta.mat"
    return path, {k: v for k, v in scipy.io.loadmat(path).items() if not k.startswith("__")}


@pytest.mark.parametrize(
    ("field", "change", "expected"),
    [
        (
            "poses",
            lambda m: m["poses"][0, 3].__setitem__(2, np.nan),
            r"'poses'.*instance\(s\) \[2\]",
        ),
        (
            "intrinsic_matrix",
            lambda m: m["intrinsic_matrix"].__setitem__((0, 2), np.nan),
            "'intrinsic_matrix'",
        ),
        (
            "factor_depth",
            lambda m: m["factor_depth"].__setitem__((0, 0), np.nan),
            "'factor_depth' is nan",
        ),
    ],
)
def test_a_non_finite_meta_field_is_named(ycb_copy, field, change, expected):
    path, meta = sample_meta(ycb_copy)
    meta[field] = meta[field].astype(np.float64)
    change(meta)
    scipy.io.savemat(path, meta)
    with pytest.raises(DatasetError, match=rf"000002-meta\.mat.*{expected}"):
        read_frame(ycb_copy, SAMPLE)


def test_a_non_finite_symmetry_row_or_model_point_is_named(ycb_copy, ycb_root, tmp_path):
    lines = (ycb_copy / "symmetries.txt").read_text().splitlines()
    lines[1] = "nan nan nan"
    (ycb_copy / "symmetries.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=r"symmetries\.txt:2: expected 3 finite numbers"):
        ObjectLibrary(
            ycb_copy / "classes.txt", ycb_copy / "symmetries.txt", ycb_copy / "models", 0.004
        )
    models = tmp_path / "models" / "002_master_chef_can"
    models.mkdir(parents=True)
    (models / "points.xyz").write_text("0 0 0\n0.1 nan 0\n")
    objects = ObjectLibrary(
        ycb_root / "classes.txt", ycb_root / "symmetries.txt", tmp_path / "models", 0.004
    )
    with pytest.raises(DatasetError, match=r"points\.xyz:2: 1 model point\(s\) are not finite"):
        objects[1]


def compose_evaluate(root: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(
            "evaluate",
            overrides=[
                "data=ycb",
                f"data.root={root}",
                "data.test_list=image_sets/sample.txt",
                "data.cache_dir=null",
                "data.num_workers=0",
                "figures=0",
                *overrides,
            ],
        )


GOOD_PLANE = {"normal": [1.0, 0.0, 0.0], "point": [0.0, 0.0, 0.8], "confidence": 0.5}


@pytest.mark.parametrize(
    ("rows", "expected"),
    [
        (
            [
                {
                    "frame": "sample/000002",
                    "class_id": 1,
                    "planes": [{**GOOD_PLANE, "confidence": float("nan")}],
                }
            ],
            r":1: 'confidence' must be a number in \[0, 1\], got nan",
        ),
        (
            [
                {
                    "frame": "sample/000002",
                    "class_id": 1,
                    "planes": [{**GOOD_PLANE, "confidence": 5.0}],
                }
            ],
            r":1: 'confidence'.*got 5\.0",
        ),
        (
            [
                {
                    "frame": "sample/000002",
                    "class_id": 1,
                    "planes": [{**GOOD_PLANE, "confidence": -1.0}],
                }
            ],
            r":1: 'confidence'.*got -1\.0",
        ),
        (
            [
                {
                    "frame": "sample/000002",
                    "class_id": 1,
                    "planes": [{**GOOD_PLANE, "normal": [0, 0, 0]}],
                }
            ],
            r":1: 'normal' has length 0",
        ),
        (
            [
                {
                    "frame": "sample/000002",
                    "class_id": 1,
                    "planes": [{**GOOD_PLANE, "point": [0, "x", 0]}],
                }
            ],
            r":1: 'point' must be finite",
        ),
        ([{"frame": "sample/000002", "class_id": 1}], r":1: expected a JSON object.*'planes'"),
        (
            [{"frame": "sample/000002", "class_id": 1, "instance": 0, "planes": []}] * 2,
            r":2: a second row for frame data/sample/000002, class 1, instance 0 "
            r"\(the first is line 1\)",
        ),
        (
            [{"frame": "sample/000099", "class_id": 1, "planes": []}],
            r"1 row\(s\) name no instance of the split, e\.g\. frame data/sample/000099",
        ),
        (
            [{"frame": "sample/000002", "class_id": 1, "instance": 3, "planes": []}],
            r"name no instance of the split.*instance 3",
        ),
    ],
)
def test_a_bad_predictions_file_is_named_with_its_line(ycb_root, tmp_path, rows, expected):
    source = tmp_path / "predictions.jsonl"
    source.write_text("".join(json.dumps(row) + "\n" for row in rows))
    out = tmp_path / "out"
    with pytest.raises(DatasetError, match=rf"predictions\.jsonl.*{expected}"):
        evaluate(compose_evaluate(ycb_root, f"predictions={source}", f"out={out}"))
    assert not out.exists()


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"", "the checkpoint file is empty"),
        (b"PK\x03\x04 truncated", "cannot be read as a checkpoint"),
        (None, "no 'state_dict'"),
    ],
)
def test_a_damaged_checkpoint_is_named_before_any_data_is_read(
    ycb_root, tmp_path, content, expected
):
    checkpoint = tmp_path / "model.ckpt"
    if content is None:
        torch.save([1, 2, 3], checkpoint)
    else:
        checkpoint.write_bytes(content)
    out = tmp_path / "out"
    with pytest.raises(DatasetError, match=rf"model\.ckpt: {expected}"):
        evaluate(compose_evaluate(ycb_root, f"ckpt_path={checkpoint}", f"out={out}"))
    assert not out.exists()
    cache = tmp_path / "cache"
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "config", overrides=[*TINY, f"data.cache_dir={cache}", f"init_from={checkpoint}"]
        )
    with pytest.raises(DatasetError, match=rf"model\.ckpt: {expected}"):
        train(cfg)
    assert not cache.exists()  # nothing rendered or prepared


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("trainer.max_epochs=0", r"trainer\.max_epochs: expected an integer >= 1 .*got 0"),
        ("data.num_points=abc", r"data\.num_points: expected an integer >= 1, got 'abc'"),
        ("data.batch_size=0", r"data\.batch_size: expected an integer >= 1, got 0"),
        ("model.eps1=-1", r"model\.eps1: expected metres > 0, got -1"),
        ("model.confidence_threshold=1.5", r"model\.confidence_threshold: expected a probability"),
    ],
)
def test_a_config_value_out_of_range_is_named_before_any_work(tmp_path, override, expected):
    cache = tmp_path / "cache"
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*TINY, f"data.cache_dir={cache}", override])
    with pytest.raises(ConfigError, match=expected):
        train(cfg)
    assert not cache.exists()


def test_an_empty_frame_list_is_an_error_not_a_table_of_zeros(ycb_root, tmp_path):
    (tmp_path / "empty.txt").write_text("# no frames\n")
    out = tmp_path / "out"
    with pytest.raises(
        DatasetError, match=r"empty\.txt \(under .*\): lists no frames; nothing to evaluate"
    ):
        evaluate(
            compose_evaluate(
                ycb_root,
                "method=geometric",
                f"data.test_list={tmp_path / 'empty.txt'}",
                f"out={out}",
            )
        )
    assert not out.exists()


def test_a_skipped_frame_is_reported_on_stderr_and_in_metrics_json(ycb_copy, tmp_path, capsys):
    listing = ycb_copy / "image_sets" / "with_missing.txt"
    listing.write_text("sample/000002\nsample/000099\n")
    out = tmp_path / "out"
    metrics = evaluate(
        compose_evaluate(ycb_copy, "method=geometric", f"data.test_list={listing}", f"out={out}")
    )
    written = json.loads((out / "metrics.json").read_text())
    assert written["skipped"] == metrics["skipped"]
    assert [entry["frame"] for entry in written["skipped"]] == ["data/sample/000099"]
    assert "000099-meta.mat: file not found" in written["skipped"][0]["reason"]
    assert written["all"]["0.01"]["num_gt"] > 0  # the readable frame is still scored
    errors = capsys.readouterr().err
    assert "skipped 1 frame(s) or instance(s):" in errors and "data/sample/000099" in errors


def test_an_unreadable_index_cache_is_rebuilt_with_a_warning(ycb_root, tmp_path, caplog):
    objects = ObjectLibrary(
        ycb_root / "classes.txt", ycb_root / "symmetries.txt", ycb_root / "models", 0.004
    )
    config = SampleConfig(256, 50, 0.01, 64, 2.5, 32)
    first = SymmetryDataset(ycb_root, [SAMPLE], objects, config, cache_dir=tmp_path)
    (cache_file,) = tmp_path.glob("index-*.json")
    cache_file.write_text('[{"frame": "data/sam')  # a truncated write
    again = SymmetryDataset(ycb_root, [SAMPLE], objects, config, cache_dir=tmp_path)
    assert again.instances == first.instances
    assert any(cache_file.name in record.getMessage() for record in caplog.records)
    assert json.loads(cache_file.read_text())  # rewritten whole


def test_non_finite_validation_figures_are_an_error_not_a_metrics_file():
    check_finite({"val/loss_op": 0.5, "val/quality": 0.7}, "best.ckpt")
    with pytest.raises(ConfigError, match=r"best\.ckpt: val/loss_pl = nan .* not written"):
        check_finite({"val/loss_op": 0.5, "val/loss_pl": float("nan")}, "best.ckpt")


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        (
            "metrics=[shrec,magic]",
            r"metrics: expected names among \[.*'axes'\], got \['magic'\]",
        ),
        ("split=unseen", r"split: expected test, validate, seen or holdout, got 'unseen'"),
        ("symmetrynet.error_angle=90", r"symmetrynet\.error_angle: expected degrees in \(0, 90\)"),
        ("shrec.theta=0", r"shrec\.theta: expected a number in \(0, 1\), got 0"),
        ("sde.model_points=0", r"sde\.model_points: expected an integer >= 1, got 0"),
        (
            "bins.occlusion=[0.8,0.6]",
            r"bins\.occlusion: expected one or more increasing bin edges, got \[0\.8, 0\.6\]",
        ),
        # Raised by a config class inside Hydra's instantiate: named by its node.
        ("+baseline.magic=1", r"^baseline: .*unexpected keyword argument 'magic'$"),
    ],
)
def test_an_evaluation_setting_out_of_range_is_named_before_any_work(
    ycb_root, tmp_path, override, expected
):
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=expected):
        evaluate(compose_evaluate(ycb_root, "method=geometric", f"out={out}", override))
    assert not out.exists()


def test_the_chosen_metrics_are_the_sections_written(ycb_root, tmp_path):
    rows = [{"frame": "sample/000002", "class_id": 1, "planes": [GOOD_PLANE]}]
    source = tmp_path / "predictions.jsonl"
    source.write_text("".join(json.dumps(row) + "\n" for row in rows))
    out = tmp_path / "out"
    metrics = evaluate(
        compose_evaluate(ycb_root, f"predictions={source}", f"out={out}", "metrics=[shrec]")
    )
    assert set(metrics) == {*PAPER_BIN_KEYS, "shrec", "skipped"}
    assert set(json.loads((out / "metrics.json").read_text())) == set(metrics)
