"""Few-shot BC demo datasets: features, only successful demos, resuming without duplicates, one clear error."""

import json

import numpy as np
import pytest

from data_tools import bc_demos
from data_tools.bc_demos import BCDemosConfig, BCDemosError, make_task_demos
from data_tools.schema import read_dataset_meta, read_episode_records
from ucmr_policy.constants import (
    ACTION_KEY,
    CONTINUOUS_ACTION_NAMES,
    FPS,
    IMAGE_KEY,
    METAWORLD_ACTION_NAMES,
    METAWORLD_FPS,
    METAWORLD_ROBOT_TYPE,
    METAWORLD_STATE_NAMES,
    STATE_KEY,
    STATE_NAMES,
)
from ucmr_policy.fewshot.metaworld_env import metaworld_installed

needs_metaworld = pytest.mark.skipif(
    not metaworld_installed(), reason="metaworld is not installed (make venv installs it with --no-deps)"
)
BUTTON = "button-press-topdown-v3"
# At horizon 64 the expert presses the button in time for seeds 1 and 3 (steps 62 and 59), not for
# seeds 0 and 2 (72 and 67): two demos take four attempts, two of which fail.
SHORT_HORIZON = 64


def config(root, **overrides) -> BCDemosConfig:
    base = dict(root=str(root), image_size=32, video=False, progress=False)
    return BCDemosConfig(**{**base, **overrides})


def metadata(root):
    from lerobot.datasets import LeRobotDatasetMetadata

    return LeRobotDatasetMetadata(f"local/{root.name}", root=root)


@pytest.fixture(scope="module")
def button_demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("bc")
    cfg = config(root, tasks=[BUTTON], demos=2, horizon=SHORT_HORIZON)
    summary = make_task_demos(cfg, BUTTON)
    return cfg, summary, root / BUTTON


@needs_metaworld
def test_a_metaworld_dataset_has_the_bc_features_and_the_instruction(button_demos):
    from lerobot.datasets import LeRobotDataset

    _, summary, root = button_demos
    meta = metadata(root)
    assert meta.fps == METAWORLD_FPS and meta.robot_type == METAWORLD_ROBOT_TYPE
    assert meta.features[IMAGE_KEY]["shape"] == (32, 32, 3) and meta.features[IMAGE_KEY]["dtype"] == "image"
    assert meta.features[STATE_KEY]["names"] == list(METAWORLD_STATE_NAMES)
    assert meta.features[ACTION_KEY]["names"] == list(METAWORLD_ACTION_NAMES)
    assert meta.total_episodes == 2 and meta.total_frames == 2 * SHORT_HORIZON
    ds = LeRobotDataset(f"local/{root.name}", root=root)
    item = ds[SHORT_HORIZON + 5]
    assert item["task"] == "press the button from the top" == summary["instruction"]
    assert int(item["episode_index"]) == 1
    assert tuple(item[STATE_KEY].shape) == (4,) and tuple(item[ACTION_KEY].shape) == (4,)
    assert tuple(item[IMAGE_KEY].shape) == (3, 32, 32)
    assert float(item[ACTION_KEY].abs().sum()) > 0  # the expert's actions, not placeholders


@needs_metaworld
def test_only_successful_demos_are_kept_in_attempt_order(button_demos):
    cfg, summary, root = button_demos
    records = read_episode_records(root)
    assert [r.key for r in records] == ["demo/00001", "demo/00003"]
    assert [r.seed for r in records] == [cfg.seed + 1, cfg.seed + 3]
    assert all(r.success for r in records) and [r.episode_index for r in records] == [0, 1]
    assert all(r.extra["first_success_step"] <= SHORT_HORIZON for r in records)
    assert summary["attempts"] == 4 and summary["failed_attempts"] == 2 and summary["demos"] == 2
    meta = read_dataset_meta(root)
    assert meta["kind"] == "bc_demos" and meta["attempts"] == 4 and meta["instruction"] == summary["instruction"]


