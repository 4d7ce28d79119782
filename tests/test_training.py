"""RelNet training: the pair dataset and its balance, a few steps learn, resume == uninterrupted, evaluation."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from assistant.dataset.format import Dataset
from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.errors import UsageError
from assistant.models.checkpoint import load_relnet
from assistant.models.relnet import NONE_CLASS, RelNet, RelNetConfig
from assistant.relation import Relation
from assistant.training.pairs import FLIP_LABEL, FLIP_RELATION, BalancedSampler, PairDataset
from assistant.training.relnet_eval import scores, table_markdown
from assistant.training.relnet_training import TrainConfig, init_state, lr_factor, train_relnet

MODEL = dict(width=64, height=48, base_width=8)


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pairs")
    generate_dataset(GenerationRequest(out=out, split="train", scenes=3, views=2, seed=11, workers=1, width=96,
                                       height=72), progress=False)
    return out


@pytest.fixture(scope="module")
def pairs(tiny_set) -> PairDataset:
    return PairDataset(Dataset(tiny_set), RelNetConfig(**MODEL))


def test_pairs_are_the_single_relation_pairs(tiny_set, pairs):
    """Exactly the pairs with one holding relation become examples, labelled with it."""
    expected = Counter()
    for record in Dataset(tiny_set).records():
        for p in record.pairs:
            if len(p.relations) == 1:
                expected[p.relations[0].value] += 1
    assert pairs.class_counts() == {r.value: expected.get(r.value, 0) for r in Relation}
    x, y = pairs.batch(range(4))
    assert x.shape == (4, 5, 48, 64) and y.dtype == torch.int64


def test_balanced_sampler_draws_classes_uniformly():
    """With 100:1 imbalance, every present class gets ~1/k of the draws; absent classes never."""
    labels = np.array([1] * 1000 + [2] * 1000 + [0] * 10 + [5] * 10)
    sampler = BalancedSampler(labels, seed=3)
    drawn = np.concatenate([labels[sampler.indices(step, 64)[0]] for step in range(100)])
    share = np.bincount(drawn, minlength=6) / drawn.size
    assert share[3] == share[4] == 0
    assert np.allclose(share[[0, 1, 2, 5]], 0.25, atol=0.03)
    assert np.array_equal(sampler.indices(7, 8)[0], BalancedSampler(labels, seed=3).indices(7, 8)[0])


def test_flip_swaps_left_and_right_only():
    assert [Relation.__members__[n].channel for n in ("LEFT", "RIGHT")] == [1, 2]
    assert FLIP_RELATION.tolist() == [0, 2, 1, 3, 4, 5]
    assert FLIP_LABEL.tolist() == [0, 2, 1, 3, 4, 5, NONE_CLASS]


def test_lr_schedule():
    assert lr_factor(0, 10, 100) == pytest.approx(0.1)
    assert lr_factor(10, 10, 100) == pytest.approx(1.0)
    assert lr_factor(100, 10, 100) == pytest.approx(0.0)


def _config(tmp: Path, data: Path, **kw) -> TrainConfig:
    base = dict(data=str(data), out=str(tmp), steps=6, batch=8, lr=0.05, warmup=0, checkpoint_every=3, log_every=1,
                threads=1, **MODEL)
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.slow
def test_resume_continues_exactly(tmp_path, tiny_set, pairs):
    """Stopping at step 3 and resuming gives the same weights at step 6 as an uninterrupted run."""
    full = _config(tmp_path / "a", tiny_set)
    train_relnet(full, progress=False, pairs=pairs)
    part = _config(tmp_path / "b", tiny_set)
    train_relnet(part, progress=False, pairs=pairs, stop_at=3)
    assert load_relnet(tmp_path / "b" / "last.pt")[1]["step"] == 3
    train_relnet(part, resume=True, progress=False, pairs=pairs)
    a, meta_a = load_relnet(tmp_path / "a" / "last.pt")
    b, meta_b = load_relnet(tmp_path / "b" / "last.pt")
    assert meta_a["step"] == meta_b["step"] == 6
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.allclose(x.float(), y.float(), atol=1e-6), name


def test_refusals(tmp_path, tiny_set, pairs):
    """A second run into a used folder, or resuming with other settings, is a UsageError."""
    cfg = _config(tmp_path, tiny_set, steps=1)
    train_relnet(cfg, progress=False, pairs=pairs)
    with pytest.raises(UsageError, match="--resume"):
        train_relnet(cfg, progress=False, pairs=pairs)
    with pytest.raises(UsageError, match="other settings"):
        train_relnet(replace(cfg, seed=5, steps=2), resume=True, progress=False, pairs=pairs)
    with pytest.raises(UsageError, match="does not exist"):
        train_relnet(_config(tmp_path / "new", tiny_set), resume=True, progress=False, pairs=pairs)


@pytest.mark.slow
def test_a_few_steps_reduce_the_loss(tmp_path, tiny_set, pairs):
    """Overfitting one fixed small set: the training loss falls far below its start (log(6) ~ 1.79).
    AdamW, because it overfits this tiny network on every seed (to under 0.1 in 120 steps), while
    SGD at this size stalls on a plateau for some seeds and CPUs, which would test the dice."""
    import json

    cfg = _config(tmp_path, tiny_set, steps=120, batch=16, lr=3e-3, optimizer="adamw", augment=False,
                  checkpoint_every=120, log_every=20)
    train_relnet(cfg, progress=False, pairs=pairs)
    losses = [json.loads(line)["loss"] for line in (tmp_path / "train_log.jsonl").read_text().splitlines()]
    assert losses[-1] < 0.3 * losses[0]


def test_scores_and_table():
    """Per-relation accuracy is per-class recall; mean skips absent classes; the table has Table I's columns."""
    true = np.array([0, 0, 1, 1, 1, 2])
    pred = np.array([0, 1, 1, 1, 2, 2])
    s = scores(pred, true)
    assert s.per_relation["inside"] == 0.5 and s.per_relation["left"] == pytest.approx(2 / 3)
    assert s.per_relation["on_top"] is None
    assert s.mean == pytest.approx((0.5 + 2 / 3 + 1.0) / 3)
    table = table_markdown([("Full model", s)])
    assert table.splitlines()[0] == "| Model | Mean | Inside | Left | Right | In Front | Behind | On Top |"
    assert "| Full model | 72.2 | 50.0 | 66.7 | 100.0 | - | - | - |" in table


