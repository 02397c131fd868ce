"""The MetaWorld few-shot BC env: MuJoCo 4 shim, expert, fresh positions, proprioception, upright cheap frames."""

import numpy as np
import pytest

pytest.importorskip("metaworld", reason="metaworld is not installed (make venv installs metaworld==3.1.1 --no-deps)")

from metaworld.sawyer_xyz_env import SawyerMocapBase  # noqa: E402

from ucmr_policy.constants import METAWORLD_STATE_DIM, OBS_AGENT_POS, OBS_PIXELS  # noqa: E402
from ucmr_policy.fewshot import metaworld_env  # noqa: E402
from ucmr_policy.fewshot.metaworld_env import (  # noqa: E402
    CPU_SCALE_TASKS,
    METAWORLD_TASKS,
    MetaWorldEnvConfig,
    MetaWorldEnvError,
    MetaWorldShimError,
    apply_mujoco4_shim,
    make_metaworld_env,
)


@pytest.fixture
def envs():
    made = []

    def make(*args, **kwargs):
        made.append(make_metaworld_env(*args, **kwargs))
        return made[-1]

    yield make
    for env in made:
        env.close()


def test_the_shimmed_env_resets_steps_and_truncates_at_its_horizon(envs):
    assert apply_mujoco4_shim() and apply_mujoco4_shim()  # idempotent
    env = envs("drawer-open-v3", seed=0, horizon=3, observe_pixels=False)
    original = SawyerMocapBase.reset_mocap_welds.__wrapped__
    welds = env.sim.model.eq_type == 1  # mjEQ_WELD
    assert welds.any()
    for row in env.sim.model.eq_data[welds]:  # metaworld's own 11 values, in MuJoCo 4's first 11 entries
        np.testing.assert_array_equal(row[:11], metaworld_env._metaworld_weld_values(original))
    obs, info = env.reset()
    assert obs[OBS_PIXELS].shape == (64, 64, 3) and obs[OBS_PIXELS].dtype == np.uint8
    assert obs[OBS_AGENT_POS].shape == (METAWORLD_STATE_DIM,) and obs[OBS_AGENT_POS].dtype == np.float32
    assert env.observation_space.contains(obs) and info["is_success"] is False
    truncations = [env.step(env.action_space.sample())[3] for _ in range(3)]
    assert truncations == [False, False, True]
    with pytest.raises(RuntimeError, match="horizon"):
        env.step(np.zeros(4))


def test_the_shim_refuses_versions_it_was_not_written_for(monkeypatch):
    original = SawyerMocapBase.reset_mocap_welds.__wrapped__
    monkeypatch.setattr(SawyerMocapBase, "reset_mocap_welds", original)  # as installed, unshimmed
    monkeypatch.setattr(metaworld_env, "_weld_layout_problem", lambda: "weld row is [9, 9]")
    with pytest.raises(MetaWorldShimError, match=r"weld row is \[9, 9\].*metaworld 3\.1\.1"):
        apply_mujoco4_shim()
    monkeypatch.undo()

    def writes_twelve(self):  # a metaworld that already writes MuJoCo 4 rows
        self.model.eq_data[0] = np.zeros(12)

    monkeypatch.setattr(SawyerMocapBase, "reset_mocap_welds", writes_twelve)
    with pytest.raises(MetaWorldShimError, match="no longer writes an 11-entry weld row"):
        apply_mujoco4_shim()


def test_bad_arguments_are_named_in_one_error():
    with pytest.raises(MetaWorldEnvError) as err:
        MetaWorldEnvConfig(task="drawer-opn-v3", image_size=8, camera="ceiling", horizon=0)
    message = str(err.value)
    for part in ("drawer-opn-v3", "drawer-open-v3", "image_size", "ceiling", "horizon"):
        assert part in message
    assert set(CPU_SCALE_TASKS) <= set(METAWORLD_TASKS)
    assert all(isinstance(text, str) and text for text in METAWORLD_TASKS.values())


@pytest.mark.parametrize("task", CPU_SCALE_TASKS)
def test_the_scripted_expert_succeeds_within_a_short_horizon(envs, task):
    env = envs(task, horizon=110, observe_pixels=False)
    for seed in (0, 1, 2):
        env.reset(seed=seed)
        truncated, first = False, None
        while not truncated:
            _, _, terminated, truncated, info = env.step(env.expert_action())
            assert not terminated
            if info["is_success"] and first is None:
                first = env.steps
        assert info["is_success"], f"{task} seed {seed}: no success at the final step (first at {first})"
        assert first < 100