@needs_metaworld
def test_rerunning_continues_and_never_redoes_an_attempt(button_demos, monkeypatch):
    cfg, _, root = button_demos
    seeds = []
    attempt = bc_demos.MetaWorldDemos.attempt

    def spy(self, seed):
        seeds.append(seed)
        return attempt(self, seed)

    monkeypatch.setattr(bc_demos.MetaWorldDemos, "attempt", spy)
    written = {f: f.stat().st_mtime_ns for f in root.rglob("*") if f.is_file()}
    again = make_task_demos(cfg, BUTTON)  # the same command: nothing to do, and nothing written
    assert seeds == [] and again["new_demos"] == 0 and metadata(root).total_episodes == 2
    assert {f: f.stat().st_mtime_ns for f in root.rglob("*") if f.is_file()} == written
    more = make_task_demos(config(cfg.root, tasks=[BUTTON], demos=3, horizon=SHORT_HORIZON), BUTTON)
    assert min(seeds) == cfg.seed + 4  # attempts 0 and 2 are known failures: not simulated again
    keys = [r.key for r in read_episode_records(root)]
    assert len(keys) == len(set(keys)) == 3 == metadata(root).total_episodes == more["demos"]
    with pytest.raises(BCDemosError, match="other settings"):
        make_task_demos(config(cfg.root, tasks=[BUTTON], demos=3, horizon=SHORT_HORIZON + 1), BUTTON)


@needs_metaworld
def test_an_interrupted_run_resumes_from_its_journal_without_duplicates(tmp_path, monkeypatch):
    task = "drawer-open-v3"
    cfg = config(tmp_path, tasks=[task], demos=2, horizon=95)
    passes = []

    def interrupt(name):
        passes.append(name)
        if name == "bc_journaled" and len(passes) == 2:
            raise KeyboardInterrupt  # killed after journaling two demos, before any write session

    monkeypatch.setattr(bc_demos, "crash_point", interrupt)
    with pytest.raises(KeyboardInterrupt):
        make_task_demos(cfg, task)
    assert not (tmp_path / task).exists() and len(list((tmp_path / f"{task}.journal").glob("*.npz"))) == 2
    monkeypatch.setattr(bc_demos.MetaWorldDemos, "attempt", lambda self, seed: pytest.fail("re-simulated a demo"))
    summary = make_task_demos(cfg, task)
    assert summary["demos"] == 2 and summary["new_demos"] == 0
    assert [r.key for r in read_episode_records(tmp_path / task)] == ["demo/00000", "demo/00001"]
    assert metadata(tmp_path / task).total_episodes == 2 and not (tmp_path / f"{task}.journal").exists()


@needs_metaworld
def test_demos_that_cannot_be_produced_are_one_error_and_the_successes_stay(tmp_path):
    with pytest.raises(BCDemosError, match=r"only 1 of 2 demos of button-press-topdown-v3 succeeded in 2 attempts"):
        make_task_demos(config(tmp_path, tasks=[BUTTON], demos=2, max_attempts=2, horizon=SHORT_HORIZON), BUTTON)
    assert [r.key for r in read_episode_records(tmp_path / BUTTON)] == ["demo/00001"]


def test_bad_input_is_named_in_one_error(capsys):
    with pytest.raises(BCDemosError) as err:
        BCDemosConfig(tasks=["drawer-opn-v3", "water"], demos=0, camera="ceiling", image_size=8)
    message = str(err.value)
    for part in ("drawer-opn-v3", "drawer-open-v3", "demos", "ceiling", "image_size"):
        assert part in message
    with pytest.raises(BCDemosError, match="max_attempts is 3"):
        BCDemosConfig(demos=5, max_attempts=3)
    assert bc_demos.main(["--tasks", "[pour-tea]", "--progress", "false"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert error[0].startswith("error:") and "pour-tea" in error[0] and len(error) == 1


def test_pour_demos_come_from_the_collect_driver_with_robot_actions(tmp_path):
    summary = make_task_demos(config(tmp_path, tasks=["water"], demos=1), "water")
    root = tmp_path / "water"
    meta = metadata(root)
    assert meta.fps == FPS and meta.total_episodes == 1 and summary["instruction"] == "pour water into the cup"
    assert meta.features[STATE_KEY]["names"] == list(STATE_NAMES)
    assert meta.features[ACTION_KEY]["names"] == list(CONTINUOUS_ACTION_NAMES)
    (record,) = read_episode_records(root)
    assert record.success and record.source == "pour" and record.performer == "robot"
    import pyarrow.parquet as pq

    table = pq.read_table(next((root / "data").rglob("*.parquet")), columns=[ACTION_KEY, STATE_KEY])
    actions = np.stack(table.column(ACTION_KEY).to_numpy(zero_copy_only=False))
    assert actions.shape == (record.length, 4) and np.abs(actions).sum() > 1.0  # the pourer's actions
    assert json.loads((root / "meta" / "ucmr_dataset.json").read_text())["settings"]["source"] == "pour"
