"""The training configs own their defaults and checks; `train relnet` / `train spatial` flags are made from them."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from assistant.cli import build_parser
from assistant.cli.config_options import config_from_args
from assistant.errors import UsageError
from assistant.training.configs import SpatialTrainConfig, TrainConfig

COMMANDS = [
    (TrainConfig, ["train", "relnet"], {"data": "d", "out": "o"}),
    (SpatialTrainConfig, ["train", "spatial"], {"data": "d", "cache": "c", "out": "o"}),
]


def _parser_of(words: list[str]) -> argparse.ArgumentParser:
    parser = build_parser()
    for word in words:
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[word]
    return parser


def _argv(required: dict[str, str]) -> list[str]:
    return [token for name, value in required.items() for token in (f"--{name}", value)]


@pytest.mark.parametrize("config_class, words, required", COMMANDS)
def test_the_flags_defaults_are_the_configs(config_class, words, required):
    """Parsing only the required flags gives the config's own defaults, field for field."""
    args = build_parser().parse_args([*words, *_argv(required)])
    assert config_from_args(config_class, args) == config_class(**required)


@pytest.mark.parametrize("config_class, words, required", COMMANDS)
def test_every_option_field_is_a_flag_with_its_default_in_the_help(config_class, words, required):
    """Each field marked for the command line has a flag whose help names the config's default."""
    parser = _parser_of(words)
    for f in dataclasses.fields(config_class):
        option = f.metadata.get("option")
        if option is None:
            continue
        flag = option.flag or f"--{f.name.replace('_', '-')}"
        action = next(a for a in parser._actions if flag in a.option_strings)
        if f.default not in (None, True, False, dataclasses.MISSING) and not option.joins:
            assert f"(default {f.default:g})" in action.help if isinstance(f.default, float) \
                else f"(default {f.default})" in action.help, flag


def test_size_switches_and_old_names_reach_the_config():
    """--size WxH sets width and height, --no-augment and --graded switch, --max-images still means --limit."""
    args = build_parser().parse_args(["train", "relnet", "--data", "d/", "--out", "o", "--size", "64x48",
                                      "--no-augment", "--graded", "--max-images", "9", "--channel-shuffle", "0.5"])
    config = config_from_args(TrainConfig, args)
    assert (config.width, config.height, config.augment, config.graded) == (64, 48, False, True)
    assert config.max_images == 9 and config.channel_shuffle == 0.5
    assert config.data == "d"  # a path: `d/` and `d` are the same run on resume


@pytest.mark.parametrize("config_class, changes, message", [
    (TrainConfig, {"steps": 0}, "--steps must be positive"),
    (TrainConfig, {"batch": -1}, "--batch must be positive"),
    (TrainConfig, {"width": 30, "height": 20}, "--size 30x20: width and height must be positive multiples of 8"),
    (TrainConfig, {"base_width": 4}, "--base-width 4: use 8 or more channels"),
    (TrainConfig, {"graded": True, "none_class": True}, "--graded and --none-class exclude each other"),
    (TrainConfig, {"object_recolour": 1.5}, "--object-recolour 1.5: a probability must lie in [0, 1]"),
    (TrainConfig, {"optimizer": "adam"}, "--optimizer 'adam': choose one of sgd, adamw"),
    (TrainConfig, {"pretrained_lr_scale": 0.0}, "--pretrained-lr-scale 0.0"),
    (TrainConfig, {"device": "tpu"}, "--device 'tpu'"),
    (SpatialTrainConfig, {"loss": "l1"}, "--loss 'l1': choose one of sampled, dense"),
    (SpatialTrainConfig, {"uniform_mix": 2.0}, "--uniform-mix 2.0"),
    (SpatialTrainConfig, {"val": "v"}, "--val and --val-cache go together"),
])
def test_a_config_checks_itself(config_class, changes, message):
    """Built from Python, not only from the command line, a bad config is a UsageError naming the flag."""
    required = {"data": "d", "out": "o"} | ({"cache": "c"} if config_class is SpatialTrainConfig else {})
    with pytest.raises(UsageError, match=message.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(")):
        config_class(**required, **changes)


def test_a_refused_config_is_one_line_and_nothing_is_written(cli, tmp_path):
    """From the command line the config's own check is the message, exit 2, before any folder is made."""
    done = cli("train", "spatial", "--data", tmp_path / "d", "--cache", tmp_path / "c", "--out", tmp_path / "o",
               "--val", tmp_path / "d")
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "assistant: error: --val and --val-cache go together: give both or neither"]
    assert not (tmp_path / "o").exists()