def test_every_reset_draws_fresh_positions_and_a_seed_reproduces_them(envs):
    env = envs("button-press-topdown-v3", seed=5, observe_pixels=False)
    env.reset()
    first = env.state[4:7]  # the button's position
    env.reset()
    second = env.state[4:7]
    assert not np.allclose(first, second)
    env.reset(seed=5)  # the constructor's seed seeded the first reset
    np.testing.assert_array_equal(env.state[4:7], first)
    other = envs("button-press-topdown-v3", seed=5, observe_pixels=False)
    other.reset()
    np.testing.assert_array_equal(other.state, env.state)
    goal = env.state[36:]  # goal-observable: the expert of e.g. reach-v3 steers to it
    assert np.abs(goal).sum() > 0.1
    np.testing.assert_allclose(goal, env.sim._target_pos)


def test_proprioception_is_the_hand_position_and_gripper_opening(envs):
    env = envs("drawer-open-v3", seed=0, observe_pixels=False)
    obs, _ = env.reset()
    for _ in range(15):  # the hand moves: a stale (previous-frame) copy would lag behind it
        obs, *_ = env.step(np.array([0.5, -0.5, 0.5, -1.0], np.float32))
    np.testing.assert_allclose(obs[OBS_AGENT_POS][:3], env.hand_position(), atol=1e-6)
    np.testing.assert_allclose(obs[OBS_AGENT_POS], env.state[:4], atol=1e-6)
    opened = obs[OBS_AGENT_POS][3]
    for _ in range(15):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 1.0], np.float32))  # close the gripper
    assert 0.0 <= obs[OBS_AGENT_POS][3] < opened - 0.2 <= 1.0


def _table_centroid_row(frame: np.ndarray) -> float:
    """Mean row (0 top, 1 bottom) of the table's brown wood pixels."""
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    brown = (r > g + 15) & (g > b + 5) & (r > 60) & (r < 200)
    assert brown.mean() > 0.05, "no table in the frame"
    return float(np.nonzero(brown)[0].mean() / frame.shape[0])


def test_corner_frames_are_upright_and_cheap_frames_have_no_sky(envs):
    cheap = envs("drawer-open-v3", seed=0, image_size=32)
    frame = cheap.reset()[0][OBS_PIXELS]
    assert _table_centroid_row(frame) > 0.6  # the table is in the lower part of the frame
    assert _table_centroid_row(frame[::-1]) < 0.4
    default = envs("drawer-open-v3", seed=0, image_size=32, cheap_render=False)
    default_frame = default.reset()[0][OBS_PIXELS]
    assert _table_centroid_row(default_frame) > 0.6
    top = slice(0, 8)  # above the table: the skybox when it is on, black when it is off
    assert frame[top].mean() < 30 < 80 < default_frame[top].mean()
    np.testing.assert_array_equal(cheap.state, default.state)  # only the look differs


def test_two_envs_in_one_process_render_their_own_scenes(envs):
    drawer = envs("drawer-open-v3", seed=0, image_size=32, horizon=4)
    button = envs("button-press-topdown-v3", seed=0, image_size=32, horizon=4)
    frames = {"drawer": [drawer.reset()[0][OBS_PIXELS]], "button": [button.reset()[0][OBS_PIXELS]]}
    for _ in range(3):  # interleaved: each render must use its own GL context
        frames["drawer"].append(drawer.step(drawer.expert_action())[0][OBS_PIXELS])
        frames["button"].append(button.step(button.expert_action())[0][OBS_PIXELS])
    drawer.close()
    alone = envs("drawer-open-v3", seed=0, image_size=32, horizon=4)
    replay = [alone.reset()[0][OBS_PIXELS]] + [alone.step(alone.expert_action())[0][OBS_PIXELS] for _ in range(3)]
    for together, solo in zip(frames["drawer"], replay, strict=True):
        np.testing.assert_array_equal(together, solo)
    assert not np.array_equal(frames["drawer"][0], frames["button"][0])
