"""`PouringEnv`'s class docstring documents the env as gymnasium's are; these tests hold it to the code.

Each table or list in the docstring is read back and compared with what the env builds: the action
space per mode, the observation keys and spaces, the info keys, the reset options, the constructor's
arguments (name, type, default) and every constant or config field it names.
"""

from __future__ import annotations

import ast
import inspect
import math
import re

import numpy as np
import pytest
from gymnasium import spaces

from ucmr_policy import constants
from ucmr_policy.envs import pouring_env, specs, variation
from ucmr_policy.envs.pouring_env import RESET_OPTIONS, PouringConfig, PouringEnv
from ucmr_policy.envs.specs import TaskSpec

DOC = inspect.getdoc(PouringEnv)
GYMNASIUM_SECTIONS = (
    "Description",
    "Action Space",
    "Observation Space",
    "Rewards",
    "Starting State",
    "Episode End",
    "Arguments",
    "Version History",
)
# What a Space or default cell may name: the constants, gymnasium's spaces and numpy's dtypes.
NAMESPACE = {
    **vars(constants),
    "Box": spaces.Box,
    "Discrete": spaces.Discrete,
    "float32": np.float32,
    "uint8": np.uint8,
    "pi": math.pi,
}


def section(name: str, doc: str = DOC) -> str:
    match = re.search(rf"^## {re.escape(name)}\n(.*?)(?=^## |\Z)", doc, re.S | re.M)
    assert match, f"no '## {name}' section"
    return match.group(1)


def table(text: str, first_header: str) -> list[list[str]]:
    """The rows (cells stripped) of the markdown table whose first header cell is `first_header`."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if re.match(rf"\|\s*{re.escape(first_header)}\s*\|", line))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows


def code(cell: str) -> str:
    """The text of a cell's first backticked span."""
    match = re.search(r"`([^`]+)`", cell)
    assert match, f"no code in {cell!r}"
    return match.group(1)


def key(cell: str) -> str:
    return code(cell).strip('"')


def env(**kwargs) -> PouringEnv:
    return PouringEnv(observe_pixels=False, **kwargs)


def test_sections_in_gymnasium_order():
    headings = tuple(re.findall(r"^## (.+)$", DOC, re.M))
    assert headings == GYMNASIUM_SECTIONS


def test_action_spaces_and_horizons_per_mode():
    rows = table(section("Action Space"), "`action_mode`")
    assert [key(r[0]) for r in rows] == list(constants.ACTION_MODES)
    for mode_cell, space_cell, _, horizon_cell in rows:
        e = env(action_mode=key(mode_cell))
        assert e.action_space == eval(code(space_cell), NAMESPACE), mode_cell
        assert e.max_episode_steps == eval(code(horizon_cell), NAMESPACE), mode_cell


def test_macro_actions_in_index_order():
    rows = table(section("Action Space"), "Index")
    assert [int(r[0]) for r in rows] == list(range(constants.N_MACRO_ACTIONS))
    assert tuple(code(r[1]) for r in rows) == constants.MACRO_ACTIONS


@pytest.mark.parametrize("image_size, sample_rate", [(None, None), (32, 16_000)])
def test_observation_keys_and_spaces(image_size, sample_rate):
    kwargs = {k: v for k, v in (("image_size", image_size), ("sample_rate", sample_rate)) if v is not None}
    e = env(**kwargs)
    rows = table(section("Observation Space"), "Key")
    assert sorted(key(r[0]) for r in rows) == sorted(e.observation_space.spaces)
    names = {**NAMESPACE, "image_size": e.image_size, "sample_rate": e.sample_rate}
    for key_cell, space_cell, _ in rows:
        assert e.observation_space[key(key_cell)] == eval(code(space_cell), names), key_cell
    obs, _ = e.reset(seed=0)
    for k, value in obs.items():
        assert value in e.observation_space[k], k


def test_info_keys_of_reset_and_step():
    e = env()
    documented = {key(r[0]) for r in table(section("Observation Space").split("`info` holds", 1)[1], "Key")}
    _, info = e.reset(seed=0)
    assert documented == set(info)
    _, _, _, _, info = e.step(0)
    assert documented == set(info)


def test_reset_options():
    rows = table(section("Starting State"), "Option")
    assert tuple(key(r[0]) for r in rows) == RESET_OPTIONS


def test_arguments_match_the_signature():
    entries = re.findall(r"^\* `(\w+)` \(`([^`]+)`, default `([^`]+)`\)", section("Arguments"), re.M)
    params = [p for name, p in inspect.signature(PouringEnv.__init__).parameters.items() if name != "self"]
    assert [name for name, _, _ in entries] == [p.name for p in params]
    for (name, annotation, default), p in zip(entries, params):
        assert annotation == p.annotation, name  # a string: the module uses `from __future__ import annotations`
        assert eval(default, NAMESPACE) == p.default, name


def test_every_named_constant_and_field_exists():
    uppercase = set(re.findall(r"`([A-Z][A-Z0-9_]+)`", DOC))
    assert uppercase, "the docstring names its constants"
    for name in uppercase:
        assert any(hasattr(module, name) for module in (constants, pouring_env, specs, variation)), name
    for owner, attr in re.findall(r"`(PouringConfig|TaskSpec)\.(\w+)", DOC):
        assert hasattr({"PouringConfig": PouringConfig, "TaskSpec": TaskSpec}[owner], attr), f"{owner}.{attr}"
    for field in re.findall(r"`(\w+_(?:m|deg|offset|ml|fraction))`", DOC):
        assert hasattr(PouringConfig, field) or hasattr(TaskSpec, field), field


def test_values_written_beside_constants_are_theirs():
    pairs = re.findall(r"`([A-Z][A-Z0-9_]+)` \(= ([^)]+)\)", DOC)
    assert pairs, "the docstring writes some constants' values"
    for name, value in pairs:
        assert getattr(constants, name) == ast.literal_eval(value), name
