"""Spatial-RelNet inference timing: the runtime path stage by stage, and forward throughput.

`bench_spatial` times exactly the functions `predict_maps` composes, on a synthetic camera image
(seeded noise; the network's cost does not depend on the content) and a reference box in the
middle of it:

    resize    camera image -> input size (cv2 INTER_AREA) and the box (`scale_box`)
    encode    normalised RGB + Gaussian reference mask -> (1, 4, H, W) tensor
    forward   the network, `torch.inference_mode`, eval mode
    upsample  (6, H, W) maps -> float32 (6, Hc, Wc) at camera resolution (bilinear)
    total     `predict_maps` end to end (the sum of the stages plus call overhead)

Each stage is timed `repeats` times after a warm-up; the report gives the median and the 90th
percentile in milliseconds. Throughput is images per second of the forward pass alone at batch
1 and batch 8 (batch / median batch time). Timings depend on the machine's load; the report
records the thread count and the sizes so runs can be compared.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch

from assistant.models.spatial_relnet import (SpatialRelNet, encode_input, parameter_count, predict_maps,
                                             resize_to_input, upsample_maps)
from assistant.perception.boxes import Box

WARMUP = 5


def _timings_ms(fn: Callable[[], object], repeats: int) -> dict:
    for _ in range(WARMUP):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - start) * 1000.0)
    return {"median_ms": float(np.median(samples)), "p90_ms": float(np.percentile(samples, 90))}


def bench_spatial(model: SpatialRelNet, camera_width: int = 320, camera_height: int = 240, repeats: int = 50,
                  threads: int = 2) -> dict:
    """Latency of each stage of the camera-image -> six camera-resolution maps path, and forward
    throughput at batch 1 and 8. Sets torch's thread count for the run and restores it."""
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    config = model.config
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (camera_height, camera_width, 3), dtype=np.uint8)
    box = Box(camera_width * 3 // 8, camera_height * 3 // 8, camera_width * 5 // 8, camera_height * 5 // 8)
    previous_threads = torch.get_num_threads()
    was_training = model.training
    torch.set_num_threads(threads)
    model.eval()
    try:
        with torch.inference_mode():
            rgb_small, box_small = resize_to_input(rgb, box, config)
            x = encode_input(rgb_small, box_small, config)[None]
            maps = model(x)[0]
            stages = {
                "resize": _timings_ms(lambda: resize_to_input(rgb, box, config), repeats),
                "encode": _timings_ms(lambda: encode_input(rgb_small, box_small, config)[None], repeats),
                "forward": _timings_ms(lambda: model(x), repeats),
                "upsample": _timings_ms(lambda: upsample_maps(maps, camera_width, camera_height), repeats),
                "total": _timings_ms(lambda: predict_maps(model, rgb, box), repeats),
            }
            throughput = {}
            for batch in (1, 8):
                xb = x.expand(batch, -1, -1, -1).contiguous()
                median_ms = _timings_ms(lambda xb=xb: model(xb), max(1, repeats // batch))["median_ms"]
                throughput[f"batch_{batch}"] = batch * 1000.0 / median_ms
    finally:
        torch.set_num_threads(previous_threads)
        model.train(was_training)
    return {
        "threads": threads,
        "repeats": repeats,
        "camera_size": [camera_width, camera_height],
        "input_size": [config.width, config.height],
        "parameters": parameter_count(model),
        "stages": stages,
        "throughput_images_per_s": throughput,
    }
