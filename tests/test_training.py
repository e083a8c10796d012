"""Two-stage training: the stage switch, a real few-step run, the CLI, DDP."""

from __future__ import annotations

import itertools
import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import hydra
import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import OmegaConf

from symlit.callbacks import StageSwitch
from symlit.data.objects import ObjectLibrary
from symlit.errors import ConfigError
from symlit.model.schedule import warmup_cosine
from symlit.paths import CONFIG_DIR
from tests.conftest import REPO_ROOT, TINY, compose_train, train_here
from tests.test_verification import inference_config


class SignalModule(L.LightningModule):
    """Logs a prescribed validation signal; records its stage at every training epoch."""

    def __init__(self, signal: list[float]) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(2, 1)
        self.signal = signal
        self.stage = 1
        self.stages_seen: list[int] = []

    def training_step(self, batch, batch_idx):
        return self.layer(batch[0]).pow(2).mean()

    def on_train_epoch_start(self) -> None:
        self.stages_seen.append(self.stage)

    def validation_step(self, batch, batch_idx):
        pass

    def on_validation_epoch_end(self) -> None:
        self.log("val/signal", self.signal[min(self.current_epoch, len(self.signal) - 1)])

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.01)


def stage_switch(**overrides) -> StageSwitch:
    """The configured StageSwitch (conf/callbacks/stage_switch.yaml) with ``overrides``;
    without the half-epoch fallback unless asked for."""
    config = OmegaConf.load(CONFIG_DIR / "callbacks" / "stage_switch.yaml").stage_switch
    values = OmegaConf.to_container(OmegaConf.merge(config, {"max_epochs": None}, overrides))
    assert values.pop("_target_") == "symlit.callbacks.StageSwitch"
    return StageSwitch(**values)


def loader():
    data = torch.utils.data.TensorDataset(torch.randn(8, 2))
    return torch.utils.data.DataLoader(data, batch_size=4)


def signal_trainer(tmp_path: Path, switch: StageSwitch, epochs: int) -> L.Trainer:
    return L.Trainer(
        max_epochs=epochs,
        callbacks=[switch, ModelCheckpoint(tmp_path, save_last=True)],
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        default_root_dir=tmp_path,
    )


def test_stage_switch_fires_when_the_signal_is_stable_and_survives_resume(tmp_path):
    signal = [0.5, 0.7, 0.85, 0.855, 0.857, 0.9, 0.9]
    switch = stage_switch(monitor="val/signal", min_value=0.8, min_delta=0.01, patience=2)
    module = SignalModule(signal)
    signal_trainer(tmp_path, switch, epochs=6).fit(module, loader(), loader())
    # Stable after the 5th validation (0.85 -> 0.857 over two checks): epoch 5 is stage two.
    assert module.stages_seen == [1, 1, 1, 1, 1, 2]
    assert switch.stage == 2 and switch.switched_at_step == 5 * 2
    checkpoint = torch.load(tmp_path / "last.ckpt", weights_only=True)
    assert any("StageSwitch" in key for key in checkpoint["callbacks"])

    resumed_switch = stage_switch(monitor="val/signal", min_value=0.8, min_delta=0.01, patience=2)
    resumed = SignalModule(signal)
    signal_trainer(tmp_path, resumed_switch, epochs=8).fit(
        resumed, loader(), loader(), ckpt_path=tmp_path / "last.ckpt"
    )
    assert resumed.stages_seen == [2, 2]
    assert resumed_switch.switched_at_step == 10
    assert resumed_switch.history == pytest.approx(signal[:5])  # restored, then frozen


def test_stage_switch_never_fires_on_an_improving_signal_or_in_stage_one_only(tmp_path):
    improving = stage_switch(monitor="val/signal", min_value=0.0, min_delta=0.01, patience=2)
    module = SignalModule([0.1, 0.2, 0.3, 0.4, 0.5])
    signal_trainer(tmp_path / "a", improving, epochs=5).fit(module, loader(), loader())
    assert module.stages_seen == [1] * 5 and improving.switched_at_step is None
    stage_one = stage_switch(monitor="val/signal", mode="epoch", switch_epoch=1, final_stage=1)
    module = SignalModule([0.5])
    signal_trainer(tmp_path / "b", stage_one, epochs=3).fit(module, loader(), loader())
    assert module.stages_seen == [1, 1, 1]