def test_by_reference_splits_accuracy_by_the_reference_type():
    """Per (reference type, true relation): pair count, accuracy and what the mistakes were taken for."""
    from assistant.training.relnet_eval import by_reference, weakest_groups

    refs = ["board", "board", "board", "tray", "tray", "board"]
    true = np.array([5, 5, 5, 0, 0, 1])   # on_top x3 on the board, inside x2 in the tray, left of the board
    pred = np.array([0, 0, 5, 0, 0, 1])
    groups = by_reference(refs, pred, true)
    assert groups["board"]["on_top"] == {"pairs": 3, "mistaken_for": {"inside": 2}, "accuracy": pytest.approx(1 / 3)}
    assert groups["tray"]["inside"] == {"pairs": 2, "mistaken_for": {}, "accuracy": 1.0}
    assert groups["board"]["left"]["accuracy"] == 1.0
    assert weakest_groups(groups) == ["  on_top the board: 33.3 % of 3 (taken for inside 2)"]


@pytest.mark.parametrize("dtype,atol", [("float32", 1e-5), ("float16", 5e-4)])
def test_teacher_cache_equals_on_the_fly(tmp_path, tiny_set, dtype, atol):
    """Cached posteriors at sampled cells == hallucinating there on the fly with the same frozen RelNet."""
    from assistant.models.checkpoint import save_checkpoint
    from assistant.models.hallucination import Hallucinator, MaskMode
    from assistant.models.relnet import RelNet
    from assistant.models.relnet_input import encode, input_boxes, resize_rgb
    from assistant.training.teacher_cache import CacheRequest, TeacherCache, build_teacher_cache, image_pairs

    torch.manual_seed(0)
    model = RelNet(RelNetConfig(**MODEL)).eval()
    ckpt = tmp_path / "relnet.pt"
    save_checkpoint(ckpt, {"config": model.config.to_json(), "model": model.state_dict(), "step": 1})
    request = CacheRequest(data=tiny_set, checkpoint=ckpt, out=tmp_path / "cache", pairs_per_image=3, max_images=4,
                           dtype=dtype, threads=1, batch=17)
    report = build_teacher_cache(request, progress=False)
    dataset = Dataset(tiny_set)
    expected_pairs = [image_pairs(dataset.record(i), 3, 0) for i in range(4)]
    assert report["images_made"] == 4 and report["pairs_made"] == sum(map(len, expected_pairs)) > 0
    assert build_teacher_cache(request, progress=False)["images_resumed"] == 4  # resumes, recomputes nothing
    cache = TeacherCache(tmp_path / "cache")
    assert cache.teacher == "implant" == cache.manifest["teacher"]
    rng = np.random.default_rng(0)
    for image_id, pairs_of_image in zip(dataset.image_ids[:4], expected_pairs):
        record = dataset.record_by_id(image_id)
        with np.load(tmp_path / "cache" / "fields" / f"{image_id}.npz") as data:
            stored = list(zip(data["references"].tolist(), data["subjects"].tolist()))
            assert stored == pairs_of_image
            assert data["fields"].shape == (len(stored), 6, 6, 8) and data["fields"].dtype == np.dtype(dtype)
        boxes = {o.name: o.box for o in record.objects}
        rgb = resize_rgb(dataset.rgb(image_id), model.config)
        for reference, subject in stored:
            sb, rb = input_boxes([boxes[subject], boxes[reference]], 96, 72, model.config)
            h = Hallucinator(model, encode(rgb, rb, sb, model.config), sb, MaskMode.FOLLOW)
            cells = np.stack([rng.integers(0, 8, 5), rng.integers(0, 6, 5)], axis=1)
            live = h.posteriors(torch.from_numpy(cells)).numpy()
            assert np.allclose(cache.lookup(image_id, reference, subject, cells), live, atol=atol)
    with pytest.raises(UsageError, match="other settings"):
        build_teacher_cache(replace(request, mask_mode=MaskMode.FIXED), progress=False)


