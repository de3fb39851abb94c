"""MA-POCA networks as ML-Agents (release 20+, mlagents.trainers.torch_entities) builds them.

- :class:`SimpleVisualEncoder`: Conv 16@8x8 s4, LeakyReLU, Conv 32@4x4 s2,
  LeakyReLU, Flatten, Dense(hidden), LeakyReLU ("simple" vis_encode_type).
- :class:`Actor`: encoder -> num_layers x [Dense(hidden), Swish] -> hybrid
  action head: Gaussian over 3 continuous actions (state-independent
  log sigma; the env gets clamp(a, -3, 3) / 3, as ML-Agents clips) and a
  categorical over the 2-way observe branch with action masks.
- :class:`PocaCritic`: its own encoder; value = attention over all present
  agents' encoded observations; baseline_i = attention over agent i's
  observation and its group-mates' (observation, action) pairs. Both share
  the residual self-attention block (4 heads, parameter-free LayerNorm,
  masked mean-pool), the normalised agent-count feature and the value head.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .spaces import N_CONT, N_DISC, OBS_SHAPE

EPSILON = 1e-7


def _linear(n_in, n_out, gain=1.0, init="kaiming"):
    lin = nn.Linear(n_in, n_out)
    if init == "kaiming":
        nn.init.kaiming_normal_(lin.weight, nonlinearity="linear")
    else:  # "normal" as ML-Agents' Initialization.Normal
        nn.init.normal_(lin.weight)
    lin.weight.data.mul_(gain)
    nn.init.zeros_(lin.bias)
    return lin


class Swish(nn.Module):
    """x * sigmoid(x), as F.silu computes it in one kernel (the export writes Sigmoid and Mul from the weights)."""

    def forward(self, x):
        return F.silu(x)


class LayerNorm(nn.Module):
    """ML-Agents' LayerNorm: no learned affine parameters, (x - mean) / sqrt(var + 1e-5) with the biased variance.

    ``F.layer_norm`` without weight and bias computes exactly that in one fused kernel (forward and backward), 11%
    of a minibatch step cheaper than the six elementwise ops written out (docs/training.md section 12)."""

    def forward(self, x):
        return F.layer_norm(x, x.shape[-1:], eps=1e-5)


class LinearEncoder(nn.Sequential):
    def __init__(self, n_in, num_layers, hidden, gain=1.0, init="kaiming"):
        layers = []
        for _ in range(num_layers):
            layers += [_linear(n_in, hidden, gain, init), Swish()]
            n_in = hidden
        super().__init__(*layers)


def conv_out(side, k, s):
    return (side - k) // s + 1


class SimpleVisualEncoder(nn.Module):
    def __init__(self, hidden=256, obs_shape=OBS_SHAPE):
        super().__init__()
        c, h, w = obs_shape
        s1h, s1w = conv_out(h, 8, 4), conv_out(w, 8, 4)
        s2h, s2w = conv_out(s1h, 4, 2), conv_out(s1w, 4, 2)
        self.conv1 = nn.Conv2d(c, 16, 8, 4)
        self.conv2 = nn.Conv2d(16, 32, 4, 2)
        self.flat = 32 * s2h * s2w
        self.dense = _linear(self.flat, hidden, gain=1.41)

    def forward(self, x):
        x = F.leaky_relu(self.conv1(x), 0.01)
        x = F.leaky_relu(self._conv2(x), 0.01)  # conv2 as one matrix product: the same numbers as nn.Conv2d
        return F.leaky_relu(self.dense(x), 0.01)

    def _conv2(self, x):
        """conv2, flattened as torch.flatten of its [K, 32, h, w] output, as one matrix product over the h x w
        patches of its input (oneDNN's backward of this small convolution is slower than the product's)."""
        conv = self.conv2
        k, s = conv.kernel_size[0], conv.stride[0]
        rows, cols = conv_out(x.shape[2], k, s), conv_out(x.shape[3], k, s)
        nhwc = x.permute(0, 2, 3, 1)
        patches = torch.stack([nhwc[:, r * s:r * s + k, c * s:c * s + k] for r in range(rows) for c in range(cols)], 1)
        w = conv.weight.permute(0, 2, 3, 1).reshape(conv.out_channels, -1)  # (out, ky, kx, in), as the patches
        y = patches.reshape(-1, w.shape[1]) @ w.t() + conv.bias  # [K * rows * cols, out]
        return y.view(x.shape[0], rows * cols, -1).transpose(1, 2).reshape(x.shape[0], -1)


def masked_probs(logits, mask):
    """ML-Agents' branch masking: softmax * mask, renormalised."""
    p = torch.softmax(logits, -1) * mask
    return p / p.sum(-1, keepdim=True)


