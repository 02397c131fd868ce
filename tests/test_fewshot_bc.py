"""The few-shot BC policy (EC² A.3): its head's shape, its representations, the instruction, save/load."""

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from torch import nn

from ucmr_policy.fewshot.ec2 import EC2Config, EC2Model
from ucmr_policy.fewshot.policies.fewshot_bc import FewShotBCConfig, FewShotBCPolicy

EC2 = EC2Config(
    backbone="resnet_small", image_size=16, frame_dim=16, video_frames=6, max_tokens=3, vocab_size=8,
    layers=1, heads=2, width=32, dropout=0.0, kept_frames=3, history=4, language_dim=12,
)  # fmt: skip
R3M = {"backbone": "resnet_small", "image_size": 16, "lang_dim": 12}
BCZ = {"backbone": "resnet_small", "video_backbone": "resnet_small", "image_size": 16, "task_dim": 8,
       "lang_dim": 12, "video_frames": 4, "video_hidden": 8, "proprio_dim": 4, "action_dim": 4}  # fmt: skip


def policy(representation="ec2", prompt_kind="language", **kw) -> FewShotBCPolicy:
    torch.manual_seed(0)
    if representation == "ec2":
        rep_cfg, history = dataclasses.asdict(EC2), EC2.history
    else:
        rep_cfg, history = {"bcz": BCZ}.get(representation, R3M), 1
    cfg = FewShotBCConfig(representation=representation, representation_config=rep_cfg, prompt_kind=prompt_kind,
                          language_dim=12, history=history, device="cpu", **kw)  # fmt: skip
    cfg.default_features((3, 16, 16), state_dim=4, action_dim=4)
    return FewShotBCPolicy(cfg)


def batch(n=8, history=None):
    shape = (n, history, 3, 16, 16) if history else (n, 3, 16, 16)
    return {
        "observation.image": torch.rand(shape),
        "observation.state": torch.randn(n, 4),
        "action": torch.rand(n, 4) * 2 - 1,
    }


def test_the_head_is_batchnorm_then_an_mlp_256_256():
    """A.3: "a 2-layer MLP with hidden sizes [256, 256] preceded by a batch normalization layer"."""
    p = policy()
    kinds = [type(m) for m in p.head]
    assert kinds == [nn.BatchNorm1d, nn.Linear, nn.Tanh, nn.Linear, nn.Tanh, nn.Linear]
    assert p.head[0].num_features == EC2.width + 4  # concat(m_t, proprioception)
    assert [p.head[i].out_features for i in (1, 3, 5)] == [256, 256, 4]


def test_only_the_head_and_the_instruction_layer_train():
    ec2, r3m = policy("ec2"), policy("r3m")
    assert {id(q) for q in ec2.get_optim_params()} == {id(q) for q in ec2.head.parameters()}
    trainable = {id(q) for q in r3m.get_optim_params()}
    assert trainable == {id(q) for q in [*r3m.head.parameters(), *r3m.representation.instruction.parameters()]}
    before = {k: v.clone() for k, v in ec2.representation.model.state_dict().items()}
    ec2.train()
    opt = torch.optim.Adam(ec2.get_optim_params(), lr=1e-2)
    for _ in range(3):
        loss, _ = ec2.forward(batch(history=EC2.history))
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = ec2.representation.model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # BatchNorm statistics included