def test_none_class_adds_the_pairs_in_no_relation(tmp_path):
    """With the no-relation class, the pairs the oracle gives no relation join as label NONE_CLASS."""
    generate_dataset(GenerationRequest(out=tmp_path, split="train", scenes=2, views=1, seed=1, workers=1, width=96,
                                       height=72), progress=False)  # seed 1: objects far apart
    dataset = Dataset(tmp_path)
    unrelated = sum(not p.relations for record in dataset.records() for p in record.pairs)
    assert unrelated > 0
    six = PairDataset(dataset, RelNetConfig(**MODEL))
    with_none = PairDataset(dataset, RelNetConfig(**MODEL, none_class=True))
    counts = with_none.class_counts()
    assert counts.pop("none") == unrelated
    assert counts == six.class_counts()
    assert with_none.skipped_none == 0 and six.skipped_none == unrelated
    assert (with_none.labels == NONE_CLASS).sum() == unrelated


def test_none_class_network_gives_six_relation_probabilities():
    """Seven logits; the relation posteriors are the first six softmax columns (the rest is "no relation")."""
    model = RelNet(RelNetConfig(**MODEL, none_class=True)).eval()
    logits = model(torch.randn(3, 5, 48, 64))
    assert logits.shape == (3, 7)
    relation = model.relation_posteriors(logits)
    assert relation.shape == (3, 6)
    assert torch.allclose(relation.sum(1) + torch.softmax(logits, 1)[:, NONE_CLASS], torch.ones(3), atol=1e-6)
    six = RelNet(RelNetConfig(**MODEL)).eval()
    assert torch.allclose(six.relation_posteriors(six(torch.randn(2, 5, 48, 64))).sum(1), torch.ones(2), atol=1e-6)


def test_none_class_scores_keep_the_mean_over_six_relations():
    """A relation pair called "none" is an error of its relation; none's recall is reported apart."""
    true = np.array([0, 0, 1, NONE_CLASS, NONE_CLASS])
    pred = np.array([0, NONE_CLASS, 1, NONE_CLASS, 1])
    s = scores(pred, true, num_classes=7)
    assert s.per_relation["inside"] == 0.5 and s.per_relation["left"] == 1.0
    assert s.mean == pytest.approx(0.75) and s.none == 0.5 and s.counts["none"] == 2
    assert np.array(s.confusion).shape == (7, 7)
    assert scores(pred[:3] % NONE_CLASS, true[:3]).none is None


