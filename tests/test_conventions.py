"""One spelling per concept across the commands: the RTA setting is off|pure|default|robust in
every command that takes --rta, and in every config that names it; where a command also takes
the RTA zoo's filters, it parses them with the one parser (jaxsat.rta.zoo.rta_setting)."""

from __future__ import annotations

import argparse

import pytest

from jaxsat.cli import evaluate, train, train_hl
from jaxsat.constants import RTA_SETTINGS
from jaxsat.rta import zoo
from jaxsat.training.config import ZOO_RTA_CHOICES


def _rta_actions(parser: argparse.ArgumentParser, where: str = "") -> dict:
    out = {}
    for action in parser._actions:
        if "--rta" in action.option_strings:
            out[where or parser.prog] = action
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.update(_rta_actions(sub, f"{parser.prog} {name}"))
    return out


def test_every_rta_option_is_spelled_off_pure_default_robust():
    found = {}
    for p in (evaluate.build_parser(), train.build_parser(), train_hl.build_parser()):
        found.update(_rta_actions(p))
    assert len(found) >= 5, found  # run, scenario, sweep, inspection, task, train, train hl
    zoo_taking, extra = [], {}
    for where, action in found.items():
        if action.choices is not None:  # the paper's settings, then (train.py) zoo names
            choices = tuple(action.choices)
            assert choices[: len(RTA_SETTINGS)] == RTA_SETTINGS, where
            if choices != RTA_SETTINGS:
                extra[where] = choices[len(RTA_SETTINGS) :]
            continue
        for value in (*RTA_SETTINGS, *zoo.names()):  # the settings and every zoo name
            assert action.type(value) == value, where
        with pytest.raises(argparse.ArgumentTypeError, match="off, a preset"):
            action.type("none")
        zoo_taking.append(where)
    assert {"evaluate.py run", "evaluate.py scenario", "evaluate.py task"} <= set(zoo_taking)
    # train.py --rta takes the zoo filters a docking plant can train with, by their zoo names
    assert extra == {"train.py": ZOO_RTA_CHOICES}, extra
    assert set(ZOO_RTA_CHOICES) <= set(zoo.names())


def test_configs_take_the_same_spelling():
    from jaxsat.training.config import PPOConfig
    from jaxsat.training.hl_ppo import HLConfig

    for value in RTA_SETTINGS:
        assert HLConfig(rta=value).rta == value
        assert PPOConfig(rta=value).rta == value
    for bad in ("none", "false", "OFF"):
        with pytest.raises(ValueError, match="off, pure, default, robust"):
            HLConfig(rta=bad)
        with pytest.raises(ValueError, match="off, pure, default, robust"):
            PPOConfig(rta=bad)