def test_stage_switch_at_a_fixed_step_and_epoch(tmp_path):
    by_step = stage_switch(mode="step", switch_step=3)
    module = SignalModule([0.5])
    signal_trainer(tmp_path / "a", by_step, epochs=3).fit(module, loader(), loader())
    # Two steps per epoch: step 3 is the second batch of epoch 1.
    assert by_step.switched_at_step == 3 and module.stages_seen == [1, 1, 2]
    by_epoch = stage_switch(mode="epoch", switch_epoch=2)
    module = SignalModule([0.5])
    signal_trainer(tmp_path / "b", by_epoch, epochs=3).fit(module, loader(), loader())
    assert module.stages_seen == [1, 1, 2]
    with pytest.raises(ValueError, match="switch_step"):
        stage_switch(mode="step")


def test_stage_switch_falls_back_after_a_fraction_of_an_epoch(tmp_path):
    """An improving signal never becomes stable: the fallback fires halfway through
    epoch 1 (max_epochs=1.5, two batches per epoch), at the batch it names."""
    fallback = stage_switch(
        monitor="val/signal", min_value=0.0, min_delta=0.01, patience=2, max_epochs=1.5
    )
    module = SignalModule([0.1, 0.2, 0.3, 0.4])
    signal_trainer(tmp_path, fallback, epochs=3).fit(module, loader(), loader())
    assert fallback.switched_at_step == 3 and module.stages_seen == [1, 1, 2]


def test_stage_switch_stops_on_a_missing_metric_when_strict(tmp_path, caplog):
    strict = stage_switch(monitor="val/absent")
    with pytest.raises(ConfigError, match=r"stage_switch.monitor: .*val/signal.*'val/absent'"):
        signal_trainer(tmp_path / "a", strict, epochs=2).fit(
            SignalModule([0.5]), loader(), loader()
        )
    lenient = stage_switch(monitor="val/absent", strict=False)
    module = SignalModule([0.5])
    signal_trainer(tmp_path / "b", lenient, epochs=2).fit(module, loader(), loader())
    assert module.stages_seen == [1, 1] and "val/absent" in caplog.text


class RankSignalModule(SignalModule):
    """Rank 0's signal is flat (stable after three checks), rank 1's keeps improving;
    each rank writes the stages it trained in."""

    def __init__(self, out: str) -> None:
        super().__init__([0.0])
        self.out = out

    def on_validation_epoch_end(self) -> None:
        value = 0.9 if self.global_rank == 0 else 0.1 * (self.current_epoch + 1)
        self.log("val/signal", value)

    def on_fit_end(self) -> None:
        Path(self.out, f"rank{self.global_rank}.json").write_text(json.dumps(self.stages_seen))


@pytest.mark.slow
@pytest.mark.ddp
def test_stage_switch_decides_for_every_rank_on_two_gloo_ranks(tmp_path):
    switch = stage_switch(monitor="val/signal", min_value=0.0, min_delta=0.01, patience=2)
    trainer = L.Trainer(
        max_epochs=5,
        accelerator="cpu",
        devices=2,
        strategy="ddp_spawn",
        callbacks=[switch],
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
    )
    trainer.fit(RankSignalModule(str(tmp_path)), loader(), loader())
    stages = [json.loads((tmp_path / f"rank{rank}.json").read_text()) for rank in (0, 1)]
    # Rank 0 is stable after the third validation; rank 1 alone never would be.
    assert stages[0] == stages[1] == [1, 1, 1, 2, 2]


