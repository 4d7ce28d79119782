"""What Ray costs per item against the local pool, on this machine: for docs/scaling.md.

    OMP_NUM_THREADS=1 python scripts/executor_overhead.py --out runs/executor_overhead --repeats 3 > overhead.json

Both executors get 2 workers (a local pool of 2 processes; a Ray instance of 2 CPUs started here).
Each job is run `--repeats` times per executor, alternating, and every item is timed inside its
worker, so the overhead per item is (wall time x workers - the items' own seconds) / items: what
dispatch, pickling, result transport and idle workers cost, item for item. Jobs:

- `empty`: items that return at once (pure dispatch);
- `scenes`: `dataset generate`'s item, scenes at the default 320x240, 3 views;
- `trials`: `study replay`'s item, text trials with oracle heatmaps (one process each for local:
  the replay's own default is one process; the pool figure is what a pool would give);
- `teacher`: `cache teacher`'s item with the shipped RelNet, 1 pair per image, 1 torch thread.

`--serial` adds items one after another in this process (the default of `cache teacher` and
`study replay`), `--jobs` picks jobs. Prints one JSON object: per job and executor the median wall seconds, median item seconds, and
the overhead per item; and Ray's start-up seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


class Timed:
    """`fn(state, item)` that also returns its own seconds (pickled by value into the workers)."""

    def __init__(self, fn) -> None:
        self.fn = fn

    def __call__(self, state, item):
        started = time.perf_counter()
        result = self.fn(state, item)
        return result, time.perf_counter() - started


def _empty(state, item):
    return item


def run_job(executor, fn, items, setup=None) -> tuple[float, list[float]]:
    started = time.perf_counter()
    seconds = [s for _, (_, s) in executor.map(Timed(fn), items, setup=setup)]
    return time.perf_counter() - started, seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/executor_overhead"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", type=int, default=12)
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--teacher-images", type=int, default=4)
    parser.add_argument("--jobs", nargs="+", default=["empty", "scenes", "trials", "teacher"],
                        help="which jobs to time (default all)")
    parser.add_argument("--serial", action="store_true", help="also time the items one after another in this "
                        "process (what cache teacher and study replay do by default)")
    args = parser.parse_args()

    import ray

    from assistant.dataset.generate import GenerationRequest, _make_scene, generate_dataset
    from assistant.executors import ExecutorSettings, LocalExecutor, RayExecutor
    from assistant.language.grammar import load_vocabulary
    from assistant.study.make import MakeSettings, make_study
    from assistant.study.replay import ReplaySettings, _trial_item, _TrialSetup
    from assistant.training.teacher_cache import CacheRequest, _cache_image, _CacheSetup, _cache_state

    out = args.out.resolve()
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    starts = []
    for _ in range(args.repeats):
        started = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, object_store_memory=200 * 1024 ** 2, log_to_driver=False)
        starts.append(time.perf_counter() - started)
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=200 * 1024 ** 2, log_to_driver=False)
    executors = {"local pool (2 processes)": LocalExecutor(2), "ray (2 CPUs)": RayExecutor(ExecutorSettings("ray"))}
    if args.serial:
        executors = {"this process": LocalExecutor(1), **executors}

    vocabulary = load_vocabulary()
    study = make_study(MakeSettings(1, args.trials, 3), vocabulary)
    replay_settings = ReplaySettings(speech="text", heatmaps="oracle")
    data = out / "data"
    generate_dataset(GenerationRequest(out=data, split="train", scenes=args.teacher_images, views=1, seed=1),
                     progress=False)
    teacher = CacheRequest(data=data, checkpoint=None, out=out / "cache", pairs_per_image=1, threads=1)
    (out / "cache" / "fields").mkdir(parents=True)
    image_ids = sorted(p.stem for p in (data / "annotations").glob("*.json"))

    def jobs(repeat: int, label: str) -> dict:
        scene_out = out / f"scenes_{repeat}_{label[:5]}"
        request = GenerationRequest(out=scene_out, split="train", scenes=args.scenes, views=3, seed=repeat)
        for sub in ("scenes", "images", "depth", "segmentation", "annotations", "ground_truth"):
            (scene_out / sub).mkdir(parents=True, exist_ok=True)
        return {
            "empty": (_empty, list(range(200)), None),
            "scenes": (_make_scene, [(request, i) for i in range(args.scenes)], None),
            "trials": (_trial_item, [(p, t, replay_settings, out / "replay", study.subject_start)
                                     for p, t in study.trials()],
                       _TrialSetup(vocabulary, None)),
            "teacher": (_cache_image, [(teacher, i) for i in image_ids], _CacheSetup(teacher)),
        }

    measured: dict[str, dict[str, list]] = {}
    for repeat in range(args.repeats):
        for label, executor in executors.items():
            for job, (fn, items, setup) in jobs(repeat, label).items():
                if job not in args.jobs or (job == "teacher" and repeat > 0):
                    continue  # tens of seconds an item: once is enough
                wall, seconds = run_job(executor, fn, items, setup)
                row = measured.setdefault(job, {}).setdefault(label, [])
                row.append({"wall": wall, "items": len(items), "item_seconds": seconds})
                print(f"{job} {label} repeat {repeat}: {wall:.2f} s", file=sys.stderr, flush=True)
    ray.shutdown()

    report: dict = {"ray_start_seconds_median": round(statistics.median(starts), 2), "jobs": {}}
    for job, by_executor in measured.items():
        report["jobs"][job] = {}
        for label, runs in by_executor.items():
            walls = [r["wall"] for r in runs]
            per_item = [statistics.median(r["item_seconds"]) for r in runs]
            workers = 1 if label == "this process" else 2
            overheads = [(r["wall"] * workers - sum(r["item_seconds"])) / r["items"] for r in runs]
            report["jobs"][job][label] = {
                "items": runs[0]["items"], "repeats": len(runs),
                "wall_seconds_median": round(statistics.median(walls), 3),
                "item_seconds_median": round(statistics.median(per_item), 4),
                "overhead_per_item_ms_median": round(1e3 * statistics.median(overheads), 2),
            }
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
