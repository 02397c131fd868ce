"""Scene variation: seeded, applied to the rendered frame, disjoint presets, the default untouched."""

import numpy as np
import pytest

from ucmr_policy.envs.pouring_env import PouringEnv
from ucmr_policy.envs.variation import SCENE_PRESETS, SceneVariation


def frame(env, seed):
    obs, _ = env.reset(seed=seed)
    return obs["pixels"].astype(int)


def test_the_default_scene_renders_what_it_did_and_draws_nothing_from_the_seed(monkeypatch):
    plain, named = PouringEnv(image_size=32), PouringEnv(image_size=32, scene="none")
    assert np.array_equal(frame(plain, 3), frame(named, 3))
    assert plain.np_random.bit_generator.state == named.np_random.bit_generator.state
    # the two above are the same code path; what guarantees old episodes is that nothing is drawn
    monkeypatch.setattr(SceneVariation, "sample", lambda self, rng: pytest.fail("the default scene drew a sample"))
    frame(plain, 3)


def test_a_varied_scene_changes_the_frame_per_seed_and_repeats_for_the_same_seed():
    env = PouringEnv(image_size=32, scene="train")
    a, b, a_again = frame(env, 1), frame(env, 2), frame(env, 1)
    assert np.array_equal(a, a_again)
    assert np.abs(a - b).mean() > 2  # lighting, colours and camera differ between the two episodes
    base = frame(PouringEnv(image_size=32), 1)
    assert np.abs(a - base).mean() > 2


def test_each_knob_reaches_the_rendered_frame():
    base = frame(PouringEnv(image_size=32), 0)
    knobs = {
        "light": SceneVariation(light_scale=((0.5, 0.5),)),
        "table": SceneVariation(table_rgb=((0.3, 0.3, 1.0),)),
        "wall": SceneVariation(wall_rgb=((1.0, 0.2, 0.2),)),
        "camera": SceneVariation(camera_shift_m=0.05, camera_turn_deg=5.0),
    }
    for name, variation in knobs.items():
        assert np.abs(frame(PouringEnv(image_size=32, scene=variation), 0) - base).mean() > 1, name


def test_the_test_preset_lies_outside_the_train_preset():
    train, test = SCENE_PRESETS["train"], SCENE_PRESETS["test"]
    ((lo, hi),) = train.light_scale
    assert all(b < lo or a > hi for a, b in test.light_scale)
    assert not set(train.table_rgb) & set(test.table_rgb) and not set(train.wall_rgb) & set(test.wall_rgb)
    assert test.camera_shift_m > train.camera_shift_m and test.camera_turn_deg > train.camera_turn_deg


def test_a_snapshot_of_a_varied_scene_restores_its_scene():
    env = PouringEnv(image_size=32, scene="train")
    env.reset(seed=5)
    snap = env.snapshot()
    after = env.step(0)[0]["pixels"]
    env.reset(seed=6)  # another scene
    env.restore(snap)
    assert np.array_equal(env.step(0)[0]["pixels"], after)


def test_bad_scenes_are_named():
    with pytest.raises(ValueError, match="scene must be one of"):
        PouringEnv(image_size=32, scene="disco")
    with pytest.raises(ValueError, match="light_scale must be intervals"):
        PouringEnv(image_size=32, scene=SceneVariation(light_scale=((2.0, 1.0),)))
