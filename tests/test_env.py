"""The gymnasium env: API conventions, invariants, determinism, performers, bad input, LeRobot."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ucmr_policy.constants import MACRO_ACTIONS, POUR_IN
from ucmr_policy.envs.demonstrator import RandomExplorer, ScriptedPourer
from ucmr_policy.envs.pouring_env import PouringConfig, PouringEnv
from ucmr_policy.envs.specs import CupSpec, SourceSpec


@pytest.mark.parametrize(
    "env_id", ["ucmr_policy/PourWater-v0", "ucmr_policy/PourQuantitative-v0", "ucmr_policy/PourSand-v0"]
)
def test_registered_ids_pass_gymnasium_check_env(env_id):
    env = gym.make(env_id, image_size=32)
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    for key in ("in_target_ml", "spilled_ml", "remaining_ml", "audio_label", "is_success", "target_ml"):
        assert key in info
    env.close()


def test_continuous_mode_passes_check_env():
    env = PouringEnv(action_mode="continuous", image_size=32)
    check_env(env)
    env.close()


@pytest.mark.parametrize("task", ["water", "quantitative", "sand"])
def test_volume_is_conserved_over_random_rollouts(task):
    """The sum is true by construction: `Volumes.transfer` adds to `in_target` or `spilled` exactly
    what it takes from `remaining`. It guards against env code that moves volume outside `transfer`.

    The bounds (nothing negative, the cup never above its capacity) and that something pours at all
    are what the flow model and the env must earn.
    """
    env = PouringEnv(task=task, action_mode="continuous", observe_pixels=False)
    for episode in range(3):
        env.reset(seed=episode)
        explorer = RandomExplorer(env, np.random.default_rng(episode))
        poured = False
        for _ in range(150):
            _, _, term, trunc, info = env.step(explorer.act())
            total = info["remaining_ml"] + info["in_target_ml"] + info["spilled_ml"]
            assert total == pytest.approx(info["initial_ml"], abs=1e-9)
            assert min(info["remaining_ml"], info["in_target_ml"], info["spilled_ml"]) >= 0.0
            assert info["in_target_ml"] <= env.cup.capacity_ml + 1e-9
            poured |= info["remaining_ml"] < info["initial_ml"]
            if term or trunc:
                break
    assert poured, "random exploration should pour at least once in three episodes"


def test_discrete_macro_actions_conserve_volume_and_truncate_at_ten_steps():
    """The volume sum is true by construction (see the random-rollout test); the audio length per
    macro step and the truncation after ten steps are not."""
    env = PouringEnv(observe_pixels=False)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for step in range(10):  # noqa: B007  (step is checked after the loop)
        _, _, term, trunc, info = env.step(int(rng.integers(len(MACRO_ACTIONS))))
        assert info["remaining_ml"] + info["in_target_ml"] + info["spilled_ml"] == pytest.approx(300.0)
        assert len(info["audio_chunk"]) == pytest.approx(env.config.macro_duration_s * env.sample_rate, abs=1) or term
        if term:
            break
    assert term or (trunc and step == 9)


def test_macro_episodes_start_tilted_and_still_while_continuous_and_waving_ones_start_upright():
    """Discrete pour episodes start at `macro_start_tilt_deg`, below the flow onset: nothing pours at
    reset, and one +tilt step adds `macro_tilt_deg`."""
    macro = PouringEnv(observe_pixels=False)
    _, info = macro.reset(seed=0)
    start = macro.config.macro_start_tilt_deg
    assert start > 0 and info["tilt_deg"] == pytest.approx(start, abs=0.5) and info["flow_ml_s"] == 0.0
    _, _, _, _, info = macro.step(MACRO_ACTIONS.index("+tilt"))
    assert info["tilt_deg"] == pytest.approx(start + macro.config.macro_tilt_deg, abs=0.5)
    assert info["remaining_ml"] == pytest.approx(info["initial_ml"])
    _, info = macro.reset(seed=0, options={"mode": "wave"})
    assert info["tilt_deg"] == pytest.approx(0.0, abs=0.5)
    continuous = PouringEnv(action_mode="continuous", observe_pixels=False)
    _, info = continuous.reset(seed=0)
    assert info["tilt_deg"] == pytest.approx(0.0, abs=0.5)


@pytest.mark.parametrize("task", ["water", "sand"])
def test_a_macro_episode_starts_the_same_two_tilt_steps_before_the_flow_for_water_and_sand(task):
    """The start tilt is measured from the material's surface (sand: plus its 33 deg angle of repose),
    so from either start the first +tilt pours nothing and the second starts the flow. Started at
    water's 40 deg, sand needed five tilts, and no ten-step sequence poured it without spilling."""
    env = PouringEnv(task=task, observe_pixels=False)
    _, info = env.reset(seed=0)
    expected = env.config.macro_start_tilt_deg + env.material.repose_angle_deg
    assert info["tilt_deg"] == pytest.approx(expected, abs=0.5)
    flows = [env.step(MACRO_ACTIONS.index("+tilt"))[4]["flow_ml_s"] for _ in range(2)]
    assert flows[0] == 0.0 and flows[1] > 10.0