class Actor(nn.Module):
    def __init__(self, hidden=256, num_layers=2):
        super().__init__()
        self.encoder = SimpleVisualEncoder(hidden)
        self.body = LinearEncoder(hidden, num_layers, hidden)
        self.mu = _linear(hidden, N_CONT, gain=0.2)
        self.log_sigma = nn.Parameter(torch.zeros(1, N_CONT))
        self.logits = _linear(hidden, N_DISC, gain=0.1)

    def hidden(self, obs):
        return self.body(self.encoder(obs))

    def dist(self, obs, masks=None):
        h = self.hidden(obs)
        mu = self.mu(h)
        log_sigma = torch.clamp(self.log_sigma, -20, 2).expand_as(mu)
        logits = self.logits(h)
        if masks is None:
            masks = torch.ones_like(logits)
        probs = masked_probs(logits, masks)
        return mu, log_sigma, probs

    @staticmethod
    def log_prob_entropy(mu, log_sigma, probs, cont, disc):
        """Per-component log probs [B, 3 + 1] (as ML-Agents' ActionLogProbs.flatten) and entropy [B]."""
        var = torch.exp(2 * log_sigma)
        lp_c = -((cont - mu) ** 2) / (2 * var + EPSILON) - log_sigma - 0.5 * math.log(2 * math.pi)
        logp = torch.log(probs + EPSILON)
        lp_d = logp.gather(-1, disc.long().view(-1, 1))
        ent_c = (0.5 * math.log(2 * math.pi * math.e) + log_sigma).sum(-1)
        ent_d = -(probs * logp).sum(-1)
        return torch.cat([lp_c, lp_d], -1), ent_c + ent_d

    @torch.no_grad()
    def act(self, obs, masks=None, deterministic=False, generator=None):
        mu, log_sigma, probs = self.dist(obs, masks)
        if deterministic:
            cont = mu
            disc = probs.argmax(-1)
        else:
            eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype)
            cont = mu + torch.exp(log_sigma) * eps
            disc = torch.multinomial(probs, 1, generator=generator).squeeze(-1)
        lp, _ = self.log_prob_entropy(mu, log_sigma, probs, cont, disc)
        return cont, disc, lp

    @staticmethod
    def env_action(cont):
        """What the environment receives: ML-Agents' clip, clamp(a, -3, 3) / 3."""
        return torch.clamp(cont, -3.0, 3.0) / 3.0