def test_warmup_cosine_ramps_up_then_decays_to_the_final_factor():
    optimizer = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=2.0)
    rates = run_schedule(optimizer, total_steps=44, warmup_steps=4, final_factor=0.1)
    assert rates[:4] == pytest.approx([0.5, 1.0, 1.5, 2.0])
    # Half-way through the decay (step 4 + 20): the mean of the peak and the floor.
    assert rates[24] == pytest.approx((2.0 + 0.2) / 2)
    assert rates[4] == pytest.approx(2.0) and optimizer.param_groups[0]["lr"] == pytest.approx(0.2)
    assert all(a >= b for a, b in itertools.pairwise(rates[4:]))
    with pytest.raises(ValueError, match="warmup_steps"):
        warmup_cosine(optimizer, total_steps=4, warmup_steps=-1)


def test_warmup_cosine_shortens_the_ramp_to_a_tenth_of_a_short_run():
    optimizer = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=2.0)
    # 30 warm-up steps asked, 25 in the run: a 2-step ramp, then the decay.
    rates = run_schedule(optimizer, total_steps=25, warmup_steps=30, final_factor=0.0)
    assert rates[:3] == pytest.approx([1.0, 2.0, 2.0])
    assert all(a > b for a, b in itertools.pairwise(rates[2:]))
    # Fewer than 10 steps: no ramp at all.
    optimizer = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=2.0)
    assert run_schedule(optimizer, total_steps=4, warmup_steps=30)[0] == pytest.approx(2.0)


def run_schedule(optimizer: torch.optim.Optimizer, total_steps: int, **options) -> list[float]:
    """The learning rate of each of ``total_steps`` steps under :func:`warmup_cosine`."""
    schedule = warmup_cosine(optimizer, total_steps=total_steps, **options)
    rates = []
    for _ in range(total_steps):
        rates.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        schedule.step()
    return rates


def steps_trainer(steps: int) -> L.Trainer:
    """A quiet trainer of ``steps`` optimiser steps: no logger, checkpoints or validation."""
    return L.Trainer(
        max_steps=steps,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
    )


def test_a_configured_schedule_steps_every_training_step(tiny_cache):
    cfg = compose_train(
        f"data.cache_dir={tiny_cache}",
        "model.optimizer.lr=1e-3",
        "model.scheduler={_target_:symlit.model.schedule.warmup_cosine,_partial_:true,"
        "warmup_steps:2,final_factor:0.5}",
    )
    datamodule = hydra.utils.instantiate(cfg.data)
    model = hydra.utils.instantiate(cfg.model)
    trainer = steps_trainer(4)
    trainer.fit(model, datamodule=datamodule)
    # total_steps comes from the trainer (4): after them the rate is at its floor.
    assert trainer.optimizers[0].param_groups[0]["lr"] == pytest.approx(0.5e-3)


def seeded_run(cfg) -> tuple[L.LightningDataModule, dict, L.LightningModule]:
    """The datamodule, set up for fitting, its first validation batch and a fresh module of
    ``cfg``, seeded with 0."""
    L.seed_everything(0)
    datamodule = hydra.utils.instantiate(cfg.data)
    datamodule.prepare_data()
    datamodule.setup("fit")
    batch = next(iter(datamodule.val_dataloader()))
    return datamodule, batch, hydra.utils.instantiate(cfg.model)


def test_a_few_real_training_steps_lower_the_loss(tiny_cache):
    """Stage one lowers L_op; stage two then lowers L_nv on the points its gate lets in."""
    cfg = compose_train(f"data.cache_dir={tiny_cache}", "model.optimizer.lr=1e-3")
    datamodule, batch, model = seeded_run(cfg)

    def losses_on_batch() -> dict[str, torch.Tensor]:
        model.eval()
        with torch.no_grad():
            result = model._step(batch)
        model.train()
        return result

    def fit(steps: int) -> None:
        trainer = steps_trainer(steps)
        # Train on the validation frames themselves: the losses there must fall.
        trainer.fit(model, train_dataloaders=datamodule.val_dataloader())

    before = losses_on_batch()
    fit(40)
    after_stage_one = losses_on_batch()
    assert float(after_stage_one["loss_op"]) < 0.8 * float(before["loss_op"])
    assert after_stage_one["gate"].any()  # the weighted BCE opens the normal-loss gate
    model.stage = 2
    fit(80)
    after_stage_two = losses_on_batch()
    assert float(after_stage_two["loss_nv"]) < 0.8 * float(after_stage_one["loss_nv"])


