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
    def forward(self, x):
        return x * torch.sigmoid(x)


class LayerNorm(nn.Module):
    """ML-Agents' LayerNorm: no learned affine parameters, (x - mean) / sqrt(var + 1e-5) with the biased variance.

    ``F.layer_norm`` without weight and bias computes exactly that in one fused kernel (forward and backward), 11%
    of a minibatch step cheaper than the six elementwise ops written out (docs/training.md section 12); ``fused =
    False`` gives the written-out form, for ``python -m lcx_train bench --trainer ... --compare``."""

    fused = True

    def forward(self, x):
        if self.fused:
            return F.layer_norm(x, x.shape[-1:], eps=1e-5)
        mean = x.mean(-1, keepdim=True)
        var = ((x - mean) ** 2).mean(-1, keepdim=True)
        return (x - mean) / torch.sqrt(var + 1e-5)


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
        x = F.leaky_relu(self.conv2(x), 0.01)
        x = torch.flatten(x, 1)
        return F.leaky_relu(self.dense(x), 0.01)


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

    def forward_baseline(self, own, pairs, absent):
        """:meth:`forward` of every agent i's baseline tokens at once, each token's projections computed once.

        own, pairs [B, N, emb]; absent [B, N]. Agent i's tokens are own[j] for j == i and pairs[j] otherwise
        (:meth:`PocaCritic.baseline`), so the N x N tokens of a group hold only 2N distinct ones: the
        LayerNorm, the query, key and value projections and the output projection are applied to those 2N
        (the output projection is linear and the attention weights of a row sum to 1, so it commutes with
        the weighted sum of values). Returns [B * N, emb], as :meth:`forward` on the [B * N, N, emb] tokens,
        equal up to float rounding (tested)."""
        b, n, d = own.shape
        h, dh = self.heads, d // self.heads
        eye = torch.eye(n, dtype=torch.bool, device=own.device).view(1, n, n, 1, 1)

        def per_agent(o, p):  # [B, N, H, x] -> [B, N(i), N(j), H, x]: o at j == i, p elsewhere
            return torch.where(eye, o.unsqueeze(1), p.unsqueeze(1))

        xo, xp = self.embedding_norm(own), self.embedding_norm(pairs)
        q = per_agent(self._heads(self.fc_q(xo)), self._heads(self.fc_q(xp)))  # [B, N, N, H, dh]
        k = per_agent(self._heads(self.fc_k(xo)), self._heads(self.fc_k(xp)))
        w_out = self.fc_out.weight.view(d, h, dh)  # [out, H, dh]
        vo, vp = self._heads(self.fc_v(xo)), self._heads(self.fc_v(xp))
        uo = torch.einsum("bnhk,dhk->bnhd", vo, w_out)  # each head's value through its block of fc_out
        up = torch.einsum("bnhk,dhk->bnhd", vp, w_out)
        u = per_agent(uo, up)  # [B, N(i), N(l), H, emb]
        qk = torch.einsum("bijhk,bilhk->bihjl", q, k) / math.sqrt(dh)  # [B, N(i), H, N(j), N(l)]
        km = absent.view(b, 1, 1, 1, n)
        qk = qk * (1 - km) - 1e6 * km
        att = torch.softmax(qk, -1)
        out = torch.einsum("bihjl,bilhd->bijd", att, u) + self.fc_out.bias  # fc_out(att @ v), [B, N, N, emb]
        x = torch.where(eye.view(1, n, n, 1), xo.unsqueeze(1), xp.unsqueeze(1))  # [B, N, N, emb]
        out = self.residual_norm(out + x)
        keep = (1 - absent).view(b, 1, n, 1)
        pooled = (out * keep).sum(2) / (keep.sum(2) + EPSILON)  # [B, N(i), emb]
        return pooled.reshape(b * n, d)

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

    # True: the baseline's attention applies its projections to each distinct token once
    # (ResidualSelfAttention.forward_baseline); False: to all N x N tokens, as written in ML-Agents (the same
    # numbers; kept for `python -m lcx_train bench --trainer ... --compare`)
    split_baseline = True

    def _tail(self, tokens, absent):
        return self._head(self.attn(tokens, absent), absent)

    def _head(self, pooled, absent):
        n = (1 - absent).sum(-1, keepdim=True) / float(self.max_agents)
        return self.head(self.body(torch.cat([pooled, n], -1))).squeeze(-1)

    def encode(self, obs):
        """obs [B, N, *OBS_SHAPE] -> [B, N, hidden]."""
        b, n = obs.shape[:2]
        return self.encoder(obs.reshape(b * n, *obs.shape[2:])).view(b, n, -1)

    def value(self, enc, absent):
        """Centralised value of each group step: enc [B, N, h], absent [B, N] -> [B]."""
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
        if self.split_baseline:
            pooled = self.attn.forward_baseline(own, pairs, absent)
            return self._head(pooled, absent_i.reshape(b * n, n)).view(b, n)
        eye = torch.eye(n, dtype=torch.bool, device=enc.device).view(1, n, n, 1)
        # tokens[b, i, j] = own[b, j] if i == j else pairs[b, j]
        tokens = torch.where(eye, own.unsqueeze(1), pairs.unsqueeze(1))  # [B, N, N, h]
        out = self._tail(tokens.reshape(b * n, n, h), absent_i.reshape(b * n, n))
        return out.view(b, n)
