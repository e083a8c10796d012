"""`python -m symlit.evaluate` on the real sample and on a trained network."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from symlit.evaluate import evaluate as run_evaluate
from symlit.evaluate import main as evaluate_main
from symlit.paths import CONFIG_DIR

from .conftest import REPO_ROOT, TINY, train_here
from .test_metrics import PAPER_BIN_KEYS, flat
from .test_ycb_reader import inspect_here

#: The sections of a default evaluation's metrics.json.
WRITTEN_KEYS = {
    *PAPER_BIN_KEYS,
    "fscore",
    "errors",
    "symmetrynet",
    "shrec",
    "sde",
    "axis_planes",
    "skipped",
}
#: The keys of a method that detects axes too.
WRITTEN_WITH_AXES = WRITTEN_KEYS | {"axes"}


def assert_same_figures(rescored: dict, original: dict) -> None:
    """A predictions file scores to its run's figures: the counts exactly, the matched
    planes' errors and symmetry distances to the file's 6 digits."""
    measured = ("errors", "sde")  # distances: the rest are counts and their ratios
    counted = {k: v for k, v in rescored.items() if k not in measured}
    assert flat(counted) == pytest.approx(
        flat({k: v for k, v in original.items() if k not in measured}), nan_ok=True, abs=1e-6
    )
    for section in measured:
        values = flat(rescored[section])
        for key, value in flat(original[section]).items():
            # The file holds points to 6 decimals of a metre: distances agree to ~1e-3 mm.
            expected = value if value is None else pytest.approx(value, rel=1e-3, abs=2e-3)
            assert values[key] == expected, f"{section}/{key}"


def evaluate(*overrides: str, cwd: Path = REPO_ROOT) -> subprocess.CompletedProcess:
    """The command itself, in a process of its own (its exit status and messages)."""
    return subprocess.run(
        [sys.executable, "-m", "symlit.evaluate", *overrides],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )


def evaluate_here(*overrides: str) -> dict:
    """``symlit.evaluate`` with these overrides in this process; its metrics."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return run_evaluate(compose("evaluate", overrides=list(overrides)))


