"""Data tools: schema round trip, crash-safe resume, labeler, converter, merge, Hub, inspect.

Small on purpose (32 px frames, few short episodes) so the file runs in about a minute on 2 cores.
No test touches the network (conftest sets HF_HUB_OFFLINE=1; the push test mocks the Hub client).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from data_tools import quiet_third_party
from data_tools.collect import PAPER_DEMOS, CollectConfig, collect_task, demo_outcome, make_plan, run_episode
from data_tools.schema import SchemaError, make_features, read_dataset_meta, read_episode_records
from ucmr_policy.constants import (
    ACTION_KEY,
    AUDIO_KEY,
    DEFAULT_SAMPLE_RATE,
    FORMANTS_KEY,
    FPS,
    GT_LABEL_KEY,
    IMAGE_KEY,
    LABEL_KEY,
    LABELER_FILE,
    MASK_KEY,
    PERFORMER_KEY,
    RESONANCE_KEY,
    STATE_KEY,
)

REPO = Path(__file__).resolve().parents[1]
SMALL = dict(image_size=32, explore_steps=12, aux_steps=8, progress=False)
quiet_third_party()
# LeRobot re-enables datasets' progress bars after loading; quiet_third_party() keeps them off.
pytestmark = pytest.mark.filterwarnings("ignore:Cannot enable progress bars")


def small_config(root: Path, **kw) -> CollectConfig:
    return CollectConfig(root=str(root), **{**SMALL, **kw})


@pytest.fixture(scope="module")
def water(tmp_path_factory) -> Path:
    """A finished water dataset (video): spill, success and overpour demos, exploration, both aux."""
    root = tmp_path_factory.mktemp("collect")
    report = collect_task(small_config(root, demos=3, explore_episodes=1, aux_episodes=1, flush_every=2), "water")
    return Path(report["root"])


def _env(task: str, pixels: bool = True, size: int = 32):
    import ucmr_policy  # noqa: F401
    from ucmr_policy.envs.pouring_env import PouringEnv

    return PouringEnv(
        task=task,
        performer="human",
        image_size=size,
        action_mode="continuous",
        max_episode_steps=300,
        observe_pixels=pixels,
    )


# ---------------------------------------------------------------------------------------------- plan
def test_plan_is_stable_and_follows_the_paper():
    cfg = CollectConfig()
    plan = make_plan(cfg, "water")
    demos = [s for s in plan if s.kind == "demo"]
    assert len(demos) == PAPER_DEMOS["water"] == 100
    assert sum(s.outcome == "success" for s in demos) == 50  # §4.1.4: 50 successful, 50 failed
    assert {s.outcome for s in demos[:4]} == {"success", "spill", "overpour"}  # interleaved, not blocked
    assert sum(s.steps for s in plan if s.kind == "explore") == 1000  # §4.1.4: 1,000 exploration images
    assert len(make_plan(cfg, "quantitative")) - len(make_plan(cfg, "water")) == 30 - 100
    assert make_plan(cfg, "water") == plan  # same config, same keys and seeds
    assert len({s.key for s in plan}) == len(plan) and len({s.seed for s in plan}) == len(plan)
    assert [demo_outcome(k, 1.0, ["spill"]) for k in range(3)] == ["success"] * 3


def test_presets_parse_and_unknown_keys_fail(tmp_path):
    from data_tools.cli import ConfigError, parse_config

    paper = parse_config(CollectConfig, ["--config_path", str(REPO / "recipes/configs/data_paper.yaml")])
    assert paper.demos is None and paper.explore_episodes * paper.explore_steps == 1000
    cpu = parse_config(CollectConfig, ["--config_path", str(REPO / "recipes/configs/data_cpu.yaml")])
    assert cpu.tasks == ["water", "quantitative", "sand"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("demos: 2\nnot_a_key: 1\n")
    with pytest.raises(ConfigError, match="not_a_key"):
        parse_config(CollectConfig, ["--config_path", str(bad)])
    with pytest.raises(ConfigError, match="unrecognized"):
        parse_config(CollectConfig, ["--bogus", "1"])
    with pytest.raises(ConfigError, match="tasks must be"):
        parse_config(CollectConfig, ["--tasks", "[juice]"])


# ---------------------------------------------------------------------------------------------- round trip
def test_round_trip_every_feature_through_lerobot(water):
    """What the collector simulated is what LeRobotDataset returns, feature by feature."""
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/water", root=water)
    records = read_episode_records(water)
    assert ds.num_episodes == len(records) == 6
    assert [r.kind for r in records] == ["demo"] * 3 + ["explore", "aux", "aux"]
    assert {r.outcome for r in records if r.kind == "demo"} == {"success", "spill", "overpour"}
    features = make_features(32, DEFAULT_SAMPLE_RATE)
    assert set(features) <= set(ds.features) and ds.features[AUDIO_KEY]["info"]["sample_rate"] == DEFAULT_SAMPLE_RATE

    cfg = small_config(water.parent, demos=3, explore_episodes=1, aux_episodes=1)
    specs = {s.key: s for s in make_plan(cfg, "water")}
    env = _env("water")
    for rec in (records[1], records[3], records[4]):  # a demo, the robot exploration, human waving
        arrays, _ = run_episode(env, specs[rec.key])  # re-simulate: same seed, same episode
        start = int(ds.meta.episodes[rec.episode_index]["dataset_from_index"])
        assert rec.length == len(arrays)
        for j in (0, len(arrays) // 2, len(arrays) - 1):
            item = ds[start + j]
            assert item["episode_index"].item() == rec.episode_index and item["frame_index"].item() == j
            np.testing.assert_array_equal(item[AUDIO_KEY].numpy(), arrays.audio[j])
            np.testing.assert_array_equal(item[FORMANTS_KEY].numpy(), arrays.formants[j])
            np.testing.assert_array_equal(item[RESONANCE_KEY].numpy(), arrays.resonance_hz[j])
            np.testing.assert_array_equal(item[STATE_KEY].numpy(), arrays.state[j])
            np.testing.assert_array_equal(item[ACTION_KEY].numpy(), arrays.action[j])
            assert item[MASK_KEY].item() == arrays.action_mask[j]
            assert item[PERFORMER_KEY].item() == arrays.performer[j]
            assert item[GT_LABEL_KEY].item() == arrays.gt_label[j]
            assert item[LABEL_KEY].item() in (0, 1, 2)
            assert item["task"] == arrays.task
            img = item[IMAGE_KEY].numpy().transpose(1, 2, 0) * 255  # AV1 video: lossy but close
            assert img.shape == (32, 32, 3) and np.abs(img - arrays.image[j]).mean() < 12
        human = rec.performer == "human"
        assert np.all(arrays.action_mask == (0.0 if human else 1.0))
        assert (not np.any(arrays.action)) == human  # humans carry no actions, the robot does
    assert np.all(np.isfinite(arrays.formants))


def _episode_windows(root: Path, key: str) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per episode, (its audio windows, column `key`) in frame order, as stored."""
    from data_tools.dataset import read_columns

    cols = read_columns(root, ["episode_index", "frame_index", AUDIO_KEY, key])
    out = {}
    for ep in np.unique(cols["episode_index"]):
        sel = np.flatnonzero(cols["episode_index"] == ep)
        order = sel[np.argsort(cols["frame_index"][sel])]
        out[int(ep)] = (cols[AUDIO_KEY][order], cols[key][order])
    return out