def test_training_with_the_slab_loss_lowers_it(tiny_cache):
    """With ``model.slab_weight`` the slabs parallel to the GT planes lose confidence to the
    planes: ``L_sl`` falls on the frames trained on, and the run logs it."""
    cfg = compose_train(
        f"data.cache_dir={tiny_cache}", "model.optimizer.lr=1e-3", "model.slab_weight=1.0"
    )
    assert cfg.model.slab_bandwidth == cfg.inference.ransac.inlier_distance
    datamodule, batch, model = seeded_run(cfg)
    model.stage = 2
    model.eval()
    with torch.no_grad():
        before = float(model._step(batch)["loss_sl"])
    trainer = steps_trainer(40)
    trainer.fit(model, train_dataloaders=datamodule.val_dataloader())
    model.eval()
    with torch.no_grad():
        after = float(model._step(batch)["loss_sl"])
    assert before > 0 and after < 0.8 * before
    assert "train/loss_sl" in trainer.callback_metrics


def run_train(
    cwd: Path, *overrides: str, flags: tuple[str, ...] = ()
) -> subprocess.CompletedProcess:
    # The repository on the path: runs may add the callbacks of ``tests/callbacks.py``.
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO_ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "symlit.train", *flags, *TINY, *overrides],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )


def killable_run(cache_dir: Path) -> tuple[str, ...]:
    """Two epochs of 4 steps, last.ckpt every 2 steps, stage two from step 3, the mug
    class held out."""
    return (
        f"data.cache_dir={cache_dir}",
        "experiment=stage2",
        "data.batch_size=2",
        "trainer.max_epochs=2",
        "+trainer.limit_val_batches=2",
        "callbacks.stage_switch.mode=step",
        "callbacks.stage_switch.switch_step=3",
        "callbacks.step_checkpoint.every_n_train_steps=2",
        "data.holdout_classes=[mug]",
    )