def test_bc_fits_a_few_demonstrations_and_forward_is_the_head_on_the_representation():
    """The head trains on precomputed representations (what a frozen representation allows); forward,
    what lerobot-train calls, is the same loss from raw frames."""
    p = policy("r3m").train()
    b = batch(32)
    b["action"] = torch.tanh(b["observation.state"] @ torch.randn(4, 4))  # actions follow the proprioception
    loss, _ = p.forward(b)
    representation = p.represent(b["observation.image"]).detach()
    assert torch.allclose(loss, ((p.act(representation, b["observation.state"]) - b["action"]) ** 2).mean())
    opt = torch.optim.Adam(p.get_optim_params(), lr=1e-3)
    losses = []
    for _ in range(150):
        loss = ((p.act(representation, b["observation.state"]) - b["action"]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0]


def test_the_instruction_prompts_the_ec2_representation():
    p = policy("ec2").eval()
    frames = torch.rand(2, EC2.history, 3, 16, 16)
    p.set_instruction(sentence=torch.randn(12))
    first = p.represent(frames)
    p.set_instruction(sentence=torch.randn(12))
    assert not torch.allclose(first, p.represent(frames))
    video = policy("ec2", prompt_kind="video").eval()
    video.set_instruction(video=torch.rand(3 * EC2.video_frames, 3, 16, 16))  # a demo longer than the window
    assert video.representation.prompt.sum(-1).tolist() == [1.0] * EC2.max_tokens  # one-hot message tokens


def _film_on(p: FewShotBCPolicy) -> None:
    """A trained-like BC-Z trunk: a fresh one's FiLM generators are zero (the plain ResNet)."""
    g = torch.Generator().manual_seed(1)
    for gen in p.representation.encoder.trunk.film.values():
        gen.weight.data = 0.5 * torch.randn(gen.weight.shape, generator=g)


def test_the_instruction_conditions_bczs_frame_features_through_its_task_embedding():
    p = policy("bcz").eval()
    _film_on(p)
    frames = torch.rand(3, 3, 16, 16)
    sentence = torch.randn(12)
    p.set_instruction(sentence=sentence)
    encoder = p.representation.encoder
    assert torch.allclose(p.representation.prompt, encoder.task_from_language(sentence[None])[0])
    first = p.representation.per_frame(frames)
    assert torch.allclose(first, encoder(frames, encoder.task_from_language(sentence[None]).expand(3, -1)))
    p.set_instruction(sentence=torch.randn(12))
    assert not torch.allclose(first, p.representation.per_frame(frames), atol=1e-4)
    assert p.representation.conditions_frames and not policy("r3m").representation.conditions_frames
    video = policy("bcz", prompt_kind="video").eval()
    demo = torch.rand(10, 3, 16, 16)
    video.set_instruction(video=demo)
    expected = video.representation.encoder.task_from_video(demo[None])[0]
    assert torch.allclose(video.representation.prompt, expected)


@pytest.mark.parametrize("representation", ["ec2", "r3m", "bcz"])
def test_a_video_instruction_leaves_the_frozen_model_as_it_was_and_is_deterministic(representation):
    """A new policy is in training mode; its video prompt must still come from the frozen model in eval
    mode (no sampled message, no moved BatchNorm statistics: the demos are encoded without them)."""
    p = policy(representation, prompt_kind="video")
    assert p.training
    before = {k: v.clone() for k, v in p.representation.frozen.state_dict().items()}
    video = torch.rand(12, 3, 16, 16)
    p.set_instruction(video=video)
    first = p.representation.prompt.clone()
    p.set_instruction(video=video)
    assert torch.equal(first, p.representation.prompt)
    after = p.representation.frozen.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before), [
        k for k in before if not torch.equal(before[k], after[k])
    ]
    assert not p.representation.frozen.training


def test_select_action_keeps_the_history_and_reset_clears_it():
    p = policy("ec2").eval()
    p.set_instruction(sentence=torch.randn(12))
    frames = [torch.rand(1, 3, 16, 16) for _ in range(6)]
    state = torch.randn(1, 4)
    p.reset()
    for f in frames:
        action = p.select_action({"observation.image": f, "observation.state": state})
    assert action.shape == (1, 4)
    expected = p.act(p.represent(torch.stack(frames[-EC2.history :], dim=1)), state)
    assert torch.allclose(action, expected)
    p.reset()
    first = p.select_action({"observation.image": frames[0], "observation.state": state})
    assert torch.allclose(first, p.act(p.represent(frames[0][:, None].expand(-1, EC2.history, -1, -1, -1)), state))


@pytest.mark.parametrize("representation,prompt_kind", [("ec2", "video"), ("r3m", "language"), ("bcz", "video")])
def test_save_then_load_gives_identical_actions(tmp_path, representation, prompt_kind):
    p = policy(representation, prompt_kind).eval()
    if representation == "bcz":
        _film_on(p)
    if prompt_kind == "video":
        p.set_instruction(video=torch.rand(EC2.video_frames, 3, 16, 16))
    else:
        p.set_instruction(sentence=torch.randn(12))
    p.save_folder(tmp_path / "policy")
    loaded = FewShotBCPolicy.from_pretrained(str(tmp_path / "policy")).eval()
    b = batch(3, history=EC2.history if representation == "ec2" else None)
    assert torch.equal(p.act(p.represent(b["observation.image"]), b["observation.state"]),
                       loaded.act(loaded.represent(b["observation.image"]), b["observation.state"]))  # fmt: skip