def test_init_from_a_relnet_checkpoint_loads_all_but_fc(tmp_path, tiny_set, pairs):
    """--init accepts one of our checkpoints: a none-class run starts from the six-way backbone."""
    train_relnet(_config(tmp_path / "six", tiny_set, steps=1), progress=False, pairs=pairs)
    source, _ = load_relnet(tmp_path / "six" / "last.pt")
    with_none = PairDataset(Dataset(tiny_set), RelNetConfig(**MODEL, none_class=True))
    cfg = _config(tmp_path / "none", tiny_set, steps=1, lr=0.0, none_class=True, init=str(tmp_path / "six" / "last.pt"))
    train_relnet(cfg, progress=False, pairs=with_none)
    started, meta = load_relnet(tmp_path / "none" / "last.pt")
    assert started.config.none_class and started.fc.out_features == 7
    assert torch.equal(started.layer3[0].conv1.weight, source.layer3[0].conv1.weight)
    assert set(init_state(tmp_path / "six" / "last.pt")) == set(source.state_dict())
    (tmp_path / "junk.pt").write_bytes(b"not a file torch reads")
    with pytest.raises(UsageError, match="--init"):
        init_state(tmp_path / "junk.pt")


def test_channel_shuffle_permutes_colour_only(pairs):
    """Shuffling changes the RGB channels but never the masks or the label; off, the dice are untouched."""
    plain_x, plain_y = pairs.batch(range(6), np.random.default_rng(4))
    again_x, _ = pairs.batch(range(6), np.random.default_rng(4), channel_shuffle=0.0)
    assert torch.equal(plain_x, again_x)
    shuffled = [pairs.encode(0, np.random.default_rng(seed), channel_shuffle=1.0) for seed in range(12)]
    unflipped = [(x, y) for x, y in shuffled if torch.equal(x[3:], pairs.encode(0)[0][3:])]
    assert unflipped, "some draws do not flip"
    reference = pairs.encode(0)[0]
    assert all(y == pairs.encode(0)[1] for _, y in unflipped)
    colour_changed = [not torch.allclose(x[:3], reference[:3], atol=0.3) for x, _ in unflipped]
    assert any(colour_changed)


def test_clarity_is_zero_below_the_oracle_threshold_and_rises_to_one():
    """clip(2 (score - 0.5), 0, 1) per relation, in Relation order."""
    from assistant.training.pairs import relation_clarity

    scores = {r: 0.3 for r in Relation} | {Relation.LEFT: 0.75, Relation.ON_TOP: 1.0, Relation.INSIDE: 0.5}
    assert relation_clarity(scores).tolist() == [0.0, 0.5, 0.0, 0.0, 0.0, 1.0]


def test_graded_pairs_keep_every_pair_and_mirror_their_clarity(tmp_path):
    """A graded RelNet learns from all pairs; a flipped example's clarities swap left and right with it."""
    generate_dataset(GenerationRequest(out=tmp_path, split="train", scenes=2, views=1, seed=1, workers=1, width=96,
                                       height=72), progress=False)
    dataset = Dataset(tmp_path)
    graded = PairDataset(dataset, RelNetConfig(**MODEL, graded=True))
    with_none = PairDataset(dataset, RelNetConfig(**MODEL, none_class=True))
    assert graded.class_counts() == with_none.class_counts() and graded.num_label_classes == 7
    for index, example in enumerate(graded.examples):
        if example.label == NONE_CLASS:
            assert not example.clarity.any()
        else:
            assert example.clarity.argmax() == example.label and example.clarity.max() > 0
    lateral = next(i for i, e in enumerate(graded.examples) if e.label == Relation.LEFT.channel)
    x, label, target = graded.encode_with_clarity(lateral)
    draws = [graded.encode_with_clarity(lateral, np.random.default_rng(seed)) for seed in range(8)]
    flipped = [(y, c) for _, y, c in draws if y == Relation.RIGHT.channel]
    assert flipped and all(np.array_equal(c, target[FLIP_RELATION]) for _, c in flipped)
    _, labels, targets = graded.batch_with_clarity(range(3))
    assert targets.shape == (3, 6) and targets.dtype == torch.float32 and labels.shape == (3,)


