"""One spelling per concept across the commands: the RTA setting is off|pure|default|robust in
every command that takes --rta, and in every config that names it."""

from __future__ import annotations

import argparse

import pytest

from jaxsat.cli import evaluate, train, train_hl
from jaxsat.constants import RTA_SETTINGS
from jaxsat.training.config import ZOO_RTA_CHOICES


def _rta_choices(parser: argparse.ArgumentParser, where: str = "") -> dict:
    out = {}
    for action in parser._actions:
        if "--rta" in action.option_strings:
            out[where or parser.prog] = tuple(action.choices)
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.update(_rta_choices(sub, f"{parser.prog} {name}"))
    return out


def test_every_rta_option_is_spelled_off_pure_default_robust():
    found = {}
    for p in (evaluate.build_parser(), train.build_parser(), train_hl.build_parser()):
        found.update(_rta_choices(p))
    assert len(found) >= 5, found  # run, scenario, sweep, inspection, train, train hl
    assert all(c[: len(RTA_SETTINGS)] == RTA_SETTINGS for c in found.values()), found
    # train.py --rta also takes the zoo filters (the non-waypoint tasks), by their zoo names
    extra = {k: c[len(RTA_SETTINGS) :] for k, c in found.items() if c != RTA_SETTINGS}
    assert extra == {"train.py": ZOO_RTA_CHOICES}, extra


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
