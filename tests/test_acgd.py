"""ACGD's curriculum: difficulty follows the recent success rate, stays in [0, 1], sets the start."""

import json

import numpy as np
import pytest

from ucmr_policy.rl.acgd import Curriculum, CurriculumConfig


def feed(curriculum, success, n):
    for _ in range(n):
        curriculum.record(from_demo=True, success=success)


def test_difficulty_rises_on_success_falls_on_failure_and_stays_in_unit_interval():
    c = Curriculum(CurriculumConfig(step=0.3, window=5))
    feed(c, True, 4)
    assert c.update() == 0.0  # fewer than `window` episodes: no move yet
    feed(c, True, 1)
    assert c.update() == pytest.approx(0.3)
    for _ in range(5):
        c.update()
    assert c.difficulty == 1.0  # clipped
    feed(c, False, 5)
    assert c.update() == pytest.approx(0.7)
    for _ in range(5):
        c.update()
    assert c.difficulty == 0.0


def test_a_middling_success_rate_keeps_the_difficulty():
    c = Curriculum(CurriculumConfig(step=0.1, window=10, initial_difficulty=0.5))
    feed(c, True, 5)
    feed(c, False, 5)
    assert c.update() == 0.5


def test_easy_starts_lie_near_the_demo_end_and_hard_ones_near_its_start():
    rng = np.random.default_rng(0)
    easy, hard = Curriculum(), Curriculum(CurriculumConfig(initial_difficulty=1.0))
    easy_starts = [easy.sample_start(rng) for _ in range(200)]
    assert all(s is not None and s >= 0.85 for s in easy_starts)  # no regular starts yet at d = 0
    hard_starts = [hard.sample_start(rng) for _ in range(400)]
    demo_starts = [s for s in hard_starts if s is not None]
    assert all(s <= 0.1 for s in demo_starts)
    assert 0.4 < 1 - len(demo_starts) / len(hard_starts) < 0.6  # p_regular = 0.5 * d at d = 1


def test_regular_successes_raise_the_share_of_normal_starts():
    c = Curriculum(CurriculumConfig(initial_difficulty=0.2))
    before = c.p_regular()
    for _ in range(10):
        c.record(from_demo=False, success=True)
    assert c.p_regular() == pytest.approx(before + 0.5)


def test_curriculum_state_round_trips_through_json():
    c = Curriculum(CurriculumConfig(step=0.25, window=3))
    feed(c, True, 3)
    c.update()
    c.record(from_demo=False, success=True)
    restored = Curriculum(CurriculumConfig(step=0.25, window=3))
    restored.load_state_dict(json.loads(json.dumps(c.state_dict())))
    assert restored.state_dict() == c.state_dict()
    assert restored.update() == c.update()


def test_bad_curriculum_config_names_every_problem():
    with pytest.raises(ValueError, match="step.*window.*lower_below"):
        Curriculum(CurriculumConfig(step=0, window=0, lower_below=0.9, raise_above=0.1))


def test_a_curriculum_start_takes_the_demo_moment_and_counts_its_steps_as_taken(monkeypatch):
    """The trainer maps a start fraction f to the demo frame round(f * (frames - 1)) and to
    min(round(f * K), K - 1) elapsed macro steps of K; a regular start gets neither."""
    from types import SimpleNamespace

    from ucmr_policy.rl import train

    fractions = iter([0.5, None, 1.0])
    trainer = object.__new__(train.PolicyTrainer)
    trainer.cfg = SimpleNamespace(env=SimpleNamespace(num_envs=3), max_steps=10)
    trainer.curriculum = SimpleNamespace(sample_start=lambda rng: next(fractions))
    trainer.start_rng = np.random.default_rng(0)
    trainer.demo_states = [[f"frame{i}" for i in range(21)]]
    placed = {}
    monkeypatch.setattr(
        train, "set_start_states", lambda envs, states, steps: placed.update(states=states, steps=steps)
    )
    steps, from_demo = trainer._curriculum_starts(envs=None)
    assert placed["states"] == ["frame10", None, "frame20"]
    assert steps.tolist() == placed["steps"] == [5, 0, 9]  # the last moment still leaves one step to act
    assert from_demo.tolist() == [True, False, True]
