"""Actor distributions and the POCA critic: shapes, masking, counterfactual structure."""

import math

import numpy as np
import pytest
import torch

from lcx_train.networks import Actor, PocaCritic, ResidualSelfAttention, SimpleVisualEncoder
from lcx_train.spaces import OBS_SHAPE


def obs(b, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand((b, *OBS_SHAPE), generator=g) < 0.05).float()


def test_encoder_shapes_paper_size():
    enc = SimpleVisualEncoder(256)
    assert enc.flat == 32 * 2 * 2
    assert enc(obs(3)).shape == (3, 256)
    actor = Actor(256, 2)
    n = sum(p.numel() for p in actor.parameters())
    assert 150_000 < n < 200_000, n


def test_log_prob_and_entropy_match_torch_distributions():
    torch.manual_seed(0)
    actor = Actor(32, 2)
    o = obs(5)
    mu, ls, probs = actor.dist(o)
    cont, disc, lp = actor.act(o)
    lp2, ent = Actor.log_prob_entropy(mu, ls, probs, cont, disc)
    np.testing.assert_allclose(lp.numpy(), lp2.detach().numpy(), rtol=1e-5)
    normal = torch.distributions.Normal(mu, torch.exp(ls))
    cat = torch.distributions.Categorical(probs=probs)
    np.testing.assert_allclose(lp2[:, :3].detach().numpy(), normal.log_prob(cont).detach().numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(lp2[:, 3].detach().numpy(), cat.log_prob(disc).detach().numpy(), rtol=1e-4, atol=1e-5)
    want_ent = normal.entropy().sum(-1) + cat.entropy()
    np.testing.assert_allclose(ent.detach().numpy(), want_ent.detach().numpy(), rtol=1e-4)


def test_action_mask_forbids_observe():
    actor = Actor(32, 2)
    masks = torch.tensor([[1.0, 0.0]] * 4)
    _, _, probs = actor.dist(obs(4), masks)
    assert torch.all(probs[:, 1] == 0)
    for _ in range(5):
        _, d, _ = actor.act(obs(4), masks)
        assert torch.all(d == 0)


def test_env_action_is_mlagents_clip():
    x = torch.tensor([[-9.0, 0.0, 1.5]])
    np.testing.assert_allclose(Actor.env_action(x).numpy(), [[-1.0, 0.0, 0.5]])


def test_attention_masks_out_absent_entities():
    torch.manual_seed(0)
    att = ResidualSelfAttention(16, 4)
    x = torch.randn(2, 4, 16)
    absent = torch.tensor([[0, 0, 1, 1], [0, 0, 0, 0]], dtype=torch.float32)
    out = att(x, absent)
    x2 = x.clone()
    x2[0, 2:] = torch.randn(2, 16) * 100  # change only the absent entities
    out2 = att(x2, absent)
    torch.testing.assert_close(out[0], out2[0])
    # same as attending over the two present ones alone
    torch.testing.assert_close(out[0], att(x[:1, :2], torch.zeros(1, 2))[0], atol=1e-5, rtol=1e-5)


def test_critic_value_and_baseline_shapes_and_structure():
    torch.manual_seed(0)
    b, n = 3, 4
    critic = PocaCritic(32, 2, max_agents=n)
    o = torch.stack([obs(n, s) for s in range(b)])  # [B, N, *OBS_SHAPE]
    cont = torch.randn(b, n, 3)
    disc = torch.randint(0, 2, (b, n))
    absent = torch.zeros(b, n)
    enc = critic.encode(o)
    assert enc.shape == (b, n, 32)
    v = critic.value(enc, absent)
    assert v.shape == (b,)
    base = critic.baseline(enc, cont, disc, absent)
    assert base.shape == (b, n)
    # the value is invariant to the order of the agents
    perm = torch.tensor([2, 0, 3, 1])
    torch.testing.assert_close(critic.value(enc[:, perm], absent), v, atol=1e-5, rtol=1e-5)
    # baseline_i is counterfactual: it does not see agent i's own action ...
    cont2 = cont.clone()
    cont2[:, 0] += 5.0
    disc2 = disc.clone()
    disc2[:, 0] = 1 - disc2[:, 0]
    base2 = critic.baseline(enc, cont2, disc2, absent)
    torch.testing.assert_close(base2[:, 0], base[:, 0])
    # ... but every group-mate's baseline does
    assert torch.all((base2[:, 1:] - base[:, 1:]).abs() > 0)


def test_critic_absent_agents_are_padded_out():
    torch.manual_seed(1)
    critic = PocaCritic(32, 2, max_agents=4)
    o = torch.stack([obs(4, 7)])
    enc = critic.encode(o)
    absent = torch.tensor([[0.0, 0.0, 0.0, 1.0]])
    cont = torch.randn(1, 4, 3)
    disc = torch.zeros(1, 4, dtype=torch.long)
    v = critic.value(enc, absent)
    b = critic.baseline(enc, cont, disc, absent)
    enc2 = enc.clone()
    enc2[:, 3] = 50.0
    cont2 = cont.clone()
    cont2[:, 3] = -7.0
    torch.testing.assert_close(critic.value(enc2, absent), v)
    torch.testing.assert_close(critic.baseline(enc2, cont2, disc, absent)[:, :3], b[:, :3])
    # the normalised agent count is a feature: 3 of 4 present differs from all 4
    assert not torch.allclose(critic.value(enc, torch.zeros(1, 4)), v)
    assert math.isfinite(v.item())


def test_gradients_reach_both_networks():
    critic = PocaCritic(32, 2, max_agents=2)
    actor = Actor(32, 2)
    o = torch.stack([obs(2, 3)])
    enc = critic.encode(o)
    base = critic.baseline(enc, torch.zeros(1, 2, 3), torch.zeros(1, 2, dtype=torch.long), torch.zeros(1, 2))
    loss = critic.value(enc, torch.zeros(1, 2)).sum() + base.sum()
    mu, ls, probs = actor.dist(o[0])
    loss = loss + mu.sum() + ls.sum() + probs[:, 1].sum()
    loss.backward()
    assert all(p.grad is not None for p in critic.parameters())
    assert all(p.grad is not None for p in actor.parameters())


@pytest.mark.parametrize("n", [1, 3])
def test_critic_any_group_size(n):
    critic = PocaCritic(16, 1, max_agents=n)
    enc = critic.encode(torch.stack([obs(n)]))
    assert critic.baseline(enc, torch.zeros(1, n, 3), torch.zeros(1, n, dtype=torch.long), torch.zeros(1, n)).shape == (1, n)


@pytest.mark.parametrize("padded", [False, True])
def test_the_joint_value_and_baseline_equal_ml_agents_form_with_gradients(padded):
    torch.manual_seed(3)
    b, n = 5, 4
    critic = PocaCritic(32, 2, max_agents=n)
    enc = torch.randn(b, n, 32, requires_grad=True)
    cont = torch.randn(b, n, 3)
    disc = torch.randint(0, 2, (b, n))
    absent = torch.zeros(b, n)
    if padded:
        absent[1, 3] = 1.0  # an agent padded out
    results = []
    # ML-Agents' form (value() and baseline(): attention over all N x N tokens), then the joint pass
    forms = [lambda: (critic.value(enc, absent), critic.baseline(enc, cont, disc, absent)),
             lambda: critic.value_and_baseline(enc, cont, disc, absent)]
    for form in forms:
        critic.zero_grad()
        enc.grad = None
        v, base = form()
        (0.7 * v.sum() + (base * torch.arange(1.0, n + 1)).sum()).backward()
        grads = [p.grad.clone() for p in critic.parameters() if p.grad is not None]
        results.append((v.detach(), base.detach(), enc.grad.clone(), grads))
    (va, ba, ga, wa), (vj, bj, gj, wj) = results
    torch.testing.assert_close(vj, va, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(bj, ba, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(gj, ga, atol=1e-5, rtol=1e-5)
    assert len(wj) == len(wa) == len(list(critic.parameters())) - 6  # the encoder's parameters get no gradient
    for x, y in zip(wj, wa, strict=True):
        torch.testing.assert_close(x, y, atol=1e-5, rtol=1e-5)
    # and the baseline does depend on the other agents' actions (the comparison above is not vacuous)
    other = cont.clone()
    other[:, 1] += 1.0
    assert not torch.allclose(critic.value_and_baseline(enc, other, disc, absent)[1][:, 0], bj[:, 0])


def test_the_encoders_second_convolution_is_conv2d_in_either_memory_layout():
    torch.manual_seed(5)
    enc = SimpleVisualEncoder(32)
    x = torch.rand(6, *OBS_SHAPE)
    y = torch.nn.functional.leaky_relu(enc.conv1(x), 0.01)
    want = torch.flatten(enc.conv2(y), 1)
    torch.testing.assert_close(enc._conv2(y), want, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(enc._conv2(y.contiguous(memory_format=torch.channels_last)), want, atol=1e-5, rtol=1e-5)


def _written_out_layer_norm(x):
    """ML-Agents' LayerNorm as it writes it: (x - mean) / sqrt(var + 1e-5), biased variance, no affine."""
    mean = x.mean(-1, keepdim=True)
    var = ((x - mean) ** 2).mean(-1, keepdim=True)
    return (x - mean) / torch.sqrt(var + 1e-5)


def test_the_fused_layer_norm_is_the_written_out_one():
    from lcx_train.networks import LayerNorm

    x = torch.randn(6, 5, 256, requires_grad=True)
    outs = []
    for norm in (_written_out_layer_norm, LayerNorm()):
        x.grad = None
        y = norm(x)
        (y * torch.arange(256.0)).sum().backward()
        outs.append((y.detach(), x.grad.clone()))
    torch.testing.assert_close(outs[1][0], outs[0][0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(outs[1][1], outs[0][1], atol=1e-4, rtol=1e-4)
