"""The command line's options come from the config dataclasses they set, and a command imports only its own module."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from study.cli import COMMANDS, build_parser
from study.cli.options import add_options, attribute_docs, config_from
from study.experiment.dataset import DatasetConfig
from study.experiment.population import PopulationConfig


def test_an_option_takes_its_fields_type_default_and_documentation() -> None:
    parser = argparse.ArgumentParser()
    add_options(parser, DatasetConfig, ["shards", ("--stride", "stride_s"), "coach"])
    assert config_from(DatasetConfig, parser.parse_args([])) == DatasetConfig()
    cfg = config_from(DatasetConfig, parser.parse_args(["--stride", "0.5", "--shards", "3"]))
    assert cfg == DatasetConfig(stride_s=0.5, shards=3)
    text = parser.format_help()
    assert "interval between window anchors (default 1.0)" in text
    assert "none (non-interactive data) or oracle" in text  # the docstring's markup goes
    with pytest.raises(SystemExit):
        parser.parse_args(["--shards", "three"])


def test_attribute_docs_read_shared_and_continued_lines() -> None:
    docs = attribute_docs(PopulationConfig)
    assert docs["skill_low"] == docs["skill_high"] == "the range of skills sampled (0 novice, " \
                                                      "1 intermediate)."
    assert set(docs) == {f for f in PopulationConfig.__dataclass_fields__}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_configures_and_has_help(command: str) -> None:
    parser = build_parser(command)
    with pytest.raises(SystemExit) as done:
        parser.parse_args([command, "--help"])
    assert done.value.code == 0


def test_a_command_imports_only_its_own_module() -> None:
    code = ("import sys; from study.cli import build_parser; build_parser('view'); "
            "print(sorted(m for m in sys.modules if m.startswith('study.cli.')), "
            "[m for m in ('torch', 'viser', 'casadi', 'mujoco') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip() == "['study.cli.options', 'study.cli.view'] []"
