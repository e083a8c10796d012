"""Fault injection: symlit's own caches and checkpoints damaged as a full disk, an
interrupted copy or another tool would, each followed by the command a user runs next;
and the empty inputs named before any work. docs/protocol.md keeps the table."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from symlit import Detector
from symlit.checkpoints import SafeCheckpointIO, previous_checkpoint
from symlit.data.inspect import inspect_frames
from symlit.data.ycb import DatasetError
from symlit.errors import ConfigError
from symlit.evaluate import evaluate
from symlit.paths import CONFIG_DIR
from symlit.predict import predict
from symlit.testing import corrupt
from symlit.train import train

from .conftest import REPO_ROOT, TINY, train_config_here, train_here

#: A training run of a few steps on the TINY renders (4 steps, 2 validations).
QUICK = ["trainer.max_epochs=2", "+trainer.limit_train_batches=2", "+trainer.limit_val_batches=2"]
#: The shortest run that reads every cache file back: one step, one validation (the cache
#: cases run it 15 times).
ONE_STEP = [
    "trainer.max_epochs=1",
    "+trainer.limit_train_batches=1",
    "+trainer.limit_val_batches=1",
]


def figures(metrics: dict) -> dict:
    """What a run's metrics.json reports of the model (not where its files are)."""
    return {key: value for key, value in metrics.items() if key not in ("best_ckpt",)}


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> tuple[Path, dict]:
    """One cache, rendered and prepared by a clean run, and that run's figures. The cache
    cases below damage it one after another; each run heals it for the next."""
    cache = tmp_path_factory.mktemp("faults") / "cache"
    metrics = train_here(tmp_path_factory.mktemp("clean"), f"data.cache_dir={cache}", *ONE_STEP)
    return cache, figures(metrics)


