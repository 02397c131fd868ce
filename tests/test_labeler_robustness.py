"""The robustness command end to end on a few first-principles recordings (the committed figures come
from `ucmr-labeler-robustness` at its defaults)."""

import dataclasses
import json

import numpy as np

from data_tools import labeler_robustness as rob
from ucmr_policy.constants import NOISE, POUR_IN


def test_trimmed_recordings_are_pours_with_only_short_quiet_ends():
    """What makes the source a test of the noise floor: pour-in only, typically under 10 % of it quiet
    (where a floor at the 10th percentile of window levels lands inside the pour)."""
    r = rob.vessels(6, seed=1, sample_rate=rob.DEFAULT_SAMPLE_RATE, trimmed=True)
    assert set(np.unique(r.truth)) == {NOISE, POUR_IN}
    quiet = np.array([(r.truth[r.episode == e] == NOISE).mean() for e in np.unique(r.episode)])
    assert (quiet > 0).all() and quiet.max() < 0.15 and np.median(quiet) < 0.10


def test_the_command_scores_held_out_recordings_and_writes_its_files(tmp_path):
    cfg = rob.RobustnessConfig(
        sources=["trimmed"], presets=["clean", "phone"], cross=["clean->phone"], snr_db=[20.0], rt60_s=[0.4],
        vessel_recordings=4, out=str(tmp_path / "r.json"), figure=str(tmp_path / "r.png"),
    )  # fmt: skip
    out = rob.run(cfg)
    assert json.loads((tmp_path / "r.json").read_text())["sources"] == json.loads(json.dumps(out["sources"]))
    assert (tmp_path / "r.png").stat().st_size > 0
    trimmed = out["sources"]["trimmed"]
    assert trimmed["presets"]["clean"]["accuracy"] >= 0.9
    assert set(trimmed["cross"]) == {"clean->phone"} and set(trimmed["snr"]) == {"20.0"}
    assert out["targets"]["clean"]["met"] == {"trimmed": trimmed["presets"]["clean"]["accuracy"] >= 0.95}


def test_the_real_pours_are_their_own_source(tmp_path):
    """The real clips carry no window truth: what is scored is the trimmed phone clip's pour-in share and
    every clip's pour-out share, fitted on the clips and applied from each source's clean labeler."""
    from data_tools.real_pours import real_pours_dir

    if real_pours_dir() is None:
        import pytest

        pytest.skip("no real pour recordings (tests/data/real_pours/)")
    cfg = rob.RobustnessConfig(
        sources=["trimmed"], presets=["clean"], cross=[], snr_db=[], rt60_s=[], vessel_recordings=4,
        out=str(tmp_path / "r.json"), figure=str(tmp_path / "r.png"),
    )  # fmt: skip
    real = rob.run(cfg)["real"]
    assert set(real["applied_from"]) == {"trimmed"}
    own = real["fitted_on_real"]
    assert len(own["clips"]) == 9 and own["trimmed_pour_in_met"] and own["pour_out_met"]
    phone = own["clips"]["sound_of_water_example.mp4"]
    assert phone["pour_in"] >= 0.9 and abs(sum(phone.values()) - 1) < 1e-9
    assert rob.run(dataclasses.replace(cfg, real_clips=False))["real"] == {"skipped": "real_clips=false"}
