"""The robustness command end to end on a few first-principles recordings (the committed figures come
from `ucmr-labeler-robustness` at its defaults)."""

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
