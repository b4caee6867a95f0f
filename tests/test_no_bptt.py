"""No backpropagation through time: an update sees single time steps and its context is data."""

import numpy as np
import pytest
import torch as th

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import BitMemoryEnv

TINY = dict(latent_dim=8, encoder_net_arch=[16], decoder_net_arch=[16], prior_net_arch=[16], net_arch=[16])


def filled_model(lags, **kwargs) -> SAC:
    model = SAC(
        AERRPolicy,
        BitMemoryEnv(episode_length=40),
        learning_starts=200,
        buffer_size=1000,
        batch_size=32,
        seed=0,
        policy_kwargs=dict(TINY, lags=lags, **kwargs),
        device="cpu",
    )
    model.learn(200)  # warm-up only: the buffer fills, no update yet
    return model


def capture_samples(model: SAC) -> list:
    captured = []
    get_steps = model.replay_buffer.get_steps  # train() samples the rows, then gathers them here

    def spy(*args, **kwargs):
        captured.append(get_steps(*args, **kwargs))
        return captured[-1]

    model.replay_buffer.get_steps = spy
    return captured


@pytest.mark.parametrize(
    "sac_input, critic_input",
    [("latent", None), ("latent_recall", None), ("latent_past", None), ("latent", "latent_recall")],
)
@pytest.mark.parametrize("lags", [(1,), (1, 2, 4, 8, 16, 32)])
def test_one_update_runs_each_network_on_single_steps(lags, sac_input, critic_input):
    model = filled_model(lags, sac_input=sac_input, critic_input=critic_input)
    aerr = model.policy.aerr
    calls: dict[str, list[tuple[int, ...]]] = {"trunk": [], "posterior": [], "decoder": []}
    decoder_grad: list[bool] = []  # whether each decode builds a graph
    hooks = [
        aerr.trunk.register_forward_hook(lambda m, i, o: calls["trunk"].append(tuple(i[0].shape))),
        aerr.posterior.register_forward_hook(lambda m, i, o: calls["posterior"].append(tuple(i[0].shape))),
        aerr.decoder_torso.register_forward_hook(lambda m, i, o: calls["decoder"].append(tuple(i[0].shape))),
        aerr.decoder_torso.register_forward_hook(lambda m, i, o: decoder_grad.append(th.is_grad_enabled())),
    ]
    captured = capture_samples(model)
    model.train(gradient_steps=1, batch_size=32)
    for hook in hooks:
        hook.remove()
    # t with grad and t+1 without: two encoder passes and one decode with grad, whatever the longest lag
    assert calls["trunk"] == [(32, 3), (32, 3)]
    assert len(calls["posterior"]) == 2 and all(shape[0] == 32 for shape in calls["posterior"])
    # One decode trains the VAE. With the recall in SAC's input (the actor's or the critic's) it also reads the
    # recall of mu_t and of the bootstrap step's mu, decoded once each from the same single steps without a graph.
    recalls = 2 if {"latent_recall", "latent_past"} & {sac_input, critic_input} else 0
    assert calls["decoder"] == [(32, 8)] * (1 + recalls) and decoder_grad == [True] + [False] * recalls
    data = captured[0]
    for name in ("context", "next_context", "context_mask", "latents"):
        tensor = getattr(data, name)
        assert not tensor.requires_grad and tensor.grad is None, name


def test_context_with_a_graph_is_refused():
    model = filled_model((1, 2))
    data = model.replay_buffer.sample(8)
    context = data.context.clone().requires_grad_(True)
    with pytest.raises(AssertionError, match="replay data"):
        model.policy.aerr(data.observations, data.prev_actions, data.firsts, context, data.context_mask)


def graph_leaves(output: th.Tensor) -> set[int]:
    """The ids of the leaf tensors that ``output``'s autograd graph accumulates gradients into."""
    leaves, stack = set(), [output.grad_fn]
    while stack:
        fn = stack.pop()
        if fn is None:
            continue
        if hasattr(fn, "variable"):
            leaves.add(id(fn.variable))
        stack.extend(next_fn for next_fn, _ in fn.next_functions)
    return leaves


def assert_graph_reaches_parameters_only(output: th.Tensor, module: th.nn.Module) -> None:
    """No BPTT: every leaf a backward pass from ``output`` would reach is a parameter of ``module``."""
    leaves = graph_leaves(output)
    assert leaves and leaves <= {id(p) for p in module.parameters()}


def test_loss_gradient_does_not_reach_the_stored_latents():
    """Gradients of the loss land in the network parameters only; the buffer holds numpy data."""
    model = filled_model((1, 2, 4))
    data = model.replay_buffer.sample(16)
    out = model.policy.aerr(data.observations, data.prev_actions, data.firsts, data.context, data.context_mask)
    assert_graph_reaches_parameters_only(out.latents, model.policy.aerr)
    assert id(data.context) not in graph_leaves(out.latents)


def test_acting_memory_never_carries_a_graph():
    model = filled_model((1, 2))
    obs = np.zeros((1, 3), dtype=np.float32)
    _, state = model.policy.predict(obs, None, np.ones(1, bool))
    assert isinstance(state.latents, np.ndarray)
    latent = model.policy.encode_step(th.as_tensor(obs), state)
    assert latent.requires_grad  # outside no_grad the encoder builds a graph for this step only
    assert not th.as_tensor(state.latents).requires_grad