def test_a_trained_ec2_model_loads_into_the_policy_and_bad_input_is_named():
    p = policy("ec2")
    trained = EC2Model(EC2)
    p.load_representation_weights(trained)
    assert torch.equal(p.representation.model.lm.latent_in.weight, trained.lm.latent_in.weight)
    with pytest.raises(ValueError, match="do not fit"):
        p.load_representation_weights(EC2Model(dataclasses.replace(EC2, width=64)))
    with pytest.raises(ValueError, match=r"a language instruction is a \(12,\) sentence embedding"):
        p.set_instruction(sentence=torch.randn(5))
    with pytest.raises(ValueError, match="one .T, 3, H, W. demonstration video"):
        policy("ec2", prompt_kind="video").set_instruction(video=torch.rand(2, 6, 3, 16, 16))
    with pytest.raises(ValueError, match="representation must be one of.*history must be 1"):
        FewShotBCConfig(representation="clip", history=3)


@pytest.mark.parametrize("representation", ["ec2", "r3m", "bcz"])
def test_per_frame_encodings_combined_are_the_representation_of_the_frames(representation):
    """What lets rollouts and demos encode each frame once: combine(per_frame) == forward."""
    p = policy(representation).eval()
    history = EC2.history if representation == "ec2" else 1
    frames = torch.rand(2, history, 3, 16, 16)
    encoded = p.representation.per_frame(frames.flatten(0, 1)).view(2, history, -1)
    assert torch.allclose(p.representation.combine(encoded), p.represent(frames), atol=1e-6)


def test_lerobot_train_then_lerobot_eval_on_a_metaworld_task(tmp_path):
    """The LeRobot path: `lerobot-train --policy.type=fewshot_bc` on a BC demo dataset (the representation
    read from its saved directory, the instruction embedded at construction), then `lerobot-eval` of the
    saved folder in the MetaWorld env plugin."""
    import subprocess
    import sys

    pytest.importorskip("metaworld", reason="MetaWorld is installed by the Makefile (pip --no-deps)")
    from data_tools.bc_demos import BCDemosConfig, make_task_demos
    from ucmr_policy.fewshot.r3m import R3MConfig, R3MEncoder
    from ucmr_policy.fewshot.sentence import load_sentence_encoder

    make_task_demos(BCDemosConfig(tasks=["reach-v3"], demos=2, root=str(tmp_path / "demos"), horizon=55,
                                  image_size=32, progress=False), "reach-v3")  # fmt: skip
    torch.manual_seed(0)
    r3m = R3MEncoder(R3MConfig(backbone="resnet_small", image_size=32)).eval()
    r3m.save_pretrained(tmp_path / "r3m")
    out = tmp_path / "train"
    cli = Path(sys.executable).parent / "lerobot-train"
    cmd = [str(cli), "--policy.type=fewshot_bc", "--policy.representation=r3m",
           f"--policy.representation_path={tmp_path / 'r3m'}", "--policy.instruction=reach the goal position",
           "--policy.device=cpu", "--policy.push_to_hub=false", "--dataset.repo_id=local/reach",
           f"--dataset.root={tmp_path / 'demos' / 'reach-v3'}", "--steps=3", "--batch_size=4", "--save_freq=3",
           "--log_freq=1", "--num_workers=0", f"--output_dir={out}", "--wandb.enable=false"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    saved = FewShotBCPolicy.from_pretrained(str(out / "checkpoints" / "last" / "pretrained_model"))
    assert saved.config.representation_config["backbone"] == "resnet_small"
    expected = load_sentence_encoder().encode("reach the goal position")[0]
    assert torch.allclose(saved.representation.prompt, expected)
    for name, value in r3m.state_dict().items():
        assert torch.equal(saved.representation.encoder.state_dict()[name], value), name
    evaluated = tmp_path / "eval"
    policy_dir = out / "checkpoints" / "last" / "pretrained_model"
    cmd = [str(Path(sys.executable).parent / "lerobot-eval"), f"--policy.path={policy_dir}",
           "--env.type=ucmr_metaworld", "--env.task=reach-v3", "--env.image_size=32", "--env.horizon=20",
           "--eval.n_episodes=1", "--eval.batch_size=1", "--policy.device=cpu",
           f"--output_dir={evaluated}"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    info = json.loads((evaluated / "eval_info.json").read_text())
    assert len(info["per_task"][0]["metrics"]["successes"]) == 1