def test_a_discrete_sand_pour_starts_nearer_the_cup_while_its_continuous_demos_start_where_waters_do():
    """The granular discrete start moves the container towards the cup (its slow stream falls nearly
    straight down); continuous episodes (the human demos) keep water's offset, so the datasets do not move."""
    jitter = PouringConfig().start_jitter_m + 1e-6
    for task, mode, expected in [("water", "discrete", PouringConfig().start_offset),
                                 ("sand", "discrete", PouringConfig().granular_macro_start_offset),
                                 ("sand", "continuous", PouringConfig().start_offset)]:  # fmt: skip
        env = PouringEnv(task=task, action_mode=mode, observe_pixels=False)
        env.reset(seed=3)
        rim = env.cup_center + [0.0, 0.0, env.cup.height_m]
        assert np.all(np.abs(env.tool_pos - rim - np.asarray(expected)) <= jitter), (task, mode)
    assert PouringConfig().granular_macro_start_offset[0] > PouringConfig().start_offset[0]


def test_a_macro_episode_reports_success_only_on_its_last_step():
    """lerobot-eval counts an episode whose any step says is_success: three tilts fill the cup by
    step 4 and pause, but only the tenth step may say so."""
    env = PouringEnv(observe_pixels=False)
    env.reset(seed=500_000)
    tilt, untilt = MACRO_ACTIONS.index("+tilt"), MACRO_ACTIONS.index("-tilt")
    flags = [env.step(a)[4]["is_success"] for a in [tilt] * 3 + [untilt] * 7]
    assert flags == [False] * 9 + [True]


def _tilt_at_flow_start(task: str) -> float:
    env = PouringEnv(task=task, action_mode="continuous", observe_pixels=False)
    env.reset(seed=0, options={"start_pos": [0.40, 0.0, 0.25]})
    for _ in range(200):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, 0.2], np.float32))
        if info["remaining_ml"] < info["initial_ml"]:
            return info["tilt_deg"]
    raise AssertionError("nothing flowed")


def test_sand_starts_to_flow_at_a_larger_tilt_than_water():
    """Water's onset comes from the retention geometry: 300 ml in the 462 ml source reach the lip at
    about 50 deg (pi R^2 (H - R tan theta) = 300 ml).

    The sand gap is true by construction: `flow.effective_tilt` subtracts the fixed 33 deg repose
    angle, so sand's onset is water's plus about 33 deg. It guards against the env
    pouring sand without the repose angle (or with the wrong material).
    """
    water, sand = _tilt_at_flow_start("water"), _tilt_at_flow_start("sand")
    assert 40 < water < 60
    assert sand > water + 25  # the angle of repose (~33 deg) must be overcome first