@pytest.fixture(scope="module")
def trained(tiny_cache, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """One uninterrupted :func:`killable_run` in the default run layout: (cwd, result)."""
    cwd = tmp_path_factory.mktemp("train")
    return cwd, run_train(cwd, *killable_run(tiny_cache))


@pytest.mark.xdist_group("trained")  # one worker runs the fixture for both its tests
def test_train_command_writes_checkpoints_logs_and_metrics(tiny_cache, trained, tmp_path):
    cwd, result = trained
    assert result.returncode == 0, result.stderr[-3000:]
    runs = list((cwd / "outputs" / "stage2" / "runs").iterdir())
    assert len(runs) == 1
    metrics = json.loads((runs[0] / "metrics.json").read_text())
    for key in (
        "val/onplane_auroc",
        "val/normal_angle_median_deg",
        "stage_switch_step",
        "best_ckpt",
    ):
        assert key in metrics
    assert metrics["stage_switch_step"] == 3
    assert (runs[0] / metrics["best_ckpt"]).is_file()
    assert (runs[0] / "checkpoints" / "last.ckpt").is_file()
    assert list((runs[0] / "tensorboard").glob("events.out.tfevents.*"))
    checkpoint = torch.load(runs[0] / "checkpoints" / "last.ckpt", weights_only=True)
    assert checkpoint["stage"] == 2
    assert checkpoint["model_config"]["_target_"] == "symlit.model.SymmetryModule"
    # The data settings, plain (the file opened with weights_only above): reader and renderer.
    data = checkpoint["datamodule_hyper_parameters"]
    assert (data["num_points"], data["scenes"], data["cache_dir"]) == (256, 3, str(tiny_cache))
    assert data["augmentation"]["translation_noise"] >= 0 and isinstance(data["scene"], dict)
    # The class prior of the verification: the plane counts of the training annotation.
    (root,) = [path for path in (tiny_cache / "synth").iterdir() if (path / ".complete").is_file()]
    objects = ObjectLibrary(root / "classes.txt", root / "symmetries.txt", root / "models", 0.004)
    assert checkpoint["planes_per_class"] == objects.planes_per_class()
    assert checkpoint["class_names"] == objects.names
    assert checkpoint["holdout_classes"] == ["mug"]  # split=holdout of symlit.evaluate reads it
    # ... and the class models as registration templates, the same as built from the data.
    neighbours = inference_config("default").verification.neighbours
    templates = objects.templates(checkpoint["class_templates"]["points"].shape[1], neighbours)
    for name, value in templates.state().items():
        assert torch.equal(checkpoint["class_templates"][name], value), name
    assert "epoch 1" in result.stdout  # one progress line per epoch without a terminal
    assert re.search(r"epoch 1: (\d+)/\1 \(100%\)", result.stderr)  # and within it, in the log

    # Resuming the finished run is a clear message, not a crash (a run that stopped early
    # trains on: test_a_run_killed_inside_an_epoch_resumes_to_the_same_metrics).
    last = runs[0] / "checkpoints" / "last.ckpt"
    expected = rf"ckpt_path={last}: its run finished all 2 of trainer\.max_epochs = 2"
    with pytest.raises(ConfigError, match=expected):
        train_here(
            tmp_path / "resumed",
            f"data.cache_dir={tiny_cache}",
            "experiment=stage2",
            "+trainer.limit_train_batches=3",
            "+trainer.limit_val_batches=2",
            f"ckpt_path={last}",
            "trainer.max_epochs=2",
        )
    assert not any((tmp_path / "resumed").rglob("*.ckpt"))


@pytest.mark.slow
@pytest.mark.xdist_group("trained")
def test_a_run_killed_inside_an_epoch_resumes_to_the_same_metrics(
    tiny_cache, trained, tmp_path, caplog
):
    """kill -9 after step 3 of epoch 0 (last.ckpt from step 2), resumed from last.ckpt:
    the same stage switch, steps and validation figures as the uninterrupted run."""
    run = killable_run(tiny_cache)
    cwd, whole = trained
    assert whole.returncode == 0, whole.stderr[-3000:]
    (whole_dir,) = (cwd / "outputs" / "stage2" / "runs").iterdir()
    kill = ("+callbacks.kill._target_=tests.callbacks.KillAtStep", "+callbacks.kill.step=3")
    assert run_train(tmp_path, *run, *kill, "hydra.run.dir=killed").returncode == -9
    killed = tmp_path / "killed"
    assert not (killed / "metrics.json").exists()
    last = killed / "checkpoints" / "last.ckpt"
    state = torch.load(last, weights_only=False)
    assert (state["epoch"], state["global_step"]) == (0, 2)
    expected = json.loads((whole_dir / "metrics.json").read_text())
    assert expected["global_step"] // 2 > 2  # step 2 was inside the first epoch
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train_here(tmp_path / "resumed", *run, f"ckpt_path={last}")
    said = " ".join(str(w.message) for w in caught) + caplog.text
    assert "not resumable" not in said and "dirpath has changed" not in said
    metrics = json.loads((tmp_path / "resumed" / "metrics.json").read_text())
    figures = {key for key, value in expected.items() if isinstance(value, float)}
    assert figures and figures == {k for k, v in metrics.items() if isinstance(v, float)}
    for key in figures:  # float32 on one machine: the same to the last bit
        assert metrics[key] == expected[key], key
    for key in ("global_step", "stage_switch_step"):
        assert metrics[key] == expected[key], key
    assert metrics["best_ckpt"] == "../killed/checkpoints/best.ckpt"
    assert metrics["resumed_from"] == str(last.resolve())
    # The resumed curves go on in the killed run's TensorBoard folder (event files are
    # named ...tfevents.<time>.<host>.<pid>.<n>: one process, then the other).
    writers = {path.name.split(".")[-2] for path in (killed / "tensorboard").glob("events.*")}
    assert len(writers) == 2
    assert not (tmp_path / "resumed" / "tensorboard").exists()


def test_ycb_experiment_renders_the_shared_textured_meshes(tiny_cache):
    """experiment=ycb: the shared models' points and planes, their textured meshes, the
    textured scenes' sensor and labels from annotated poses, cut at their depth gaps;
    best.ckpt by the network's own validation quality."""
    cfg = compose_train(f"data.cache_dir={tiny_cache}", "experiment=ycb")
    assert (Path(cfg.data.models_root) / "002_master_chef_can" / "points.xyz").is_file()
    assert (Path(cfg.data.meshes_root) / "002_master_chef_can" / "textured.obj").is_file()
    assert Path(cfg.data.symmetries).is_file()
    assert cfg.data.scene.depth_quantum == 0.001 and cfg.data.scene.label_translation > 0
    assert cfg.callbacks.model_checkpoint.monitor == "val/quality"
    assert cfg.data.depth_gap == 0.01  # trained on the labels' bulk


def test_stage_one_experiment_never_switches(tiny_cache, tmp_path):
    """The composed experiment's callback, driven by a trainer: even a step trigger at
    step 1 leaves every epoch in stage one."""
    cfg = compose_train(
        f"data.cache_dir={tiny_cache}",
        "experiment=stage1",
        "callbacks.stage_switch.mode=step",
        "callbacks.stage_switch.switch_step=1",
    )
    switch = hydra.utils.instantiate(cfg.callbacks.stage_switch)
    module = SignalModule([0.5])
    signal_trainer(tmp_path, switch, epochs=3).fit(module, loader(), loader())
    assert module.stages_seen == [1, 1, 1] and switch.switched_at_step is None


def test_paper_experiment_trains_the_paper_size_on_densefusion_crops(tiny_cache, tmp_path):
    """The GPU command, a few steps on the CPU: the paper's network on unresized crops."""
    run = tmp_path / "run"
    metrics = train_here(
        run,
        f"data.cache_dir={tiny_cache}",
        "experiment=paper",
        "data.crop_size=null",
        "data.batch_size=2",  # the network and crops are the paper's; two samples suffice
        "trainer.max_epochs=1",
        "+trainer.limit_train_batches=1",
        "+trainer.limit_val_batches=1",
    )
    checkpoint = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    assert checkpoint["model_config"]["net"]["point_widths"] == [64, 128, 512, 1024]
    assert checkpoint["input_config"]["crop_size"] is None
    assert "depth_gap" not in checkpoint["input_config"]  # off: not a setting of the samples
    parameters = sum(v.numel() for k, v in checkpoint["state_dict"].items() if "weight" in k)
    assert parameters > 5_000_000
    assert "val/onplane_auroc" in metrics
    assert "val/onplane_auroc" in json.loads((run / "metrics.json").read_text())


@pytest.mark.slow
@pytest.mark.ddp
def test_ddp_on_two_cpu_processes_writes_one_run_folder(tiny_cache, tmp_path):
    # Render first, so that both ranks find the cache (prepare_data runs on rank 0 only).
    hydra.utils.instantiate(compose_train(f"data.cache_dir={tiny_cache}").data).prepare_data()
    result = run_train(
        tmp_path,
        f"data.cache_dir={tiny_cache}",
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "trainer.max_epochs=1",
        "+trainer.limit_train_batches=1",
        "+trainer.limit_val_batches=1",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    runs = list((tmp_path / "outputs" / "train" / "runs").iterdir())
    assert len(runs) == 1, runs
    assert (runs[0] / "metrics.json").is_file()
    assert "distributed_backend=gloo" in result.stdout + result.stderr


@pytest.mark.slow
def test_multirun_sweep_of_eps_and_threshold(tiny_cache, tmp_path):
    result = run_train(
        tmp_path,
        f"data.cache_dir={tiny_cache}",
        "model.eps1=0.002,0.003",
        "model.confidence_threshold=0.5",
        "trainer.max_epochs=1",
        "+trainer.limit_train_batches=1",
        "+trainer.limit_val_batches=1",
        flags=("-m",),
    )
    assert result.returncode == 0, result.stderr[-3000:]
    (sweep,) = (tmp_path / "outputs" / "train" / "multiruns").iterdir()
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir() and p.name.isdigit())
    assert jobs == ["0", "1"]
    assert all((sweep / job / "metrics.json").is_file() for job in jobs)