def test_a_collected_dataset_stores_the_listeners_resonance_of_its_own_sound(water):
    """`observation.resonance_hz` is float32 (1,) per frame and, per episode, what the listener hears in
    the stored windows (those of the recording chain's output); a demo's pour into the cup is heard."""
    from lerobot.datasets import LeRobotDatasetMetadata

    from ucmr_policy.audio.listener import resonance_hz_feature

    spec = LeRobotDatasetMetadata("local/water", root=water).features[RESONANCE_KEY]
    assert spec["dtype"] == "float32" and tuple(spec["shape"]) == (1,) and spec["names"] == ["resonance_hz"]
    per_episode = _episode_windows(water, RESONANCE_KEY)
    records = {r.episode_index: r for r in read_episode_records(water)}
    for windows, resonance in per_episode.values():  # parquet keeps a (1,) feature as a scalar column
        assert resonance.dtype == np.float32 and resonance.shape == (len(windows),)
        np.testing.assert_array_equal(resonance[:, None], resonance_hz_feature(windows, DEFAULT_SAMPLE_RATE))
    demos = [ep for ep, r in records.items() if r.kind == "demo"]
    assert all(np.any(per_episode[ep][1] > 0) for ep in demos)  # a pour into the cup is heard


def test_a_dataset_written_before_the_resonance_feature_gives_one_error_saying_what_to_do(water, tmp_path):
    import shutil

    from data_tools.dataset import validate_dataset
    from data_tools.inspect_dataset import InspectConfig, inspect

    old = tmp_path / "old"
    shutil.copytree(water, old)
    info = json.loads((old / "meta/info.json").read_text())
    del info["features"][RESONANCE_KEY]
    (old / "meta/info.json").write_text(json.dumps(info))
    for read in (lambda: validate_dataset(old), lambda: inspect(InspectConfig(root=str(old), out=str(tmp_path / "x")))):
        with pytest.raises(SchemaError, match=f"{RESONANCE_KEY}.*ucmr-collect.*ucmr-convert") as err:
            read()
        assert str(err.value).count(RESONANCE_KEY) == 1  # one problem, not a list of everything
    assert not (tmp_path / "x").exists()