def test_same_seed_gives_identical_images_and_audio():
    def rollout(seed):
        env = PouringEnv(action_mode="continuous", image_size=48)
        obs, _ = env.reset(seed=seed)
        demo = ScriptedPourer(env, np.random.default_rng(seed))
        frames, audio = [obs["pixels"]], [obs["audio"]]
        for _ in range(60):
            obs, *_ = env.step(demo.act())
            frames.append(obs["pixels"])
            audio.append(obs["audio"])
        env.close()
        return np.stack(frames), np.concatenate(audio)

    f1, a1 = rollout(3)
    f2, a2 = rollout(3)
    f3, a3 = rollout(4)
    assert np.array_equal(f1, f2) and np.array_equal(a1, a2)
    assert not np.array_equal(a1, a3)


def test_the_two_performers_render_differently():
    env = PouringEnv(image_size=64)
    robot, _ = env.reset(seed=0, options={"performer": "robot"})
    human, _ = env.reset(seed=0, options={"performer": "human"})
    diff = np.abs(robot["pixels"].astype(int) - human["pixels"].astype(int)).mean()
    assert diff > 5.0
    skin = np.array([0.87, 0.68, 0.56]) * 255
    near_skin = lambda img: (np.abs(img.astype(float) - skin).sum(-1) < 60).mean()  # noqa: E731
    assert near_skin(human["pixels"]) > near_skin(robot["pixels"]) + 0.002
    env.close()


def test_waving_mode_hides_the_container_and_pours_nothing():
    env = PouringEnv(image_size=64, action_mode="continuous")
    holding, _ = env.reset(seed=0)
    empty, info = env.reset(seed=0, options={"mode": "wave"})
    assert info["initial_ml"] == 0.0
    red = lambda img: ((img[..., 0] > 150) & (img[..., 1] < 90)).mean()  # noqa: E731  (the kettle)
    assert red(holding["pixels"]) > 0.01 and red(empty["pixels"]) < 0.002
    env.close()


def test_pour_in_label_and_rising_pitch_during_a_scripted_pour():
    env = PouringEnv(action_mode="continuous", observe_pixels=False)
    env.reset(seed=0)
    demo = ScriptedPourer(env, np.random.default_rng(0))
    peaks = []  # (fill ml, spectral peak Hz) of pour-in windows
    while not demo.done:
        obs, _, term, trunc, info = env.step(demo.act())
        if info["audio_label"] == POUR_IN:
            spectrum = np.abs(np.fft.rfft(obs["audio"] * np.hanning(len(obs["audio"]))))
            freqs = np.fft.rfftfreq(len(obs["audio"]), 1 / env.sample_rate)
            band = (freqs > 500) & (freqs < 6000)
            peaks.append((info["in_target_ml"], freqs[band][np.argmax(spectrum[band])]))
        if term or trunc:
            break
    assert info["is_success"]
    assert len(peaks) > 20
    fills, freqs = np.array(peaks).T
    early, late = freqs[fills < np.percentile(fills, 30)], freqs[fills > np.percentile(fills, 70)]
    assert np.median(late) > np.median(early) * 1.15


def test_driving_into_the_table_is_a_collision_and_a_failure():
    env = PouringEnv(action_mode="continuous", observe_pixels=False)
    env.reset(seed=0)
    for _ in range(100):
        _, _, term, _, info = env.step(np.array([0.0, 0.0, -1.0, 0.0], np.float32))
        if term:
            break
    assert term and info["collision"] and not info["is_success"]


@pytest.mark.parametrize(
    "bad, field",
    [
        (np.array([np.nan, 0, 0, 0]), "finite"),
        (np.array([2.0, 0, 0, 0]), "range"),
        (np.zeros(3), "shape"),
    ],
)
def test_bad_continuous_actions_raise_one_clear_error(bad, field):
    env = PouringEnv(action_mode="continuous", observe_pixels=False)
    env.reset(seed=0)
    before = env.volumes.remaining
    with pytest.raises(ValueError, match=field):
        env.step(bad)
    assert env.volumes.remaining == before  # nothing happened