def cache_file(cache: Path, kind: str, name: str) -> Path:
    """A file of the cache: ``render`` (of its one render), ``prepared`` (of the training
    split's store: the largest), ``index`` (one index file)."""
    if kind == "render":
        (root,) = (path for path in (cache / "synth").iterdir() if path.is_dir())
        matches = sorted(root.rglob(f"*{name}"))
        return matches[len(matches) // 2]
    if kind == "prepared":
        stores = [path for path in (cache / "instances").iterdir() if path.is_dir()]
        return max(stores, key=lambda path: (path / "depth.npy").stat().st_size) / name
    return sorted((cache / "index").glob("index-*.json"))[0]


CACHE_FAULTS = [
    ("render", "-color.png", "garbage"),
    ("render", "-depth.png", "truncate"),
    ("render", "-label.png", "zero-fill"),
    ("render", "-meta.mat", "delete"),
    ("render", "symmetries.txt", "truncate"),
    ("render", "manifest.json", "garbage"),
    ("prepared", "depth.npy", "truncate"),
    ("prepared", "crops.npy", "wrong-shape"),
    ("prepared", "plane_normals.npy", "wrong-dtype"),
    ("prepared", "rows.npy", "zero-fill"),
    ("prepared", "usable.npy", "delete"),
    ("prepared", "meta.json", "garbage"),
    ("index", "index", "truncate"),
    ("index", "index", "garbage"),
    ("index", "index", "delete"),
]


@pytest.mark.xdist_group("faults")
@pytest.mark.parametrize(("kind", "name", "how"), CACHE_FAULTS)
def test_after_a_cache_fault_the_next_run_gives_the_clean_run_figures(
    clean, tmp_path, caplog, kind, name, how
):
    cache, expected = clean
    path = cache_file(cache, kind, name)
    corrupt(path, how)
    metrics = train_here(tmp_path / "run", f"data.cache_dir={cache}", *ONE_STEP)
    assert figures(metrics) == expected
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    if kind != "index" or how != "delete":  # a deleted index is simply built again
        assert any(path.name in line for line in warned), warned


def test_a_save_cut_short_leaves_the_previous_checkpoint_whole(tmp_path):
    io = SafeCheckpointIO()
    path = tmp_path / "last.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.ones(3)}, "step": 1}, path)
    io.save_checkpoint({"state_dict": {"w": torch.ones(3)}, "step": 2}, path)
    assert torch.load(previous_checkpoint(path), weights_only=True)["step"] == 1

    class Unsaveable:
        def __reduce__(self):
            raise OSError("No space left on device")

    with pytest.raises(OSError, match="No space left"):
        io.save_checkpoint({"step": 3, "bad": Unsaveable()}, path)
    assert torch.load(path, weights_only=True)["step"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.ckpt", "last.prev.ckpt"]


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory, clean) -> Path:
    """A run of two epochs, trained once for the checkpoint cases below."""
    cache, _ = clean
    run = tmp_path_factory.mktemp("stopped")
    train_here(run, f"data.cache_dir={cache}", *QUICK)
    return run


@pytest.fixture
def stopped(tmp_path, stopped_run) -> Path:
    """A copy of the checkpoints of :func:`stopped_run`, for one case to damage: last.ckpt
    after the second epoch, last.prev.ckpt after the first."""
    return Path(shutil.copytree(stopped_run / "checkpoints", tmp_path / "checkpoints"))


@pytest.mark.xdist_group("faults")
@pytest.mark.parametrize("how", ["truncate", "zero-fill", "delete"])
def test_a_damaged_last_checkpoint_resumes_from_the_save_before_it(
    clean, stopped, tmp_path, caplog, how
):
    cache, _ = clean
    folder = stopped
    corrupt(folder / "last.ckpt", how)
    metrics = train_here(
        tmp_path / "resumed",
        f"data.cache_dir={cache}",
        *QUICK,
        "trainer.max_epochs=3",
        f"ckpt_path={folder / 'last.ckpt'}",
    )
    assert metrics["resumed_from"] == str((folder / "last.prev.ckpt").resolve())
    assert "resuming from" in caplog.text and "last.prev.ckpt" in caplog.text
    assert metrics["global_step"] == 6  # epochs 2 and 3 after the first


def test_with_both_checkpoints_damaged_the_resume_is_one_line_naming_the_file(
    clean, stopped, tmp_path
):
    cache, _ = clean
    for name in ("last.ckpt", "last.prev.ckpt"):
        corrupt(stopped / name, "truncate")
    with pytest.raises(DatasetError, match=r"last\.ckpt: cannot be read as a checkpoint"):
        train_here(
            tmp_path / "run",
            f"data.cache_dir={cache}",
            *QUICK,
            f"ckpt_path={stopped / 'last.ckpt'}",
        )


def run_command(module: str, *overrides: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", module, *overrides],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={"PYTHONPATH": str(REPO_ROOT), "PATH": "/usr/bin:/bin"},
    )


def test_an_empty_training_list_is_one_line_and_exit_1(ycb_root, tmp_path):
    (tmp_path / "empty.txt").write_text("")
    done = run_command(
        "symlit.train",
        "data=ycb",
        f"data.root={ycb_root}",
        f"data.symmetries={ycb_root / 'symmetries.txt'}",
        f"data.train_list={tmp_path / 'empty.txt'}",
        "data.val_list=image_sets/real_val.txt",
        f"data.cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={tmp_path / 'run'}",
        cwd=tmp_path,
    )
    assert done.returncode == 1, done.stderr[-2000:]
    (line,) = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert "data.train_list=" in line and "empty.txt" in line and "lists no frames" in line
    assert "Traceback" not in done.stderr and "total_steps" not in done.stderr


def compose_ycb(name: str, root: Path, *overrides: str, hydra: bool = False):
    """A config of ``name`` on the real frames under ``root`` (with ``hydra``, its Hydra
    part too, for :func:`train_config_here`)."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(
            name,
            overrides=[
                "data=ycb",
                f"data.root={root}",
                f"data.symmetries={root / 'symmetries.txt'}",
                "data.num_workers=0",
                *overrides,
            ],
            return_hydra_config=hydra,
        )


def test_a_list_whose_every_frame_is_missing_is_named_for_each_command(ycb_root, tmp_path):
    missing = tmp_path / "missing.txt"
    missing.write_text("0001/999991\n0001/999992\n")
    pattern = r"missing\.txt .*no instance .* 2 of its 2 frame\(s\) could not be read"
    cache = f"data.cache_dir={tmp_path / 'cache'}"
    cfg = compose_ycb("config", ycb_root, f"data.train_list={missing}", cache, *QUICK, hydra=True)
    with pytest.raises(DatasetError, match=pattern + ".*nothing to train on"):
        train_config_here(cfg, tmp_path / "run")
    with pytest.raises(DatasetError, match=pattern + ".*nothing to evaluate"):
        evaluate(compose_ycb("evaluate", ycb_root, f"data.test_list={missing}", cache))
    with pytest.raises(
        DatasetError, match=r"frames=.*missing\.txt: no instance .* could not be read"
    ):
        predict(compose_ycb("predict", ycb_root, f"frames={missing}", f"out={tmp_path}"))


def test_inspect_on_an_empty_list_is_one_line_and_exit_1(ycb_root, tmp_path):
    (tmp_path / "empty.txt").write_text("\n")
    done = run_command(
        "symlit.data.inspect", f"root={ycb_root}", f"frames={tmp_path / 'empty.txt'}", cwd=tmp_path
    )
    assert done.returncode == 1 and done.stdout.strip() == ""
    assert done.stderr.strip().startswith("error: frames=") and "lists no frames" in done.stderr


def test_labels_outside_the_class_list_are_named(ycb_root, tmp_path):
    """A class list of 5 classes for frames that show class 9 and 11: the frames that
    cannot be read say why."""
    names = (ycb_root / "classes.txt").read_text().split()[:5]
    (tmp_path / "classes.txt").write_text("".join(f"{name}\n" for name in names))
    blocks = (ycb_root / "symmetries.txt").read_text().strip().split("\n\n")[:5]
    (tmp_path / "symmetries.txt").write_text("\n\n".join(blocks) + "\n")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "inspect",
            overrides=[
                f"root={ycb_root}",
                "frames=image_sets/sample.txt",
                f"data.classes={tmp_path / 'classes.txt'}",
                f"data.symmetries={tmp_path / 'symmetries.txt'}",
            ],
        )
    with pytest.raises(
        DatasetError, match=r"sample\.txt .*1 of its 1 frame\(s\) could not be read"
    ):
        inspect_frames(cfg)


def test_no_epochs_is_named_before_any_work(tmp_path):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "config", overrides=[*TINY, f"data.cache_dir={tmp_path}", "trainer.max_epochs=0"]
        )
    with pytest.raises(ConfigError, match=r"trainer\.max_epochs: expected an integer >= 1"):
        train(cfg)
    assert not any(tmp_path.iterdir())


def test_the_fault_table_lists_every_case_tested():
    table = (REPO_ROOT / "docs" / "protocol.md").read_text()
    for kind, name, how in CACHE_FAULTS:
        assert f"| {kind} | `{name.lstrip('-')}` | {how} |" in table, (kind, name, how)


def test_a_model_trained_with_a_depth_gap_carries_it_to_evaluation(clean, tmp_path):
    """data.depth_gap is a setting of the samples: the checkpoint stores it beside
    num_points, and evaluate and predict cut their samples with it, except those of the
    classes whose model the verified default registers (whole labels register better);
    without the class models every class is cut."""
    cache, _ = clean
    train_here(tmp_path / "run", f"data.cache_dir={cache}", *QUICK, "data.depth_gap=0.02")
    path = tmp_path / "run" / "checkpoints" / "last.ckpt"
    checkpoint = torch.load(path, weights_only=True)
    assert checkpoint["input_config"]["depth_gap"] == 0.02
    detector = Detector.from_checkpoint(path)
    assert detector.sample_config.depth_gap == 0.02
    classes = len(checkpoint["class_names"])
    assert classes >= 2 and checkpoint["class_templates"] is not None
    assert detector.sample_config.whole_label_classes == frozenset(range(1, classes + 1))
    for overrides in (
        ["inference.verification.templates=null"],
        ["inference.verification.templates.whole_labels=false"],
        ["inference=paper"],
    ):
        alone = Detector.from_checkpoint(path, overrides=overrides)
        assert alone.sample_config.depth_gap == 0.02
        assert alone.sample_config.whole_label_classes == frozenset(), overrides


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda t: t.update(colours=t["colours"][:, :10]), r"colours: shape \(22, 10\)"),
        (lambda t: t["points"].__setitem__((3, 0, 0), float("nan")), "points: values that are"),
        (lambda t: t.pop("plane_mask"), r"\['plane_mask'\] missing"),
    ],
)
def test_a_checkpoint_whose_class_templates_do_not_fit_is_one_line_naming_it(
    tmp_path, damage, message
):
    """Class templates read back from a checkpoint are checked before any registration:
    a field of the wrong shape, a value that is not finite, a field missing."""
    from symlit.checkpoints import load_module, shipped_checkpoint

    checkpoint = torch.load(shipped_checkpoint(), map_location="cpu", weights_only=True)
    damage(checkpoint["class_templates"])
    path = tmp_path / "damaged.ckpt"
    torch.save(checkpoint, path)
    with pytest.raises(DatasetError, match=message) as raised:
        load_module(path)
    assert str(path) in str(raised.value) and "\n" not in str(raised.value)
