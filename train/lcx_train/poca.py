"""MA-POCA loss terms and returns, as ML-Agents computes them.

- :func:`lambda_returns`: ML-Agents' ``lambda_return`` (TD(lambda) on the
  centralised value), extended to segments that hold episode ends: a
  terminated step bootstraps with 0, a truncated one with the value of its
  terminal observation, the last step of a segment with the value of the
  next observation.
- :func:`policy_loss`, :func:`value_loss`: ``ModelUtils.trust_region_policy_loss``
  and ``trust_region_value_loss`` (the baseline uses the latter too).
- :func:`poca_loss`: policy + 0.5 (value + 0.5 baseline) - beta * entropy.
- :func:`decayed`: ML-Agents' linear ``DecayedValue``.
"""

from __future__ import annotations

import numpy as np
import torch


def lambda_returns(rewards, values, terminated, truncated, gamma, lambd):
    """TD(lambda) returns.

    rewards, terminated, truncated: [T, ...]; values: [T + 1, ...] (values[t]
    is the value of the observation the step-t action was taken on; values[T]
    the one after the segment; after a truncated step t, values[t + 1] is the
    value of its terminal observation). Returns [T, ...] float32.
    """
    rewards = np.asarray(rewards, np.float32)
    values = np.asarray(values, np.float32)
    term = np.asarray(terminated, bool)
    trunc = np.asarray(truncated, bool)
    t_len = rewards.shape[0]
    out = np.zeros_like(rewards)
    g_next = values[t_len]
    for t in reversed(range(t_len)):
        v1 = values[t + 1]
        boot = (1.0 - lambd) * v1 + lambd * g_next
        boot = np.where(trunc[t], v1, boot)
        boot = np.where(term[t], 0.0, boot)
        out[t] = rewards[t] + gamma * boot
        g_next = out[t]
    return out


def masked_mean(x, mask):
    mask = mask.to(x.dtype)
    while mask.dim() < x.dim():
        mask = mask.unsqueeze(-1)
    mask = mask.expand_as(x)
    return (x * mask).sum() / mask.sum().clamp_min(1.0)


def policy_loss(advantages, log_probs, old_log_probs, mask, epsilon):
    """Clipped surrogate; log probs are per action component [B, K] and share the advantage [B]."""
    adv = advantages.unsqueeze(-1)
    ratio = torch.exp(log_probs - old_log_probs)
    a = ratio * adv
    b = torch.clamp(ratio, 1.0 - epsilon, 1.0 + epsilon) * adv
    return -masked_mean(torch.min(a, b), mask)


def value_loss(values, old_values, returns, mask, epsilon):
    """PPO-style clipped value loss: max of the plain and the clipped squared error."""
    clipped = old_values + torch.clamp(values - old_values, -epsilon, epsilon)
    return masked_mean(torch.max((returns - values) ** 2, (returns - clipped) ** 2), mask)


def poca_loss(p_loss, v_loss, b_loss, entropy, mask, beta):
    return p_loss + 0.5 * (v_loss + 0.5 * b_loss) - beta * masked_mean(entropy, mask)


def decayed(initial, minimum, step, max_step, schedule="linear"):
    if schedule == "constant":
        return initial
    frac = min(max(step / max(max_step, 1), 0.0), 1.0)
    return max(initial - (initial - minimum) * frac, minimum)