def test_graded_network_gives_sigmoid_clarities_and_is_scored_on_relation_pairs():
    """Six independent sigmoids (no sum to one); no none class alongside."""
    model = RelNet(RelNetConfig(**MODEL, graded=True)).eval()
    logits = model(torch.randn(3, 5, 48, 64))
    assert logits.shape == (3, 6)
    assert torch.allclose(model.relation_posteriors(logits), torch.sigmoid(logits))
    with pytest.raises(ValueError, match="graded"):
        RelNetConfig(**MODEL, graded=True, none_class=True)


@pytest.mark.slow
def test_graded_training_lowers_the_clarity_loss_and_round_trips(tmp_path, tiny_set):
    """A few BCE steps on the clarity targets lower the loss; the checkpoint comes back graded."""
    graded = PairDataset(Dataset(tiny_set), RelNetConfig(**MODEL, graded=True))
    result = train_relnet(_config(tmp_path, tiny_set, steps=30, lr=0.05, graded=True, log_every=5),
                          progress=False, pairs=graded)
    log = [json.loads(line) for line in open(tmp_path / "train_log.jsonl")]
    assert log[-1]["loss"] < log[0]["loss"]
    model, _ = load_relnet(result.checkpoint)
    assert model.config.graded and model.fc.out_features == 6


def test_object_recolour_changes_each_segment_on_its_own(tiny_set):
    """Every segment keeps one colour change throughout; masks and labels are untouched; it needs the segmentation."""
    from assistant.training.pairs import recolour_segments

    rgb = np.full((4, 6, 3), (200, 100, 50), np.uint8)
    segmentation = np.zeros((4, 6), np.uint8)
    segmentation[:, 3:] = 255
    out = recolour_segments(rgb, segmentation, np.random.default_rng(0))
    assert (out[:, :3] == out[0, 0]).all() and (out[:, 3:] == out[0, 3]).all()
    assert not np.array_equal(out[0, 0], out[0, 3])
    plain = PairDataset(Dataset(tiny_set), RelNetConfig(**MODEL))
    with pytest.raises(ValueError, match="segmentation"):
        plain.encode(0, np.random.default_rng(0), object_recolour=1.0)
    segmented = PairDataset(Dataset(tiny_set), RelNetConfig(**MODEL), segmentation=True)
    reference, reference_label = segmented.encode(0)
    draws = [segmented.encode(0, np.random.default_rng(seed), object_recolour=1.0) for seed in range(12)]
    unflipped = [(x, y) for x, y in draws if torch.equal(x[3:], reference[3:])]
    assert unflipped and all(y == reference_label for _, y in unflipped)
    assert all(not torch.allclose(x[:3], reference[:3], atol=0.3) for x, _ in unflipped)