@pytest.mark.parametrize("bad", [6, -1, 2.5, np.nan, "x"])
def test_bad_discrete_actions_raise(bad):
    env = PouringEnv(observe_pixels=False)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"cup": "mug"}, "cup"),
        ({"task": "pour_milk"}, "task"),
        ({"performer": "dog"}, "performer"),
        ({"action_mode": "joystick"}, "action_mode"),
        ({"image_size": 0}, "image_size"),
        ({"sample_rate": -5}, "sample_rate"),
        ({"task": "quantitative", "target_fraction": 1.5}, "target_fraction"),
    ],
)
def test_bad_constructor_arguments_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PouringEnv(**kwargs)


def test_non_positive_sizes_and_volumes_are_rejected():
    with pytest.raises(ValueError, match="radius_m"):
        CupSpec("flat", radius_m=0.0, height_m=0.05)
    with pytest.raises(ValueError, match="height_m"):
        SourceSpec(height_m=-0.1)
    from ucmr_policy.envs.specs import TaskSpec

    with pytest.raises(ValueError, match="initial_ml"):
        TaskSpec("x", "water", initial_ml=0.0)


def test_custom_cup_geometry_is_used():
    """The target is 40 % of the capacity by construction (`TaskSpec.target_ml`); both checks guard
    against the env keeping a named cup instead of the one passed in."""
    cup = CupSpec("jam_jar", radius_m=0.04, height_m=0.06, rgba=(0.8, 0.3, 0.6, 1.0))
    env = PouringEnv(cup=cup, observe_pixels=False)
    _, info = env.reset(seed=0)
    assert env.cup.capacity_ml == pytest.approx(np.pi * 0.04**2 * 0.06 * 1e6)
    assert info["target_ml"] == pytest.approx(0.4 * env.cup.capacity_ml)


def test_unknown_reset_option_is_rejected():
    env = PouringEnv(observe_pixels=False)
    with pytest.raises(ValueError, match="colour"):
        env.reset(options={"colour": "red"})


def test_lerobot_make_env_builds_our_env():
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import preprocess_observation
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()  # what lerobot-eval does: finds our distribution by name
    cfg = EnvConfig.get_choice_class("ucmr")(task="PourSand-v0", image_size=32)
    vec = make_env(cfg, n_envs=2)["ucmr"][0]
    obs, _ = vec.reset(seed=0)
    assert vec.call("_max_episode_steps") == (10, 10)
    batch = preprocess_observation(obs)
    assert batch["observation.image"].shape == (2, 3, 32, 32)
    assert batch["observation.state"].shape == (2, 7)
    action = np.zeros((2, len(MACRO_ACTIONS)), np.float32)
    action[:, 4] = 1.0  # +tilt
    _, _, _, _, info = vec.step(action)
    assert info["tilt_deg"].min() > 5
    vec.close()


def test_lerobot_builds_the_quantitative_env_at_the_policy_s_own_target():
    """A fig9 policy evaluated through `lerobot-eval --env.target_fraction=F` is scored on its own target."""
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env
    from lerobot.utils.import_utils import register_third_party_plugins

    from recipes.eval_policy import lerobot_eval_command
    from ucmr_policy.rl.train import PolicyEnvConfig

    register_third_party_plugins()
    cfg = EnvConfig.get_choice_class("ucmr")(task="PourQuantitative-v0", image_size=32, target_fraction=0.1)
    vec = make_env(cfg, n_envs=1)["ucmr"][0]
    assert vec.get_attr("target_ml") == (20.0,)
    vec.close()
    default = EnvConfig.get_choice_class("ucmr")(task="PourQuantitative-v0", image_size=32)
    assert "target_fraction" not in default.gym_kwargs  # the task's own 50 %
    command = lerobot_eval_command("policy", PolicyEnvConfig(task="quantitative", target_fraction=0.1), 2, "out")
    assert "--env.target_fraction=0.1" in command
    assert not any("target_fraction" in a for a in lerobot_eval_command("policy", PolicyEnvConfig(), 2, "out"))