class ResidualSelfAttention(nn.Module):
    """ML-Agents' ResidualSelfAttention: LayerNorm -> 4-head attention -> residual -> LayerNorm -> masked mean."""

    def __init__(self, emb, heads=4):
        super().__init__()
        assert emb % heads == 0
        self.heads = heads
        g = (0.125 / emb) ** 0.5
        self.fc_q = _linear(emb, emb, g, "normal")
        self.fc_k = _linear(emb, emb, g, "normal")
        self.fc_v = _linear(emb, emb, g, "normal")
        self.fc_out = _linear(emb, emb, g, "normal")
        self.embedding_norm = LayerNorm()
        self.residual_norm = LayerNorm()

    def _heads(self, x):
        b, e, d = x.shape
        return x.view(b, e, self.heads, d // self.heads)

    def forward(self, x, absent):
        """x [B, E, emb]; absent [B, E] float (1 = padded out). Returns [B, emb]."""
        b, e, d = x.shape
        x = self.embedding_norm(x)
        h, dh = self.heads, d // self.heads
        q = self.fc_q(x).view(b, e, h, dh).transpose(1, 2)
        k = self.fc_k(x).view(b, e, h, dh).transpose(1, 2)
        v = self.fc_v(x).view(b, e, h, dh).transpose(1, 2)
        qk = q @ k.transpose(-1, -2) / math.sqrt(dh)  # [B, h, E, E]
        km = absent.view(b, 1, 1, e)
        qk = qk * (1 - km) - 1e6 * km
        att = torch.softmax(qk, -1)
        out = (att @ v).transpose(1, 2).reshape(b, e, d)
        out = self.residual_norm(self.fc_out(out) + x)
        keep = (1 - absent).unsqueeze(-1)
        return (out * keep).sum(1) / (keep.sum(1) + EPSILON)


def action_flat(cont, disc):
    """ML-Agents' AgentAction.to_flat: continuous values then one-hot discrete."""
    return torch.cat([cont, F.one_hot(disc.long(), N_DISC).to(cont.dtype)], -1)


class PocaCritic(nn.Module):
    def __init__(self, hidden=256, num_layers=2, max_agents=4):
        super().__init__()
        self.max_agents = max_agents
        self.encoder = SimpleVisualEncoder(hidden)
        g = (0.125 / hidden) ** 0.5
        self.obs_embed = LinearEncoder(hidden, 1, hidden, g, "normal")
        self.obs_act_embed = LinearEncoder(hidden + N_CONT + N_DISC, 1, hidden, g, "normal")
        self.attn = ResidualSelfAttention(hidden, 4)
        self.body = LinearEncoder(hidden + 1, num_layers, hidden, g, "normal")
        self.head = _linear(hidden, 1)

    def _tail(self, tokens, absent):
        return self._head(self.attn(tokens, absent), absent)

    def _head(self, pooled, absent):
        n = (1 - absent).sum(-1, keepdim=True) / float(self.max_agents)
        return self.head(self.body(torch.cat([pooled, n], -1))).squeeze(-1)

    def encode(self, obs):
        """obs [B, N, *OBS_SHAPE] -> [B, N, hidden] (a channels_last layout of the images is kept)."""
        b, n = obs.shape[:2]
        return self.encoder(obs.reshape(b * n, *obs.shape[2:])).view(b, n, -1)

    def value(self, enc, absent):
        """Centralised value of each group step: enc [B, N, h], absent [B, N] -> [B].

        With :meth:`baseline`, ML-Agents' form, the reference that :meth:`value_and_baseline` (what the trainer
        calls) is tested against."""
        return self._tail(self.obs_embed(enc), absent)

    def baseline(self, enc, cont, disc, absent):
        """Counterfactual baseline of every agent: [B, N].

        For agent i the attention sees i's observation alone and each
        group-mate j's (observation, action); absent agents are masked out.
        """
        b, n, h = enc.shape
        own = self.obs_embed(enc)  # [B, N, h]
        pairs = self.obs_act_embed(torch.cat([enc, action_flat(cont, disc)], -1))  # [B, N, h]
        absent_i = absent.unsqueeze(1).expand(b, n, n)
        eye = torch.eye(n, dtype=torch.bool, device=enc.device).view(1, n, n, 1)
        # tokens[b, i, j] = own[b, j] if i == j else pairs[b, j]
        tokens = torch.where(eye, own.unsqueeze(1), pairs.unsqueeze(1))  # [B, N, N, h]
        out = self._tail(tokens.reshape(b * n, n, h), absent_i.reshape(b * n, n))
        return out.view(b, n)

    def value_and_baseline(self, enc, cont, disc, absent):
        """:meth:`value` [B] and :meth:`baseline` [B, N] in one pass, equal to them up to float rounding (tested).

        Agent i's baseline tokens are own[j] for j == i and pairs[j] otherwise, and the value's tokens are own[j]:
        a group has only 2N distinct tokens. Their LayerNorm and query, key and value projections are computed
        once, shared by the value and the N baselines. Every baseline's logits are rows of the 2N x 2N logits
        between those tokens, with the keys that are not agent i's masked out, so one matrix product gives all
        the attention outputs. Only the output projection and the residual LayerNorm run on all N x N tokens
        (docs/training.md section 12)."""
        attn = self.attn
        b, n, d = enc.shape
        h, dh = attn.heads, d // attn.heads
        own = self.obs_embed(enc)
        pairs = self.obs_act_embed(torch.cat([enc, action_flat(cont, disc)], -1))
        x = attn.embedding_norm(torch.stack([own, pairs], 1))  # [B, 2 (own, pair), N, d]
        q, k, v = (fc(x).view(b, 2, n, h, dh) for fc in (attn.fc_q, attn.fc_k, attn.fc_v))
        logits = torch.einsum("bsjhk,btlhk->bhsjtl", q, k) / math.sqrt(dh)  # [B, H, 2, N(query), 2, N(key)]
        keep = None if not bool(absent.any()) else 1 - absent  # None: every agent present, no masking to do

        def pool(out, dim):  # masked mean over the tokens of dim
            if keep is None:
                return out.sum(dim) / (float(n) + EPSILON)
            k = keep.view(b, *([1] * (dim - 1)), n, 1)
            return (out * k).sum(dim) / (k.sum(dim) + EPSILON)

        # the value: the own tokens attend to each other, as ResidualSelfAttention.forward
        km = absent.view(b, 1, 1, n)
        att = torch.softmax(logits[:, :, 0, :, 0] * (1 - km) - 1e6 * km, -1)  # own queries, own keys: [B, H, N, N]
        ctx = (att @ v[:, 0].transpose(1, 2)).transpose(1, 2).reshape(b, n, d)
        out = attn.residual_norm(attn.fc_out(ctx) + x[:, 0])
        value = self._head(pool(out, 1), absent)

        # agent i's baseline, over all 2N tokens as keys with those not its own masked out: its query j is own[i]
        # if j == i else pair[j], its keys own[i] and pair[l] for l != i (a masked logit gets -1e6 as in forward:
        # its weight is exactly 0), so one matrix product gives every agent's attention output
        eye = torch.eye(n, dtype=torch.bool, device=enc.device)
        by_query = logits.reshape(b, h, 2, n, 2 * n)  # [B, H, own/pair query, N, 2N keys]
        qk = torch.where(eye.view(1, 1, n, n, 1), by_query[:, :, :1], by_query[:, :, 1:])  # [B, H, i, j, 2N]
        shut = torch.cat([~eye, eye], -1).view(1, 1, n, 1, 2 * n).to(qk.dtype)  # [i, key]: 1 = not i's token
        km = torch.maximum(shut, absent.repeat(1, 2).view(b, 1, 1, 1, 2 * n))
        att = torch.softmax(qk * (1 - km) - 1e6 * km, -1).view(b, h, n * n, 2 * n)
        ctx = att @ v.reshape(b, 2 * n, h, dh).transpose(1, 2)  # [B, H, i * j, dh]
        ctx = ctx.view(b, h, n, n, dh).permute(0, 2, 3, 1, 4)  # [B, i, j, H, dh]
        # the residual: slot j of agent i holds own[i] if j == i else pair[j], picked from the 2N tokens
        token = torch.arange(2 * n, device=enc.device)
        slot = torch.where(eye, token[:n].view(n, 1), token[n:].view(1, n)).view(-1)
        out = attn.fc_out(ctx.reshape(b, n, n, d)) + x.view(b, 2 * n, d)[:, slot].view(b, n, n, d)  # [B, i, j, d]
        pooled = pool(attn.residual_norm(out), 2).reshape(b * n, d)
        absent_i = absent.unsqueeze(1).expand(b, n, n).reshape(b * n, n)
        return value, self._head(pooled, absent_i).view(b, n)