def evaluate_fails_here(capsys, *overrides: str) -> str:
    """The command ``symlit.evaluate`` (its bad-input handling) in this process: it must
    exit with status 1; its stderr."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=list(overrides))
    with pytest.raises(SystemExit) as exited:
        evaluate_main(cfg)
    assert exited.value.code == 1
    return capsys.readouterr().err


def sample_overrides(ycb_root: Path) -> list[str]:
    return [
        "data=ycb",
        f"data.root={ycb_root}",
        "data.test_list=image_sets/sample.txt",
        "data.cache_dir=null",
        "data.num_workers=0",
    ]


def test_scoring_a_predictions_file_of_the_gt_itself(ycb_root, tmp_path, capsys):
    entries = inspect_here(ycb_root)
    predictions = tmp_path / "predictions.jsonl"
    with predictions.open("w") as stream:
        for entry in entries[:-1]:  # the last instance (1 plane) is left out: a miss
            planes = [
                {"normal": [-v for v in p["normal"]], "point": p["point"], "confidence": 0.9}
                for p in entry["planes"]
            ]
            # The short frame-id form is accepted too.
            stream.write(
                json.dumps(
                    {
                        "frame": entry["frame"].removeprefix("data/"),
                        "class_id": entry["class_id"],
                        "planes": planes,
                        # The GT axes of the cans, the others none.
                        "axes": []
                        if entry["axis"] is None
                        else [{**entry["axis"], "confidence": 0.8}],
                    }
                )
                + "\n"
            )
    out = tmp_path / "out"
    evaluate_here(
        f"predictions={predictions}", f"out={out}", "per_class=true", *sample_overrides(ycb_root)
    )
    metrics = json.loads((out / "metrics.json").read_text())
    # Per class: the predicted classes are found exactly, the left-out one not at all.
    per_class = metrics.pop("per_class")
    assert list(per_class) == [str(c) for c in sorted(e["class_id"] for e in entries)]
    for entry in entries:
        row = per_class[str(entry["class_id"])]
        assert row["name"] == entry["class_name"] and row["num_gt"] == len(entry["planes"])
        found = entry is not entries[-1]
        assert row["recall"] == (1.0 if found else 0.0)
        assert row["median_angle_deg"] == (pytest.approx(0.0, abs=1e-3) if found else None)
        # Its planes (confidence 0.9) are all right; the left-out class has none.
        assert row["confident_precision"] == (1.0 if found else None)
        assert row["bins"]["all"]["recall"] == row["recall"]
        assert set(row["bins"]) == set(PAPER_BIN_KEYS)
        # The cans' GT axes, given back: found; the classes without one have no axis row.
        if entry["axis"] is None:
            assert "axes" not in row
        elif found:
            assert row["axes"]["recall"] == 1.0 and row["axes"]["num_gt"] == 1
    assert set(metrics) == WRITTEN_WITH_AXES
    assert metrics["skipped"] == []
    # Every given plane (confidence 0.9) is right, overall and in each bin that has one.
    assert metrics["all"]["0.01"]["confident_precision"] == 1.0
    assert all(metrics[key]["0.05"]["confident_precision"] in (1.0, None) for key in PAPER_BIN_KEYS)
    axes = metrics["axes"]["all"]["0.01"]
    assert axes["num_gt"] == sum(e["axis"] is not None for e in entries) > 0
    assert (axes["precision"], axes["recall"]) == (1.0, 1.0)
    total = sum(len(e["planes"]) for e in entries)
    # SymmetryNet's protocol: the GT's own planes mirror the points exactly like the GT.
    symmetrynet = metrics["symmetrynet"]["all"]
    assert symmetrynet["num_gt"] == total and symmetrynet["precision"] == 1.0
    assert symmetrynet["recall"] == pytest.approx((total - 1) / total)
    # SHREC: every instance but the left-out one has its planes first: AP 1, top hit.
    shrec = metrics["shrec"]["all"]
    count = len(entries)
    assert shrec["instances"] == count
    assert shrec["map"] == pytest.approx((count - 1) / count) and shrec["phc"] == shrec["map"]
    # The axis variant: the GT's own planes are no false positives either way.
    assert metrics["axis_planes"]["all"]["0.01"] == metrics["all"]["0.01"]
    # SDE: the matched predictions are the GT planes (up to the file's 6 decimals).
    sde = metrics["sde"]["all"]
    assert sde["predicted"]["count"] == total - 1 and sde["gt"]["count"] == total
    assert sde["predicted"]["median_mm"] == pytest.approx(sde["gt"]["median_mm"], abs=0.05)
    for d_th in ("0.01", "0.02", "0.03", "0.04", "0.05"):
        row = metrics["all"][d_th]
        assert set(row) >= {"precision", "recall", "pxr", "ap", "num_gt"}
        assert row["num_gt"] == total
        assert row["precision"] == 1.0
        assert row["recall"] == pytest.approx((total - 1) / total)
    occlusion_total = sum(metrics[k]["0.01"]["num_gt"] for k in PAPER_BIN_KEYS[1:4])
    assert occlusion_total == total
    assert sorted(p.name for p in out.glob("pr_*.png")) == sorted(
        f"pr_{k}.png" for k in PAPER_BIN_KEYS
    )
    printed = capsys.readouterr().out
    assert "Table 1" in printed and "0.346" in printed
    assert "SymmetryNet's dense reflective error" in printed


def test_bad_predictions_files_are_reported(ycb_root, tmp_path, capsys):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"frame": "sample/000002", "class_id": 1, "planes": []}\nnot json\n')
    stderr = evaluate_fails_here(
        capsys, f"predictions={bad}", f"out={tmp_path}", *sample_overrides(ycb_root)
    )
    assert "error:" in stderr and "bad.jsonl:2" in stderr
    missing = tmp_path / "none.jsonl"
    stderr = evaluate_fails_here(
        capsys, f"predictions={missing}", f"out={tmp_path}", *sample_overrides(ycb_root)
    )
    assert "none.jsonl" in stderr


def test_geometric_baseline_evaluation_of_the_real_sample(ycb_root, tmp_path):
    out = tmp_path / "geometric"
    evaluate_here("method=geometric", f"out={out}", *sample_overrides(ycb_root))
    rows = [json.loads(line) for line in (out / "predictions.jsonl").read_text().splitlines()]
    entries = inspect_here(ycb_root)
    assert [(r["frame"], r["class_id"]) for r in rows] == [
        (e["frame"], e["class_id"]) for e in entries
    ]
    for row in rows:
        confidences = [plane["confidence"] for plane in row["planes"]]
        assert confidences == sorted(confidences, reverse=True)
        assert all(0 < c <= 1 for c in confidences)
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == WRITTEN_WITH_AXES
    assert metrics["skipped"] == []
    # The sample frame's cans have axes: the axis table counts them.
    assert metrics["axes"]["all"]["0.05"]["num_gt"] == sum(e["axis"] is not None for e in entries)
    assert all(len(row["axes"]) <= 1 for row in rows)
    total = sum(len(e["planes"]) for e in entries)
    assert metrics["all"]["0.05"]["num_gt"] == total
    # Real planes are found on the real frame (seeded, so this is stable).
    assert metrics["all"]["0.05"]["recall"] > 0
    assert sorted(p.name for p in out.glob("pr_*.png")) == sorted(
        f"pr_{k}.png" for k in PAPER_BIN_KEYS
    )
    # Drawings of the planes: one per instance here (the default asks for up to 6).
    assert len(list(out.glob("planes_*.png"))) == min(6, len(entries))
    # Its predictions file scores to the same figures.
    again = tmp_path / "again"
    evaluate_here(
        f"predictions={out / 'predictions.jsonl'}", f"out={again}", *sample_overrides(ycb_root)
    )
    rescored = json.loads((again / "metrics.json").read_text())
    assert_same_figures(rescored, metrics)


def test_an_unknown_method_is_reported(ycb_root, tmp_path, capsys):
    stderr = evaluate_fails_here(
        capsys, "method=magic", f"out={tmp_path}", *sample_overrides(ycb_root)
    )
    assert "method='magic'" in stderr and "geometric" in stderr


def test_network_evaluation_end_to_end(tiny_cache, tmp_path):
    """A network with the axis head trains, detects planes and axes, and its predictions
    file scores to the same figures."""
    cache = tiny_cache
    metrics = train_here(
        tmp_path / "run",
        f"data.cache_dir={cache}",
        "trainer.max_epochs=1",
        "+trainer.limit_train_batches=1",
        "+trainer.limit_val_batches=1",
        "model.axes=true",
    )
    checkpoint = tmp_path / "run" / metrics["best_ckpt"]
    # TensorBoard holds the axes' validation figures and drawings beside the planes'.
    logged: dict[str, set[str]] = {"scalars": set(), "images": set(), "tensors": set()}
    for events in (tmp_path / "run").rglob("events.out.tfevents.*"):
        tags = EventAccumulator(str(events)).Reload().Tags()
        for kind, names in logged.items():
            names.update(tags[kind])
    assert {"val/loss_ax", "val_axes/all/pxr@0.01", "val_axes/all/ap@0.01"} <= logged["scalars"]
    assert {"val_planes/pr_curves", "val_axes/pr_curves"} <= logged["images"]
    assert {"val/onplane_confidence_VERTEX", "val/axis_probability_VERTEX"} <= logged["tensors"]
    out = tmp_path / "eval"
    result = evaluate(f"ckpt_path={checkpoint}", f"out={out}", *TINY, f"data.cache_dir={cache}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Rotation axes" in result.stdout  # the axis table is printed
    assert "Predicting: " in result.stderr  # progress lines in a log, without a terminal
    rows = [json.loads(line) for line in (out / "predictions.jsonl").read_text().splitlines()]
    assert rows and all(set(r) >= {"frame", "class_id", "planes"} for r in rows)
    assert all(r["frame"].startswith("data/") for r in rows)
    written = json.loads((out / "metrics.json").read_text())
    assert written["all"]["0.01"]["num_gt"] > 0
    assert set(written) == WRITTEN_WITH_AXES and written["axes"]["all"]["0.01"]["num_gt"] > 0
    assert all(len(row["axes"]) <= 1 for row in rows)
    # Scoring the written predictions again gives the same figures.
    again = tmp_path / "again"
    evaluate_here(
        f"predictions={out / 'predictions.jsonl'}", f"out={again}", *TINY, f"data.cache_dir={cache}"
    )
    rescored = json.loads((again / "metrics.json").read_text())
    assert_same_figures(rescored, written)


def test_the_validation_split_and_an_unknown_device_in_process(ycb_root, tmp_path):
    def config(*overrides: str):
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            return compose(
                "evaluate",
                overrides=[
                    *sample_overrides(ycb_root),
                    "data.val_list=image_sets/sample.txt",
                    "data.test_list=image_sets/missing.txt",  # split=validate never reads it
                    "figures=0",
                    *overrides,
                ],
            )

    metrics = run_evaluate(config("method=geometric", "split=validate", f"out={tmp_path / 'v'}"))
    assert metrics["all"]["0.01"]["num_gt"] == 8  # the sample frame's GT planes
    with pytest.raises(ValueError, match=r"device='tpu' is not available"):
        run_evaluate(config(f"ckpt_path={tmp_path / 'x.ckpt'}", "split=validate", "device=tpu"))


def test_registration_alone_writes_the_predictions_format_and_scores_as_its_file(
    ycb_root, tmp_path
):
    """method=registration (the class models, no network) on the sample frame: its
    predictions file holds planes and axes like every method's, and scoring that file
    gives the same Table 1."""
    common = [
        "data=ycb",
        f"data.root={ycb_root}",
        "data.test_list=image_sets/sample.txt",
        "data.num_workers=0",
        "metrics=[]",
    ]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        direct = compose(
            "evaluate", overrides=[*common, "method=registration", f"out={tmp_path / 'a'}"]
        )
    run_evaluate(direct)
    rows = [
        json.loads(line) for line in (tmp_path / "a" / "predictions.jsonl").read_text().splitlines()
    ]
    assert len(rows) == 4 and all(row["planes"] for row in rows)
    assert all(
        set(entry) == {"normal", "point", "confidence"} for r in rows for entry in r["planes"]
    )
    assert any(row["axes"] for row in rows)  # the can's annotated axis, posed
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        scored = compose(
            "evaluate",
            overrides=[
                *common,
                f"predictions={tmp_path / 'a' / 'predictions.jsonl'}",
                f"out={tmp_path / 'b'}",
            ],
        )
    run_evaluate(scored)
    first, second = (json.loads((tmp_path / n / "metrics.json").read_text()) for n in "ab")
    assert first["all"]["0.01"]["pxr"] > 0.5
    for key in ("occ_lt60", "occ_60_80", "occ_ge80", "all"):
        for threshold, row in first[key].items():
            assert row == pytest.approx(second[key][threshold], abs=1e-6, nan_ok=True)
