"""Chained recall targets (``AERRPolicy(recall_chain=...)``): an update reaches its past frame as recall does."""

import numpy as np
import pytest
import torch as th

from sb3_aerr import SAC, AERRReplayBuffer
from sb3_aerr.common.torch_layers import RECALL_CHAINS
from sb3_aerr.memory.recall import recall
from tests.test_no_bptt import assert_graph_reaches_parameters_only
from tests.test_recall_targets import ACT_SPACE, IMAGE_SPACE, image_recall_model
from tests.test_settings import tiny_image_model


def chain_buffer(recall_draw: str = "steps") -> AERRReplayBuffer:
    """One env, 12 rows, lags (1, 2, 4), obs_lags (1, 4); add k's frame is filled with k; k = 7 starts episode 2."""
    buffer = AERRReplayBuffer(
        12, IMAGE_SPACE, ACT_SPACE, latent_dim=1, lags=(1, 2, 4), obs_lags=(1, 4), device="cpu", recall_draw=recall_draw
    )
    for k in range(15):
        buffer.stage_latents(np.zeros((1, 1), dtype=np.float32))
        frame = np.full((1, 1, 36, 36), k, dtype=np.uint8)
        buffer.add(frame, frame + 1, np.zeros((1, 1)), np.zeros(1), np.array([k == 6]), [{}])
    return buffer  # rows hold k = [12, 13, 14, 3, 4, ..., 11]; k = 7 starts the second episode


def test_steps_draw_any_step_back_stored_in_the_same_episode():
    buffer = chain_buffer()
    np.random.seed(0)
    # t = k 13 (row 1: all of 1-4 back stored), 9 (row 9: 2 back is k 7, the start), 7 (row 7: the start),
    # 4 (row 4: k 3 is stored, k 2 and before overwritten)
    rows = np.repeat(np.array([1, 9, 7, 4]), 200)
    s = buffer.get_steps(rows, np.zeros_like(rows))
    assert s.past_image_steps is not None and s.past_images is not None and s.past_images_known is not None
    steps, known = s.past_image_steps.numpy(), s.past_images_known.numpy()
    k = buffer.row_counter[rows]  # the add that wrote t
    frames = s.past_images["obs"][:, 0, 0, 0].numpy()
    drawn = known == 1
    np.testing.assert_array_equal(drawn, k != 7)  # at an episode's start there is no past frame
    np.testing.assert_array_equal(frames[drawn], (k - steps)[drawn])  # the frame of t - s
    np.testing.assert_array_equal(frames[~drawn], 0)
    assert set(steps[k == 13]) == {1, 2, 3, 4}  # every step back, not only the lags (1, 4)
    assert set(steps[k == 9]) == {1, 2}  # not across the episode start
    assert set(steps[k == 4]) == {1}  # not into overwritten rows


def test_lags_draw_keeps_the_obs_lags_and_gives_their_steps():
    buffer = chain_buffer("lags")
    rows = np.repeat(np.array([1]), 100)
    s = buffer.get_steps(rows, np.zeros_like(rows))
    assert s.past_image_steps is not None and s.past_image_lags is not None
    np.testing.assert_array_equal(s.past_image_steps.numpy(), np.array((1, 4))[s.past_image_lags.numpy()])
    assert set(s.past_image_steps.numpy()) == {1, 4}


def test_bad_recall_draw_is_refused():
    with pytest.raises(ValueError, match="recall_draw"):
        chain_buffer("all")


@pytest.mark.parametrize("jump", [True, False])
def test_chain_latents_follow_the_path_of_recall(jump):
    model = tiny_image_model(obs_lags="lags", recall_chain="both")
    aerr = model.policy.aerr
    z = th.randn(1, aerr.latent_dim)
    with th.no_grad():
        recalled = recall(model, z.numpy(), max_steps=13, jump=jump, stop_at_first=False)
        steps = th.arange(14)
        chained = aerr.recall_chain_latents(z.expand(14, -1), steps, th.full((14,), jump))
    np.testing.assert_allclose(chained.numpy(), recalled.latents[0], rtol=1e-5, atol=1e-5)
    assert not np.allclose(recalled.latents[0, 13], recalled.latents[0, 0])  # the hops moved it