def test_train_relnet_refuses_graded_with_none_class_and_bad_probabilities(tmp_path, tiny_set, capsys):
    """Options that exclude each other, or are no probability, stop with a usage error before any work."""
    from assistant.cli import main

    base = ["train", "relnet", "--data", str(tiny_set), "--out", str(tmp_path / "run"), "--steps", "1", "--quiet"]
    assert main(base + ["--graded", "--none-class"]) == 2
    assert "--graded and --none-class exclude each other" in capsys.readouterr().err
    assert main(base + ["--object-recolour", "1.5"]) == 2
    assert "--object-recolour 1.5" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_a_damaged_teacher_cache_file_is_made_again_and_named_when_read(tmp_path, tiny_set):
    """Truncated, foreign or NaN field files: resume makes them again; reading one names the file."""
    from assistant.errors import DatasetError
    from assistant.models.checkpoint import save_checkpoint
    from assistant.models.relnet import RelNet
    from assistant.training.teacher_cache import CacheRequest, TeacherCache, build_teacher_cache

    torch.manual_seed(0)
    model = RelNet(RelNetConfig(**MODEL)).eval()
    ckpt = tmp_path / "relnet.pt"
    save_checkpoint(ckpt, {"config": model.config.to_json(), "model": model.state_dict(), "step": 1})
    request = CacheRequest(data=tiny_set, checkpoint=ckpt, out=tmp_path / "cache", pairs_per_image=2, max_images=4,
                           threads=1)
    build_teacher_cache(request, progress=False)
    def pairs_in(path):
        with np.load(path) as data:
            return len(data["fields"])

    files = sorted((tmp_path / "cache" / "fields").glob("*.npz"), key=lambda p: (pairs_in(p) == 0, p.name))
    assert pairs_in(files[1]) > 0
    good = files[0].read_bytes()
    files[0].write_bytes(good[: len(good) // 2])  # torn by a kill
    with np.load(files[1]) as data:
        poisoned = data["fields"].astype(np.float32)
        poisoned[0, 0, 0, 0] = np.nan
        np.savez(files[1], fields=poisoned, references=data["references"], subjects=data["subjects"])
    files[2].write_bytes(b"")
    cache = TeacherCache(tmp_path / "cache")
    for path, reason in zip(files[:3], ("damaged", "non-finite", "damaged")):
        with pytest.raises(DatasetError, match=reason) as error:
            cache.field(path.stem, "x", "y")
        assert str(path) in str(error.value) and "cache teacher" in str(error.value)
    report = build_teacher_cache(request, progress=False)
    assert report["images_remade"] == 3 and report["images_resumed"] == 1
    assert files[0].read_bytes() == good  # made again, the same bytes
    assert len(TeacherCache(tmp_path / "cache").entries()) > 0


LEGACY_TRAIN = {"data": None, "out": None, "val": None, "variant": "full", "width": 64, "height": 48, "base_width": 8,
                "steps": 6, "batch": 8, "lr": 0.05, "momentum": 0.9, "weight_decay": 0.0001, "warmup": 0,
                "checkpoint_every": 3, "log_every": 1, "keep": 3, "seed": 0, "threads": 1, "augment": True,
                "init": None, "none_class": False, "graded": False, "channel_shuffle": 0.0, "object_recolour": 0.0,
                "val_limit": None, "max_images": None, "backbone": "resnet18", "optimizer": "sgd",
                "pretrained_lr_scale": 1.0, "device": "cpu"}
"""The "train" entry of a checkpoint written before the training loop was shared, as it was stored."""


@pytest.mark.slow
def test_a_checkpoint_laid_out_as_earlier_runs_wrote_it_resumes_evaluates_and_exports(tmp_path, tiny_set, pairs, cli):
    """A `torch.save`d dict of format, config, model, step, train, optimizer, scheduler, rng and metrics (the
    RelNet checkpoint format runs in progress hold) resumes to the end of its schedule, then `eval relnet` and
    `export relnet` read it; the resumed run writes the same keys."""
    import random

    out = tmp_path / "old"
    out.mkdir()
    train = LEGACY_TRAIN | {"data": str(tiny_set), "out": str(out)}
    torch.manual_seed(0)
    model = RelNet(RelNetConfig(**MODEL))
    optimizer = torch.optim.SGD([{"params": list(model.parameters()), "lr": 0.05}], lr=0.05, momentum=0.9,
                                weight_decay=1e-4)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, 0, 6))
    for _ in range(3):
        x, y = pairs.batch(range(8))
        optimizer.zero_grad()
        torch.nn.functional.cross_entropy(model(x), y).backward()
        optimizer.step()
        scheduler.step()
    payload = {"format": "assistant-relnet-checkpoint/1", "config": model.config.to_json(),
               "model": model.state_dict(), "step": 3, "train": train, "optimizer": optimizer.state_dict(),
               "scheduler": scheduler.state_dict(),
               "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()},
               "metrics": []}
    torch.save(payload, out / "last.pt")
    result = train_relnet(TrainConfig(**train), resume=True, progress=False, pairs=pairs)
    assert result.step == 6 and np.isfinite(result.last_loss)
    written = torch.load(out / "last.pt", weights_only=False)
    assert set(written) == set(payload) and written["train"] == train
    assert cli("eval", "relnet", "--data", tiny_set, "--relnet-weights", out / "last.pt", "--json").returncode == 0
    exported = tmp_path / "relnet.pt"
    assert cli("export", "relnet", "--checkpoint", out / "last.pt", "--out-file", exported).returncode == 0
    assert load_relnet(exported)[1]["step"] == 6
