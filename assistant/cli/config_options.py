"""Command-line flags made from a config dataclass: the config holds the defaults and the help, once.

Each field whose metadata carries an `Option` (`assistant.training.configs.option`) becomes a
flag: `--field-name` (or the option's `flag`), typed from the field's default, with the default
named in the help. A bool field that defaults to True is switched off by its flag
(`--no-augment`); one that defaults to False is switched on (`--graded`). `config_from_args`
builds the config back from the parsed arguments, so its `__post_init__` checks what the user
gave (one place for the checks too).

    add_config_arguments(parser, TrainConfig)
    config = config_from_args(TrainConfig, parser.parse_args(argv))
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from assistant.cli.options import renamed


def _options(config_class: type) -> list[tuple[dataclasses.Field, Any]]:
    return [(f, f.metadata["option"]) for f in dataclasses.fields(config_class) if "option" in f.metadata]


def _default(f: dataclasses.Field) -> Any:
    return None if f.default is dataclasses.MISSING else f.default


def _flag(f: dataclasses.Field, option: Any) -> str:
    return option.flag or f"--{f.name.replace('_', '-')}"


def _dest(f: dataclasses.Field, option: Any) -> str:
    """Where argparse stores the flag: the flag's own name (`--limit`: limit), a switch's field (`--no-augment`:
    augment)."""
    return f.name if isinstance(_default(f), bool) else _flag(f, option).lstrip("-").replace("-", "_")


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected WxH, e.g. 128x96") from None
    return width, height


def add_config_arguments(parser: argparse.ArgumentParser, config_class: type) -> None:
    """One flag per `Option` field of `config_class`, in field order, defaults from the dataclass."""
    defaults = {f.name: _default(f) for f in dataclasses.fields(config_class)}
    for f, option in _options(config_class):
        flag, default = _flag(f, option), defaults[f.name]
        kwargs: dict[str, Any] = {"dest": _dest(f, option), "help": option.help}
        if option.joins:
            kwargs |= {"type": _size, "metavar": option.metavar or "WxH", "default": (default, defaults[option.joins])}
            kwargs["help"] += f" (default {default}x{defaults[option.joins]})"
        elif isinstance(default, bool):
            kwargs |= {"action": "store_false" if default else "store_true", "default": default}
        else:
            kind = Path if option.path else str if option.choices else type(default) if default is not None else int
            kwargs |= {"type": kind, "default": default, "required": option.required}
            if option.choices:
                kwargs["choices"] = option.choices
            if option.metavar:
                kwargs["metavar"] = option.metavar
            if default is not None:
                kwargs["help"] += f" (default {default:g})" if isinstance(default, float) else f" (default {default})"
        action = parser.add_argument(flag, **kwargs)
        if option.old:
            renamed(parser, option.old, action)


def config_from_args(config_class: type, args: argparse.Namespace) -> Any:
    """The config the parsed flags describe (paths as strings; `--size` into its two fields); its checks run."""
    values: dict[str, Any] = {}
    for f, option in _options(config_class):
        value = getattr(args, _dest(f, option))
        if option.joins:
            values[f.name], values[option.joins] = value
        else:
            values[f.name] = str(value) if option.path and value is not None else value
    return config_class(**values)