def test_chained_recall_decodes_the_chain_and_trains_it_without_bptt():
    model = image_recall_model(recall_chain="both")
    model.eval()  # no sampling noise in what we compare
    obs = th.randint(0, 256, (4, 1, 36, 36), dtype=th.uint8)
    context = th.randn(4, 3, 3)
    steps = th.tensor([3, 4, 3, 2])
    out = model(obs, th.zeros(4, 1), th.zeros(4, 1), context, th.ones(4, 3), recall_steps=steps[:3])
    assert out.recalled_images is not None and out.recalled_images["obs"].shape == (3, 1, 36, 36)
    jump = th.tensor([True, True, False])  # "both": the first half (rounded up) jumps, the others step
    expected = model.decode_images(model.recall_chain_latents(out.latents[:3], steps[:3], jump))["obs"]
    th.testing.assert_close(out.recalled_images["obs"], expected)
    stepped = model.decode_images(model.recall_chain_latents(out.latents[:3], steps[:3], th.zeros(3, dtype=th.bool)))
    assert not th.allclose(out.recalled_images["obs"][0], stepped["obs"][0])  # 3 = 2 + 1 jumps, 1 + 1 + 1 steps
    assert_graph_reaches_parameters_only(out.recalled_images["obs"], model)  # the context stays data: no BPTT
    out.recalled_images["obs"].sum().backward()
    assert model.lag_head.weight.grad is not None and model.lag_head.weight.grad.abs().sum() > 0
    assert model.trunk.linear[0].weight.grad is not None and model.trunk.linear[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="recall_steps"):  # a lag position is not a step back
        model(obs, th.zeros(4, 1), th.zeros(4, 1), context, th.ones(4, 3), th.tensor([0, 1]))
    assert model(obs, th.zeros(4, 1), th.zeros(4, 1), context, th.ones(4, 3)).recalled_images is None  # not asked


@pytest.mark.parametrize("chain", [c for c in RECALL_CHAINS if c != "none"])
def test_chained_recall_trains_saves_and_loads(chain, tmp_path):
    model = tiny_image_model(obs_lags="lags", likelihood="calibrated_dims", recall_chain=chain)
    assert model.replay_buffer.recall_draw == "steps"
    model.learn(60)
    assert np.isfinite(model.logger.name_to_value["aerr/recall_image"])
    model.save(tmp_path / "m")
    loaded = SAC.load(tmp_path / "m", device="cpu")
    assert loaded.policy.aerr.recall_chain == chain


def test_bad_recall_chain_is_refused():
    with pytest.raises(ValueError, match="recall_chain must be one of"):
        tiny_image_model(obs_lags="lags", recall_chain="sideways")
    with pytest.raises(ValueError, match="needs an image part and obs_lags"):
        SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, device="cpu", policy_kwargs={"recall_chain": "jump"})
    with pytest.raises(ValueError, match="recall_draw"):
        SAC(
            "AERRPolicy",
            tiny_image_model().env,
            buffer_size=500,
            device="cpu",
            policy_kwargs={"recall_chain": "jump"},
            replay_buffer_kwargs={"recall_draw": "lags"},
        )


def test_a_chained_default_leaves_older_files_with_one_hop(tmp_path, monkeypatch):
    from sb3_aerr.sac import policies
    from sb3_aerr.sac.sac import AERR_SAVE_FORMAT
    from tests.test_predictive_targets import as_older_format

    assert policies.IMAGE_DEFAULTS["recall_chain"] == "none"  # one hop (docs/results/recall, section 16)
    monkeypatch.setitem(policies.IMAGE_DEFAULTS, "recall_chain", "both")  # a version whose default chains
    model = tiny_image_model(obs_lags="lags")
    assert model.policy.aerr.recall_chain == "both" and model.replay_buffer.recall_draw == "steps"
    assert model.policy_kwargs["recall_chain"] == "both" and model.aerr_save_format == AERR_SAVE_FORMAT
    without = tiny_image_model(obs_lags=())  # no past frames: nothing to chain
    assert without.policy.aerr.recall_chain == "none" and without.replay_buffer.recall_draw == "lags"
    model.save(tmp_path / "new.zip")
    assert SAC.load(tmp_path / "new.zip", device="cpu").policy.aerr.recall_chain == "both"  # recorded
    as_older_format(tmp_path / "new.zip", tmp_path / "format4.zip", 4, ("recall_chain",), ("recall_draw",))
    old = SAC.load(tmp_path / "format4.zip", device="cpu")  # built with one hop, before chains
    assert old.policy.aerr.recall_chain == "none" and old.policy_kwargs["recall_chain"] == "none"
    params = dict(model.policy.named_parameters())
    for name, value in old.policy.named_parameters():
        th.testing.assert_close(value, params[name])
