"""`--executor ray` on a local Ray instance (2 CPUs, started and stopped here): the same bytes as a local run.

The dataset, a teacher cache and a study replay made on Ray equal the local ones; a worker killed
mid-item is retried by Ray and the dataset still equals the local one; a driver killed mid-run
leaves a folder the same command finishes. Kept small (a few items each): Ray's start is most of
the time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from assistant.dataset.generate import GenerationRequest, generate_dataset  # noqa: E402
from assistant.executors import ExecutorSettings, open_executor  # noqa: E402

pytestmark = pytest.mark.slow

SMALL = dict(width=96, height=72)


@pytest.fixture(scope="module")
def local_ray():
    """A Ray instance of this module's own: 2 CPUs, a small object store, no dashboard; its GCS address."""
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=200 * 1024 ** 2, log_to_driver=False)
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


@pytest.fixture
def on_ray(local_ray):
    with open_executor(ExecutorSettings("ray")) as executor:  # joins the running instance, leaves it running
        yield executor


def files(folder: Path) -> dict[str, bytes]:
    """Every file below `folder` but the lock, by relative path, as bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".lock"}


def _request(out: Path, scenes: int, split: str = "train") -> GenerationRequest:
    return GenerationRequest(out=out, split=split, scenes=scenes, views=1, seed=5, workers=1, **SMALL)


@pytest.fixture(scope="module")
def local_data(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "data"
    generate_dataset(_request(out, 6), progress=False)
    return out


def test_a_dataset_made_on_ray_is_the_local_one_byte_for_byte(local_data, on_ray, tmp_path):
    """Six scenes as Ray tasks: every file (images, depth, segmentation, annotations, manifest) the same bytes."""
    report = generate_dataset(_request(tmp_path / "ray", 6), progress=False, executor=on_ray)
    assert report.scenes_made == 6
    assert files(tmp_path / "ray") == files(local_data)


def test_the_test_split_with_ground_truth_is_the_same_bytes_on_ray(on_ray, tmp_path):
    """The ground-truth archives of the test split carry no time stamp: the same bytes from Ray and locally."""
    generate_dataset(_request(tmp_path / "local", 2, "test"), progress=False)
    generate_dataset(_request(tmp_path / "ray", 2, "test"), progress=False, executor=on_ray)
    made = files(tmp_path / "ray")
    assert any(name.startswith("ground_truth/") for name in made)
    assert made == files(tmp_path / "local")


def test_a_teacher_cache_made_on_ray_is_the_local_one_byte_for_byte(local_data, on_ray, tmp_path):
    """Each image's fields a Ray task that loads the RelNet once per worker: the same .npz bytes and manifest."""
    import torch

    from assistant.models.checkpoint import save_checkpoint
    from assistant.models.relnet import RelNet, RelNetConfig
    from assistant.training.teacher_cache import CacheRequest, build_teacher_cache

    torch.manual_seed(0)
    relnet = RelNet(RelNetConfig(base_width=8)).eval()
    checkpoint = tmp_path / "relnet.pt"
    save_checkpoint(checkpoint, {"config": relnet.config.to_json(), "model": relnet.state_dict(), "step": 1})
    request = CacheRequest(data=local_data, checkpoint=checkpoint, out=tmp_path / "local", pairs_per_image=2,
                           max_images=4, threads=1)
    local = build_teacher_cache(request, progress=False)
    on = build_teacher_cache(CacheRequest(**{**vars(request), "out": tmp_path / "ray"}), progress=False,
                             executor=on_ray)
    assert local["images_made"] == on["images_made"] == 4 and local["pairs_made"] == on["pairs_made"] > 0
    assert files(tmp_path / "ray") == files(tmp_path / "local")


def test_a_study_replayed_on_ray_logs_the_local_records_in_study_order(on_ray, tmp_path):
    """Three trials as Ray tasks: the log holds the local run's records, line by line, timings aside."""
    from assistant.language.grammar import load_vocabulary
    from assistant.study.log import read_log
    from assistant.study.make import MakeSettings, make_study
    from assistant.study.replay import ReplaySettings, replay_study

    vocabulary = load_vocabulary()
    study = make_study(MakeSettings(1, 3, 3), vocabulary)
    settings = ReplaySettings(speech="text", heatmaps="oracle")
    replay_study(study, tmp_path / "local", settings, vocabulary, progress=False)
    result = replay_study(study, tmp_path / "ray", settings, vocabulary, progress=False, executor=on_ray)
    assert (result.ran, result.total) == (3, 3)

    def untimed(folder: Path) -> list[dict]:
        return [{k: v for k, v in r.to_json().items() if k not in ("seconds", "stages")}
                | {"stages": [{k: v for k, v in s.items() if k != "seconds"} for s in r.to_json().get("stages") or []]}
                for r in read_log(folder / "trials.jsonl").records]

    assert untimed(tmp_path / "ray") == untimed(tmp_path / "local")
    assert [r.key for r in read_log(tmp_path / "ray" / "trials.jsonl").records] == [("P01", 0), ("P01", 1),
                                                                                     ("P01", 2)]
    assert (tmp_path / "ray" / "replay.json").read_bytes() == (tmp_path / "local" / "replay.json").read_bytes()


def _descendants_running(title: str) -> list[int]:
    """Pids of this process's descendants whose title starts with `title` (a Ray worker running a task)."""
    me, found = os.getpid(), []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            if not cmdline.startswith(title):
                continue
            pid = int(entry)
            while pid > 1:  # walk up: only workers of the Ray instance this test process started
                pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
                if pid == me:
                    found.append(int(entry))
                    break
        except (OSError, ValueError, IndexError):
            continue
    return found


def test_a_worker_killed_mid_item_is_retried_and_the_dataset_is_the_same(local_data, on_ray, tmp_path):
    """SIGKILL one Ray worker while it runs a scene: Ray runs that scene again, the files equal the local run."""
    killed: list[int] = []

    def kill_one() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not killed:
            running = _descendants_running("ray::_ray_item")
            if running:
                os.kill(running[0], signal.SIGKILL)
                killed.append(running[0])
            time.sleep(0.02)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    report = generate_dataset(_request(tmp_path / "ray", 6), progress=False, executor=on_ray)
    killer.join()
    assert killed, "no worker was seen running a scene"
    assert report.scenes_made == 6
    assert files(tmp_path / "ray") == files(local_data)


def test_a_driver_killed_mid_run_leaves_a_folder_the_same_command_finishes(local_data, local_ray, tmp_path):
    """`assistant dataset generate --executor ray --ray-address A` killed (SIGKILL) after a scene or two; the same
    command again, on the cluster that stayed up, finishes it: the files equal the local run."""
    out = tmp_path / "ray"
    command = [sys.executable, "-m", "assistant", "dataset", "generate", "--scenes", "6", "--views", "1", "--seed",
               "5", "--width", "96", "--height", "72", "--out", str(out), "--executor", "ray", "--ray-address",
               local_ray, "--quiet"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not list((out / "scenes").glob("*.json")) and process.poll() is None:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    done = len(list((out / "scenes").glob("*.json")))
    assert 0 < done < 6, f"{done} scenes were done when the driver was killed"
    finished = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert finished.returncode == 0, finished.stderr
    assert files(out) == files(local_data)
