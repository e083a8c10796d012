"""The synthetic cache under concurrent runs and kills: one complete render, no orphans."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import hydra
import pytest
from hydra import compose, initialize_config_dir

from symlit.paths import CONFIG_DIR

from .conftest import REPO_ROOT

#: A tiny synthetic dataset, rendered by a fresh process into the cache given as argv[1].
RENDER = """
import sys
from tests.test_cache import render_here
render_here(sys.argv[1], int(sys.argv[2]), *sys.argv[3:])
"""


def render_here(cache: Path | str, workers: int = 1, *overrides: str) -> None:
    """Render the tiny dataset into ``cache`` in this process."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[
                "data.scenes=3",
                "data.frames_per_scene=2",
                f"data.render_workers={workers}",
                f"data.cache_dir={cache}",
                *overrides,
            ],
        )
    hydra.utils.instantiate(cfg.data).prepare_data()


def render(cache: Path, workers: int = 1, *overrides: str) -> subprocess.Popen:
    """:func:`render_here` in a process of its own."""
    return subprocess.Popen(
        [sys.executable, "-c", RENDER, str(cache), str(workers), *overrides],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def digest(root: Path) -> str:
    """One hash of every file under ``root`` (paths and contents), the manifest aside (it
    records the files' times)."""
    total = hashlib.sha1()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.name != "manifest.json"):
        total.update(str(path.relative_to(root)).encode())
        total.update(path.read_bytes())
    return total.hexdigest()


def rendered(cache: Path) -> list[Path]:
    return [p for p in (cache / "synth").iterdir() if p.is_dir()]


@pytest.mark.slow
def test_two_runs_rendering_one_cache_at_once_make_one_complete_dataset(tmp_path):
    alone = tmp_path / "alone"
    render_here(alone)
    (expected,) = rendered(alone)
    for attempt in range(1):  # 10 in a row: docs/benchmarks.md (issue 19)
        shared = tmp_path / f"shared{attempt}"
        runs = [render(shared), render(shared)]
        for run in runs:
            assert run.wait(timeout=300) == 0, run.stderr.read()[-2000:]
        (dataset,) = rendered(shared)  # no partial render left beside it
        assert dataset.name == expected.name
        assert digest(dataset) == digest(expected)


def children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split()[2] == "Z")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_a_killed_render_leaves_no_worker_and_the_next_run_renders_it_whole(tmp_path):
    cache = tmp_path / "cache"
    run = render(cache, 2, "data.scenes=12")
    workers: list[int] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(workers) < 2:
        # The pool's workers (spawned children; the resource tracker is one too, not of the pool).
        workers = [
            c for c in children(run.pid) if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text()
        ]
        time.sleep(0.2)
    assert len(workers) == 2, "the render's workers did not start"
    time.sleep(2.0)  # mid-render
    os.kill(run.pid, signal.SIGKILL)
    run.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(alive(w) for w in workers):
        time.sleep(0.2)
    assert not any(alive(w) for w in workers), "a render worker outlived its parent"
    (unfinished,) = rendered(cache)
    assert unfinished.name.endswith(f".partial-{run.pid}")
    render_here(cache, 2, "data.scenes=12")
    (dataset,) = rendered(cache)  # the unfinished render was removed
    assert not dataset.name.count(".partial") and (dataset / ".complete").is_file()
    assert len(list((dataset / "data").rglob("*-color.png"))) == 12 * 2
