"""RelNet loss curves trained by one process and by two (torchrun, gloo on the CPU), over several seeds.

    python scripts/ddp_loss_curves.py --data DATASET --out runs/ddp_curves --figure docs/training_ddp_loss.png

Each seed trains the same small RelNet (64x48 input, stem width 8) for `--steps` steps of
`--batch` examples, once alone and once as two processes sharing every batch. The two differ
only where docs/training.md says they may (each process augments its half with its own RNG and
takes batch-norm statistics over it), so the curves should agree within the spread across
seeds. Prints a JSON summary (per-step means, the largest gap between them and the seeds'
standard deviation) and draws the figure.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np


def _config(args: argparse.Namespace, seed: int, out: Path):
    from assistant.training.configs import TrainConfig

    return TrainConfig(data=str(args.data), out=str(out), width=64, height=48, base_width=8, steps=args.steps,
                       batch=args.batch, lr=args.lr, warmup=0, checkpoint_every=args.steps, log_every=args.log_every,
                       seed=seed, threads=1, device="cpu")


def _worker(args: argparse.Namespace) -> None:
    from assistant.training.relnet_training import train_relnet

    train_relnet(_config(args, args.seed, args.worker_out), progress=False)


def _losses(run: Path) -> np.ndarray:
    return np.array([json.loads(line)["loss"] for line in (run / "train_log.jsonl").read_text().splitlines()])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--figure", type=Path)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=80)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=0.05)
    parser.add_argument("--log-every", type=int, default=5)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--worker-out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        _worker(args)
        return
    curves: dict[int, list[np.ndarray]] = {1: [], 2: []}
    for processes in (1, 2):
        for seed in range(args.seeds):
            run = args.out / f"p{processes}_seed{seed}"
            if not (run / "last.pt").exists():
                launcher = [sys.executable] if processes == 1 else [
                    sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(processes)]
                forwarded = ["--data", str(args.data), "--out", str(args.out), "--steps", str(args.steps), "--batch",
                             str(args.batch), "--lr", str(args.lr), "--log-every", str(args.log_every)]
                subprocess.run([*launcher, __file__, *forwarded, "--worker", "--seed", str(seed), "--worker-out",
                                str(run)], check=True, env=os.environ | {"OMP_NUM_THREADS": "1"})
            curves[processes].append(_losses(run))
    steps = np.arange(1, len(curves[1][0]) + 1) * args.log_every
    one, two = np.stack(curves[1]), np.stack(curves[2])
    gap = np.abs(one.mean(0) - two.mean(0))
    spread = np.sqrt((one.std(0, ddof=1) ** 2 + two.std(0, ddof=1) ** 2) / 2)
    summary = {"steps": steps.tolist(), "one_process_mean": one.mean(0).round(4).tolist(),
               "two_processes_mean": two.mean(0).round(4).tolist(), "max_gap_of_means": round(float(gap.max()), 4),
               "median_seed_std": round(float(np.median(spread)), 4),
               "gap_over_standard_error": round(float((gap / (spread * np.sqrt(2 / args.seeds))).max()), 2),
               "seeds": args.seeds}
    print(json.dumps(summary))
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.4), dpi=100)
        for processes, colour in ((1, "tab:blue"), (2, "tab:orange")):
            runs = np.stack(curves[processes])
            for curve in runs:
                ax.plot(steps, curve, color=colour, alpha=0.25, lw=1)
            ax.plot(steps, runs.mean(0), color=colour, lw=2,
                    label=f"{processes} process{'es' if processes > 1 else ''} (mean of {args.seeds} seeds)")
        ax.set_xlabel("step")
        ax.set_ylabel(f"training loss (mean of {args.log_every} steps)")
        ax.set_title(f"RelNet, batch {args.batch}: one process vs two (gloo)")
        ax.legend()
        fig.tight_layout()
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.figure)


if __name__ == "__main__":
    main()