def test_png_storage_is_exact_and_a_saved_labeler_can_be_applied(water, tmp_path):
    from lerobot.datasets import LeRobotDataset

    report = collect_task(
        small_config(tmp_path, kinds=["aux"], aux_episodes=1, video=False, labeler_path=str(water / LABELER_FILE)),
        "water",
    )
    ds = LeRobotDataset("local/aux", root=report["root"])
    assert ds.features[IMAGE_KEY]["dtype"] == "image" and not (Path(report["root"]) / "videos").exists()
    spec = make_plan(small_config(tmp_path, kinds=["aux"], aux_episodes=1), "water")[0]
    arrays, _ = run_episode(_env("water"), spec)
    img = np.round(ds[3][IMAGE_KEY].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
    np.testing.assert_array_equal(img, arrays.image[3])
    assert read_dataset_meta(report["root"])["labeler"]["fitted_here"] is False


# ---------------------------------------------------------------------------------------------- resume
RESUME_PLAN = dict(kinds=["explore", "aux"], explore_episodes=3, explore_steps=10, aux_episodes=1, aux_steps=6)
RESUME_ARGS = "--kinds [explore,aux] --explore_episodes 3 --explore_steps 10 --aux_episodes 1 --aux_steps 6"


def _unreadable_parquet(folder: Path) -> list[Path]:
    import pyarrow.parquet as pq

    bad = []
    for path in sorted(folder.rglob("*.parquet")):
        try:
            pq.read_metadata(path)
        except Exception:
            bad.append(path)
    return bad


def test_resume_after_sigkill_loses_nothing_and_duplicates_nothing(water, tmp_path):
    from lerobot.datasets import LeRobotDataset

    from data_tools.dataset import read_columns

    labeler = str(water / LABELER_FILE)
    cmd = [sys.executable, "-m", "data_tools.collect", "--root", str(tmp_path / "run"), *RESUME_ARGS.split(),
           "--image_size", "32", "--video", "false", "--flush_every", "2", "--progress", "false",
           "--labeler_path", labeler]  # fmt: skip
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    # 1) SIGKILL inside a LeRobot write session, after save_episode but before finalize: LeRobot has
    #    already bumped meta/info.json, the parquet has no footer.
    first = subprocess.Popen(cmd, cwd=REPO, env={**env, "UCMR_KILL_AT": "flush_episode:3"},
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    # Meanwhile, the reference: the same plan, never interrupted (in this process).
    ref = collect_task(small_config(tmp_path / "ref", **RESUME_PLAN, video=False, labeler_path=labeler), "water")
    _, err = first.communicate()
    assert first.returncode == -9, err.decode()[-2000:]
    info = json.loads((tmp_path / "run/water/meta/info.json").read_text())
    assert info["total_episodes"] == 3  # claims an episode that was never committed ...
    assert _unreadable_parquet(tmp_path / "run/water/data")  # ... whose data file has no footer
    # 2) SIGKILL right after a commit, before the journal was cleaned (the duplicate trap); this run
    #    writes from a background writer process, which takes the collector down with it.
    r = subprocess.run([*cmd, "--background_write", "true"], cwd=REPO,
                       env={**env, "UCMR_KILL_AT": "flush_committed:1"}, capture_output=True)  # fmt: skip
    assert r.returncode == -9, r.stderr.decode()[-2000:]
    # 3) run again to the end (in this process: the same code path as rerunning the command).
    collect_task(small_config(tmp_path / "run", **RESUME_PLAN, video=False, labeler_path=labeler), "water")

    got, want = tmp_path / "run/water", Path(ref["root"])
    keys = [r.key for r in read_episode_records(got)]
    assert keys == [r.key for r in read_episode_records(want)]
    assert len(keys) == len(set(keys)) == 5
    cols = [AUDIO_KEY, FORMANTS_KEY, STATE_KEY, ACTION_KEY, GT_LABEL_KEY, LABEL_KEY, "episode_index", "frame_index"]
    a, b = read_columns(got, cols), read_columns(want, cols)
    for c in cols:
        np.testing.assert_array_equal(a[c], b[c])
    assert len(LeRobotDataset("local/run", root=got)) == len(a["index"])
    assert not (tmp_path / "run/water.journal").exists()  # finalized: the journal is gone
    assert read_dataset_meta(got)["state"] == "finalized" and not _unreadable_parquet(got)


# ---------------------------------------------------------------------------------------------- labeler
def test_labeler_accuracy_on_simulated_water(water):
    meta = read_dataset_meta(water)
    acc = meta["labeler"]["accuracy_vs_simulator"]
    assert acc["all"]["accuracy"] >= 0.95, acc["all"]
    assert set(meta["label_counts"]) == {"noise", "pour_in", "pour_out"} and min(meta["label_counts"].values()) > 0


@pytest.mark.parametrize("task", ["quantitative", "sand"])
def test_labeler_accuracy_on_other_tasks(task):
    """Fit on three successes and three spills (no ground truth used), score two more pairs against the simulator."""
    from ucmr_policy.audio.labeler import AudioLabeler, accuracy_table

    env = _env(task, pixels=False, size=16)
    plan = make_plan(CollectConfig(demos=10, kinds=["demo"], failure_outcomes=["spill"]), task)
    eps = [run_episode(env, s)[0] for s in plan]
    fit, held = eps[:6], eps[6:]  # the plan alternates spill, success

    def windows(part):
        audio = np.concatenate([e.audio for e in part])
        episode = np.concatenate([np.full(len(e.audio), i) for i, e in enumerate(part)])
        frame = np.concatenate([np.arange(len(e.audio)) for e in part])
        return audio, episode, frame

    labeler = AudioLabeler.fit_audio(*windows(fit), env.sample_rate)
    gt = np.concatenate([e.gt_label for e in held])
    assert accuracy_table(labeler.label_audio(*windows(held), env.sample_rate), gt)["accuracy"] >= 0.95


def test_labeler_refuses_single_class_and_wrong_sample_rate(water, tmp_path):
    from data_tools.dataset import read_columns
    from data_tools.finalize import read_tracks
    from ucmr_policy.audio.labeler import AudioLabeler, LabelerError

    tracks = read_tracks(water)
    cols = read_columns(water, [LABEL_KEY])
    with pytest.raises(LabelerError, match="single-class"):
        AudioLabeler.fit(tracks.select(cols[LABEL_KEY] == 0), DEFAULT_SAMPLE_RATE)
    labeler = AudioLabeler.load(water / LABELER_FILE)  # plain JSON, no pickle
    labeler.save(tmp_path / "l.json")
    again = AudioLabeler.load(tmp_path / "l.json")
    np.testing.assert_array_equal(again.predict(tracks), cols[LABEL_KEY])
    with pytest.raises(LabelerError, match="wrong sample rate"):
        labeler.check_sample_rate(16_000)


# ---------------------------------------------------------------------------------------------- converter
def _encode(
    path: Path, frames: np.ndarray, audio: np.ndarray | None, *, fps: int = 30, audio_rate: int = 44_100,
    codec: str = "libx264",
):  # fmt: skip
    """A phone-like recording: H.264 video at 30 fps (+ AAC mono at 44.1 kHz), encoded with PyAV."""
    import av
    from scipy.signal import resample_poly

    with av.open(str(path), "w") as c:
        v = c.add_stream(codec, rate=fps)
        v.width = v.height = frames.shape[1]
        v.pix_fmt = "yuv420p"
        a = None
        if audio is not None:
            a = c.add_stream("aac", rate=audio_rate)
            a.layout = "mono"
        for j in range(int(len(frames) / FPS * fps)):  # sim frames are at FPS
            for p in v.encode(av.VideoFrame.from_ndarray(frames[min(j * FPS // fps, len(frames) - 1)], format="rgb24")):
                c.mux(p)
        for p in v.encode():
            c.mux(p)
        if a is not None:
            x = resample_poly(audio, 147, 160).astype(np.float32)  # 48 kHz -> 44.1 kHz
            for i in range(0, len(x), 1024):
                f = av.AudioFrame.from_ndarray(x[None, i : i + 1024], format="fltp", layout="mono")
                f.rate = audio_rate
                for p in a.encode(f):
                    c.mux(p)
            for p in a.encode():
                c.mux(p)


def _sim_recording(seed: int, outcome: str):
    import ucmr_policy  # noqa: F401
    from ucmr_policy.envs.demonstrator import ScriptedPourer

    env = _env("water")
    obs, info = env.reset(seed=seed)
    demo = ScriptedPourer(env, np.random.default_rng(seed), outcome)
    frames, chunks, labels = [obs["pixels"]], [], [info["audio_label"]]
    while not demo.done:
        obs, _, term, trunc, info = env.step(demo.act())
        frames.append(obs["pixels"])
        chunks.append(info["audio_chunk"])
        labels.append(info["audio_label"])
        if term or trunc:
            break
    return np.stack(frames), np.concatenate(chunks), np.array(labels)


def test_convert_mp4_with_aac_and_wav(water, tmp_path):
    from scipy.io import wavfile

    from data_tools.convert import ConvertConfig, ConvertError, convert
    from data_tools.dataset import read_columns

    frames, audio, labels = _sim_recording(5, "spill")
    _encode(tmp_path / "pour.mp4", frames, audio)
    report = convert(
        ConvertConfig(
            inputs=[str(tmp_path / "pour.mp4")],
            root=str(tmp_path / "real"),
            image_size=32,
            video=False,
            labeler_path=str(water / LABELER_FILE),
        )
    )
    cols = read_columns(report["root"], [LABEL_KEY, PERFORMER_KEY, MASK_KEY, GT_LABEL_KEY, AUDIO_KEY, "frame_index"])
    n = len(cols["index"])
    assert abs(n - len(frames)) <= 1  # 30 fps video -> 20 Hz frames
    assert np.all(cols[PERFORMER_KEY] == 0) and np.all(cols[MASK_KEY] == 0) and np.all(cols[GT_LABEL_KEY] == -1)
    assert cols[AUDIO_KEY].shape == (n, 2400) and not np.any(cols[AUDIO_KEY][0])  # 48 kHz, window ends at frame
    agree = np.mean(cols[LABEL_KEY] == labels[:n])  # frame k <-> simulator frame k
    assert agree >= 0.9, agree
    from ucmr_policy.audio.listener import resonance_hz_feature

    ((windows, resonance),) = _episode_windows(Path(report["root"]), RESONANCE_KEY).values()
    assert resonance.dtype == np.float32 and resonance.shape == (n,) and np.any(resonance > 0)
    np.testing.assert_array_equal(resonance[:, None], resonance_hz_feature(windows, DEFAULT_SAMPLE_RATE))

    # Video without sound + the microphone's WAV.
    _encode(tmp_path / "mute.mp4", frames, None)
    wavfile.write(tmp_path / "mic.wav", 48_000, (audio * 32767).astype(np.int16))
    ok = convert(
        ConvertConfig(
            inputs=[str(tmp_path / "mute.mp4")],
            audio=[str(tmp_path / "mic.wav")],
            root=str(tmp_path / "real_wav"),
            image_size=32,
            video=False,
            labeler_path=str(water / LABELER_FILE),
        )
    )
    assert abs(ok["frames"] - len(frames)) <= 1

    # Bad inputs: one clear error each, nothing left behind (the good input in the batch is not written).
    wavfile.write(tmp_path / "short.wav", 48_000, (audio[: len(audio) // 2] * 32767).astype(np.int16))
    (tmp_path / "junk.mp4").write_bytes(b"this is not a video" * 100)
    (tmp_path / "empty.mp4").write_bytes(b"")
    cases = [
        (dict(inputs=[str(tmp_path / "pour.mp4"), str(tmp_path / "mute.mp4")]), "no audio track"),
        (
            dict(inputs=[str(tmp_path / "mute.mp4")], audio=[str(tmp_path / "short.wav")]),
            "mismatched durations",
        ),
        (dict(inputs=[str(tmp_path / "junk.mp4")]), "unreadable"),
        (dict(inputs=[str(tmp_path / "empty.mp4")], audio=[str(tmp_path / "mic.wav")]), "empty video"),
    ]
    for kwargs, message in cases:
        out = tmp_path / "bad"
        with pytest.raises(ConvertError, match=message):
            convert(ConvertConfig(root=str(out), image_size=32, labeler_path=str(water / LABELER_FILE), **kwargs))
        assert not out.exists() and not list(tmp_path.glob(".bad*"))


# ---------------------------------------------------------------------------------------------- merge
def test_merge_human_and_robot_datasets(water, tmp_path):
    from lerobot.datasets import LeRobotDataset

    from data_tools.dataset import validate_dataset
    from data_tools.merge import MergeConfig, merge

    human = collect_task(small_config(tmp_path / "h", demos=1, success_fraction=1.0, kinds=["demo"]), "water")["root"]
    robot = collect_task(
        small_config(tmp_path / "r", kinds=["explore"], explore_episodes=2, labeler_path=str(water / LABELER_FILE)),
        "water",
    )["root"]
    report = merge(MergeConfig(roots=[human, robot], out=str(tmp_path / "both")))
    ds = LeRobotDataset("local/both", root=report["root"])
    records = read_episode_records(report["root"])
    assert ds.num_episodes == len(records) == 3 and [r.episode_index for r in records] == [0, 1, 2]
    assert [r.performer for r in records] == ["human", "robot", "robot"]
    assert {ds[0][PERFORMER_KEY].item(), ds[len(ds) - 1][PERFORMER_KEY].item()} == {0, 1}
    assert ds[len(ds) - 1][MASK_KEY].item() == 1.0 and ds[0][MASK_KEY].item() == 0.0
    summary = validate_dataset(report["root"])
    assert summary["frames"] == len(ds) and read_dataset_meta(report["root"])["source"] == "merge"
    # A dataset with another sample rate cannot be merged: the error says so, and nothing is written.
    import shutil

    other = tmp_path / "other"
    shutil.copytree(robot, other)
    info = json.loads((other / "meta/info.json").read_text())
    info["features"][AUDIO_KEY]["info"]["sample_rate"] = 16_000
    (other / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(SchemaError, match="wrong sample rate"):
        merge(MergeConfig(roots=[human, str(other)], out=str(tmp_path / "x")))
    assert not (tmp_path / "x").exists()


# ---------------------------------------------------------------------------------------------- bad input
def test_bad_datasets_give_one_clear_error(water, tmp_path):
    import shutil

    from lerobot.datasets import LeRobotDataset

    from data_tools.dataset import validate_dataset
    from data_tools.finalize import write_labels
    from data_tools.schema import check_features

    features = make_features(32, DEFAULT_SAMPLE_RATE)
    del features[FORMANTS_KEY]
    with pytest.raises(SchemaError, match="missing required feature.*observation.formants"):
        check_features(features)
    wrong = make_features(32, DEFAULT_SAMPLE_RATE)
    wrong[AUDIO_KEY]["info"]["sample_rate"] = 16_000
    with pytest.raises(SchemaError, match="wrong sample rate"):
        check_features(wrong)
    with pytest.raises(SchemaError, match="wrong sample rate"):
        check_features(make_features(32, 16_000), sample_rate=DEFAULT_SAMPLE_RATE)
    bare = LeRobotDataset.create("local/bare", FPS, {STATE_KEY: make_features()[STATE_KEY]}, root=tmp_path / "bare")
    bare.finalize()
    with pytest.raises(SchemaError, match="missing required feature"):
        validate_dataset(tmp_path / "bare")
    copy = tmp_path / "single"
    shutil.copytree(water, copy)
    n = json.loads((copy / "meta/info.json").read_text())["total_frames"]
    write_labels(copy, np.zeros(n, np.int64), make_features()[LABEL_KEY])
    with pytest.raises(SchemaError, match="single-class label set"):
        validate_dataset(copy)
    write_labels(copy, np.full(n, -1, np.int64), make_features()[LABEL_KEY])
    with pytest.raises(SchemaError, match="no audio label"):
        validate_dataset(copy)


# ---------------------------------------------------------------------------------------------- hub + inspect
def test_hub_dry_run_and_mocked_push(water, monkeypatch):
    import lerobot.datasets.lerobot_dataset as lds
    from huggingface_hub import DatasetCard

    from data_tools.hub import PushConfig, push

    plan = push(PushConfig(root=str(water), repo_id="me/ucmr_water", private=True, dry_run=True))
    paths = {f["path"] for f in plan["file_list"]}
    assert {"meta/info.json", "meta/ucmr_episodes.jsonl", LABELER_FILE, "meta/ucmr_dataset.json"} <= paths
    assert not any(p.startswith("images/") for p in paths) and plan["private"] is True
    assert "Audio labels" in plan["card"] and "gt_audio_label" in plan["card"] and "license: apache-2.0" in plan["card"]
    assert f"| `{RESONANCE_KEY}` | float32 | (1,) |" in plan["card"]  # the schema table describes the feature

    calls = []

    class FakeApi:
        def __getattr__(self, name):
            return lambda *a, **k: calls.append((name, k))

    monkeypatch.setattr(lds, "HfApi", FakeApi)
    monkeypatch.setattr(DatasetCard, "push_to_hub", lambda self, **k: calls.append(("card", k)))
    push(PushConfig(root=str(water), repo_id="me/ucmr_water", private=True))
    names = [c[0] for c in calls]
    assert names[:2] == ["create_repo", "upload_folder"] and "card" in names and "create_tag" in names
    assert calls[0][1]["private"] is True and calls[1][1]["folder_path"] == water


def test_inspect_writes_summary_and_pngs(water, tmp_path):
    from data_tools.inspect_dataset import InspectConfig, inspect

    summary = inspect(InspectConfig(root=str(water), out=str(tmp_path / "look"), episodes=[0, 4]))
    assert len(summary["episodes"]) == 6 and summary["labeler_accuracy"] >= 0.95
    assert [Path(p).name for p in summary["pngs"]] == ["episode_00000.png", "episode_00004.png"]
    assert all(Path(p).stat().st_size > 10_000 for p in summary["pngs"])
    assert (tmp_path / "look/summary.md").read_text().count("| demo |") == 3


def test_encoder_training_set_from_datasets(water):
    from data_tools.encoder_data import load_encoder_training_set

    ts = load_encoder_training_set([water])
    records = read_episode_records(water)
    assert len(ts) == sum(r.length for r in records if r.kind != "aux")
    assert len(ts.aux_images) == sum(r.length for r in records if r.kind == "aux")
    assert set(ts.aux_performer.tolist()) == {0, 1} and set(ts.performer.tolist()) == {0, 1}
    assert ts.images.dtype == np.uint8 and ts.images.shape[1:] == (32, 32, 3)


def test_reading_a_dataset_does_not_load_the_labelling_step():
    """Policy and encoder data read a dataset through `data_tools.dataset`: importing them loads neither
    `finalize` (the labelling step) nor the labeler it fits."""
    code = (
        "import sys, data_tools.policy_data, data_tools.encoder_data; "
        "print([m for m in ('data_tools.finalize', 'ucmr_policy.audio.labeler') if m in sys.modules])"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "[]", run.stdout


def test_replaying_a_simulated_demo_gives_its_frames_states_and_final_volumes(water):
    from data_tools.collect import collection_env, replay_pour_states
    from data_tools.schema import read_dataset_meta

    records = [r for r in read_episode_records(water) if r.kind == "demo"]
    env = collection_env(read_dataset_meta(water)["collect_config"], "water")
    for record in records:
        states = replay_pour_states(water, record, env)
        assert len(states) == record.length
        assert states[0].in_target_ml == 0.0
        # what the demo poured by its last frame, up to the last action's tick
        assert abs(states[-1].in_target_ml - record.in_target_ml) < 10.0
    tampered = dataclasses.replace(records[0], in_target_ml=(records[0].in_target_ml or 0.0) + 1.0)
    with pytest.raises(ValueError, match="the simulator changed"):
        replay_pour_states(water, tampered, env)


def test_a_collection_records_its_scene_and_replays_in_it(water):
    from data_tools.collect import _config_dict, collection_env
    from data_tools.schema import read_dataset_meta

    recorded = read_dataset_meta(water)["collect_config"]
    assert recorded["scene"] == "none"
    assert collection_env(recorded, "water").scene.is_identity
    varied = _config_dict(small_config(water.parent, scene="train"), "water")
    assert not collection_env(varied, "water").scene.is_identity
    older = {k: v for k, v in recorded.items() if k != "scene"}  # collected before the field existed
    assert collection_env(older, "water").scene.is_identity
    with pytest.raises(SchemaError, match="scene must be one of"):
        small_config(water.parent, scene="disco")


def test_a_quantitative_robot_imitates_only_the_demos_of_its_target_fraction(tmp_path):
    from data_tools.policy_data import successful_demo_indices

    cfg = small_config(tmp_path, demos=3, success_fraction=1.0, kinds=["demo", "aux"], aux_episodes=1)
    root = Path(collect_task(cfg, "quantitative")["root"])
    by_fraction = {r.episode_index: r.target_fraction for r in read_episode_records(root) if r.kind == "demo"}
    assert sorted(by_fraction.values()) == [0.1, 0.5, 1.0]
    for fraction in (0.1, 0.5, 1.0):
        assert [by_fraction[i] for i in successful_demo_indices(root, fraction)] == [fraction]
    assert len(successful_demo_indices(root)) == 3


def running_in_ci() -> bool:
    """CI services (and .ci/run) set CI=true; there every test must run, none may skip for a missing tool."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def chromium() -> str:
    """Headless Chromium (Debian package `chromium`; .ci/run installs it when missing).

    Outside CI a machine without it skips the browser test; under CI=true that is a failure, so a
    CI image whose install went wrong cannot pass with the page untested."""
    import shutil

    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        missing = "no chromium on PATH (.ci/run installs the Debian package `chromium`)"
        if running_in_ci():
            pytest.fail(f"{missing}; under CI=true the browser test must run, not skip")
        pytest.skip(missing)
    return found


class HeadlessPage:
    """A page open in headless Chromium, driven over the DevTools protocol (real time, not virtual:
    media plays on the wall clock)."""

    def __init__(self, url: str):
        import re
        import urllib.request

        from websockets.sync.client import connect

        args = [chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", "--mute-audio",
                "--autoplay-policy=no-user-gesture-required", "--window-size=1100,900",
                "--remote-debugging-port=0", "--user-data-dir=" + str(Path(os.environ.get("TMPDIR", "/tmp"))
                / f"ucmr-chromium-{os.getpid()}"), url]  # fmt: skip
        self.process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for line in self.process.stderr:
            found = re.search(r"DevTools listening on ws://([^/]+)/", line)
            if found:
                break
        else:
            raise RuntimeError("chromium did not start its DevTools endpoint")
        targets = json.loads(urllib.request.urlopen(f"http://{found.group(1)}/json/list", timeout=30).read())
        page = next(t for t in targets if t["type"] == "page")
        import contextlib

        self.resources = contextlib.ExitStack()
        self.socket = self.resources.enter_context(connect(page["webSocketDebuggerUrl"], max_size=2**26))
        self.next_id = 0

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        self.socket.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self.socket.recv(timeout=60))
            if reply.get("id") == self.next_id:
                return reply["result"]

    def evaluate(self, expression: str):
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True)["result"].get("value")

    def close(self) -> None:
        self.resources.close()
        self.process.kill()
        self.process.wait()


def test_the_html_page_plays_and_shows_the_label_bands(water, tmp_path):
    """In a real browser: the page loads its video, audio and spectrogram, playback runs (the page
    reports the seconds played), and a screenshot shows the labeler's and the simulator's bands."""
    from PIL import Image

    from data_tools.dataset import read_columns
    from data_tools.inspect_dataset import InspectConfig, inspect
    from data_tools.inspect_html import LABEL_COLORS
    from ucmr_policy.constants import LABEL_NAMES

    summary = inspect(InspectConfig(root=str(water), out=str(tmp_path / "look"), png=False, html=True, episodes=[0]))
    page = Path(summary["html"][0])
    for suffix in (".webm", ".wav", "_spectrogram.png"):
        assert (page.parent / f"{page.stem}{suffix}").stat().st_size > 0
    assert page.name in (page.parent / "index.html").read_text()
    import base64
    import io
    import time

    browser = HeadlessPage(page.resolve().as_uri() + "?autoplay")
    try:
        played, deadline = 0.0, time.monotonic() + 30
        while played < 0.5 and time.monotonic() < deadline:  # the audio clock runs: playback is real
            time.sleep(0.2)
            played = float(browser.evaluate("document.body.dataset.played") or 0)
        assert played >= 0.5, browser.evaluate("JSON.stringify(document.body.dataset)")
        assert browser.evaluate("document.querySelectorAll('.band').length") == 2  # labeler and simulator
        cursor = browser.evaluate("parseFloat(document.getElementById('cursor').style.left)")
        assert cursor > 0  # the cursor left the start with the sound
        shot = base64.b64decode(browser.call("Page.captureScreenshot", format="png")["data"])
    finally:
        browser.close()
    pixels = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")).reshape(-1, 3)
    cols = read_columns(water, ["episode_index", LABEL_KEY, GT_LABEL_KEY])
    mine = cols["episode_index"] == 0
    present = set(cols[LABEL_KEY][mine].tolist()) | set(cols[GT_LABEL_KEY][mine].tolist())
    for code, colour in enumerate(LABEL_COLORS):
        rgb = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
        seen = int(np.sum(np.all(pixels == rgb, axis=1)))
        assert (seen > 250) == (code in present), (LABEL_NAMES[code], seen)  # a band segment beyond the legend key


def _svt_av1_encode_in_a_thread(path: Path, guarded: bool) -> int:
    """Encode a few frames with SVT-AV1 in a new thread; the scheduling policy that thread ends with."""
    import threading

    from data_tools.store import scheduling_kept

    result = {}
    frames = np.stack([np.full((64, 64, 3), 40 * i, np.uint8) for i in range(4)])

    def work():
        with scheduling_kept() if guarded else contextlib.nullcontext():
            _encode(path, frames, None, fps=FPS, codec="libsvtav1")
        result["policy"] = os.sched_getscheduler(0)

    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    return result["policy"]


def test_writing_a_video_dataset_leaves_the_cpu_scheduling_as_it_was(water, tmp_path):
    """SVT-AV1, LeRobot's default codec, switches the thread that opens it to real-time SCHED_FIFO where
    it may (root), and what that thread starts inherits it; the store's write sessions undo it."""
    if _svt_av1_encode_in_a_thread(tmp_path / "bare.mp4", guarded=False) == os.SCHED_OTHER:
        pytest.skip("SVT-AV1 cannot switch to real-time scheduling here (not root)")
    assert _svt_av1_encode_in_a_thread(tmp_path / "kept.mp4", guarded=True) == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # after `water`, collected in this process
