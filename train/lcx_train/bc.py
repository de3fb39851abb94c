"""Behaviour-cloning initialisation of the actor from a scripted teacher (``bc:`` in a config).

Steps (run by :meth:`lcx_train.trainer.Trainer.run` before MA-POCA when
``bc.enabled`` and the run has not done it yet; the checkpoint records it,
so ``--resume`` never repeats it):

1. **collect**: ``bc.samples`` agent decisions from a ``bc.worlds`` x agents
   BatchedEnv, each episode on a random obstacle count in
   ``bc.obstacles`` (inclusive range; the 0-15 of docs/design.md#8-curriculum), p_l 0, driven by the
   teacher (:mod:`lcx_train.teacher`) with Gaussian noise ``bc.action_noise``
   on its motion and the observe flag flipped with probability
   ``bc.observe_flip`` (so that the data also covers states off the
   teacher's path); every sample is labelled with the teacher's clean
   decision. With ``bc.dagger_fraction`` > 0, that fraction of the data is
   collected afterwards with the (partly fitted) actor driving and the
   teacher labelling (DAgger).
2. **fit**: ``bc.epochs`` passes of Adam (``bc.learning_rate``, minibatch
   ``bc.batch_size``) on MSE between the actor's Gaussian mean and the
   teacher's motion in the actor's raw units (the env gets clamp(a, -3, 3)/3,
   so the target is 3 x the teacher's [-1, 1] action) plus cross-entropy of
   the observe head, the observe class weighted by ``bc.observe_weight``
   ("auto": the inverse class frequencies, capped at 5).
3. the state-independent log sigma is set to ``bc.log_sigma``.
4. ``bc.critic_warmup_updates`` MA-POCA updates with the actor frozen
   (value and baseline losses only), so the advantages of the first real
   updates come from a critic that knows the cloned policy.

Then MA-POCA continues as usual; with ``bc.keep_weight`` > 0 the same BC loss
on each rollout's observations (labelled by the teacher) is added to the
MA-POCA loss, decaying linearly to 0 over ``bc.keep_steps`` agent steps.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

import lcx_env

from .networks import Actor
from .spaces import N_CONT, OBS_SHAPE
from .teacher import teacher_actions


def bc_loss(actor, obs, cont_target, observe_target, observe_weight=(1.0, 1.0)):
    """(total, mse, ce) for a batch: obs float [B, *OBS_SHAPE], cont_target [B, 3] in [-1, 1], observe_target [B] {0, 1}."""
    h = actor.hidden(obs)
    mu = actor.mu(h)
    logits = actor.logits(h)
    mse = F.mse_loss(mu, 3.0 * cont_target)
    w = torch.tensor(observe_weight, dtype=logits.dtype)
    ce = F.cross_entropy(logits, observe_target.long(), weight=w)
    return mse + ce, mse, ce


def collect(cfg, n_samples, seed, actor=None, generator=None, log=None):
    """Teacher-labelled samples: (obs uint8 [S, *OBS_SHAPE], cont float32 [S, 3], observe uint8 [S])."""
    b = cfg.bc
    e = cfg.env
    m, n = int(b.worlds), int(e.agents)
    rng = np.random.default_rng(seed)
    lo, hi = b.obstacles
    env = lcx_env.BatchedEnv(m, n, seed, int(rng.integers(lo, hi + 1)), 0.0, max_steps=5 * int(b.episode_decisions),
                             threads=e.threads, drive=e.drive, encoder=e.encoder)
    obs = env.reset(seed)
    steps = -(-n_samples // (m * n))
    out_o = np.zeros((steps * m * n, *OBS_SHAPE), np.uint8)
    out_c = np.zeros((steps * m * n, N_CONT), np.float32)
    out_d = np.zeros(steps * m * n, np.uint8)
    t0 = time.time()
    for t in range(steps):
        cont, observe = teacher_actions(obs, b.teacher, encoder=e.encoder, speed=b.teacher_speed)
        s = slice(t * m * n, (t + 1) * m * n)
        out_o[s], out_c[s], out_d[s] = obs, cont, observe
        if actor is not None:  # DAgger: the student drives
            with torch.no_grad():
                c, d, _ = actor.act(torch.from_numpy(obs), generator=generator)
            act_c, act_d = Actor.env_action(c).numpy(), d.numpy().astype(np.uint8)
        else:
            act_c = np.clip(cont + rng.normal(0, b.action_noise, cont.shape), -1, 1).astype(np.float32)
            act_d = (observe ^ (rng.random(len(observe)) < b.observe_flip)).astype(np.uint8)
        obs, _, te, tr, info = env.step(act_c, act_d)
        if (te | tr).any():  # the next reset of these worlds happens at the next step: pick its obstacle count now
            env.set_stage(int(rng.integers(lo, hi + 1)), 0.0)
        if log and (t + 1) % 500 == 0:
            log(f"bc collect: {(t + 1) * m * n}/{steps * m * n} samples ({(t + 1) * m * n / (time.time() - t0):.0f}/s), "
                f"observe {out_d[: (t + 1) * m * n].mean():.3f}")
    return out_o[:n_samples], out_c[:n_samples], out_d[:n_samples]


def class_weights(observe, spec):
    if spec == "auto":
        p = float(np.clip(observe.mean(), 1e-3, 1 - 1e-3))
        w0, w1 = 0.5 / (1 - p), 0.5 / p
        cap = 5.0
        return (float(min(w0, cap)), float(min(w1, cap)))
    return (1.0, float(spec))


def fit(actor, data, cfg, generator, log=None):
    b = cfg.bc
    obs, cont, observe = data
    w = class_weights(observe, b.observe_weight)
    opt = torch.optim.Adam(actor.parameters(), lr=b.learning_rate)
    n = len(obs)
    bs = int(b.batch_size)
    hist = []
    it = 0
    t0 = time.time()
    for ep in range(int(b.epochs)):
        perm = torch.randperm(n, generator=generator).numpy()
        for s in range(0, n, bs):
            i = perm[s:s + bs]
            loss, mse, ce = bc_loss(actor, torch.from_numpy(obs[i]).float(), torch.from_numpy(cont[i]),
                                    torch.from_numpy(observe[i]), w)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            hist.append((loss.item(), mse.item(), ce.item()))
            it += 1
            if log and it % int(b.log_every) == 0:
                h = np.mean(hist[-int(b.log_every):], 0)
                log(f"bc fit: epoch {ep + 1}/{b.epochs} batch {it} loss {h[0]:.4f} (mse {h[1]:.4f} ce {h[2]:.4f}) "
                    f"{it * bs / (time.time() - t0):.0f} samples/s")
    return hist, w


@torch.no_grad()
def agreement(actor, data, n=4096):
    """Deterministic student vs teacher on (up to) n samples: motion MAE in env units and observe accuracy / recall."""
    obs, cont, observe = (x[:n] for x in data)
    mu, _, probs = actor.dist(torch.from_numpy(obs).float())
    c = Actor.env_action(mu).numpy()
    d = probs.argmax(-1).numpy()
    pos = observe == 1
    return {"motion_mae": float(np.abs(c - cont).mean()), "observe_acc": float((d == observe).mean()),
            "observe_recall": float(d[pos].mean()) if pos.any() else math.nan,
            "observe_rate_teacher": float(observe.mean()), "observe_rate_student": float(d.mean())}


def pretrain(trainer, log=None):
    """Collect, fit, set log sigma. Returns a summary dict (also stored in the checkpoint)."""
    cfg = trainer.cfg
    b = cfg.bc
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    t0 = time.time()
    n_total = int(b.samples)
    n_dagger = int(round(n_total * float(b.dagger_fraction)))
    data = collect(cfg, n_total - n_dagger, cfg.seed * 7919 + 11, log=log)
    t_collect = time.time() - t0
    hist, w = fit(trainer.actor, data, cfg, trainer.gen, log=log)
    if n_dagger > 0:
        d2 = collect(cfg, n_dagger, cfg.seed * 7919 + 13, actor=trainer.actor, generator=trainer.gen, log=log)
        data = tuple(np.concatenate([a, c]) for a, c in zip(data, d2, strict=True))
        half = dataclasses.replace(cfg, bc=dataclasses.replace(b, epochs=max(1, int(b.epochs) // 2)))
        hist2, w = fit(trainer.actor, data, half, trainer.gen, log=log)
        hist += hist2
    with torch.no_grad():
        trainer.actor.log_sigma.fill_(float(b.log_sigma))
    held = collect(cfg, min(2048, max(256, n_total // 4)), cfg.seed * 7919 + 17)  # held out, for the agreement figures
    summary = {"samples": int(len(data[0])), "dagger_samples": n_dagger, "collect_s": round(t_collect, 1),
               "wall_s": round(time.time() - t0, 1), "first_loss": hist[0][0], "final_loss": float(np.mean([h[0] for h in hist[-50:]])),
               "observe_weight": list(w), "held_out": agreement(trainer.actor, held)}
    log(f"bc done: {summary}")
    return summary


def env_eval(policy, worlds=4, agents=4, seed=1, obstacles=10, target=1500, max_decisions=100_000, threads=1, log=None,
             drive="bounded", encoder="lcx"):
    """A quick in-process stand-in for the real evaluation: every world runs until its complex has ``target``
    observations (or ``max_decisions``); returns per-world counts at the target, decisions and observations.

    ``policy(obs) -> (cont [K, 3] in [-1, 1], observe [K])``. This is the training env, not ``lcx up``: the
    figures are for comparing teachers and students, not for reporting against LCCA.
    """
    env = lcx_env.BatchedEnv(worlds, agents, seed, obstacles, 0.0, max_steps=5 * (max_decisions + 10), threads=threads,
                             drive=drive, encoder=encoder)
    obs = env.reset(seed)
    done = np.zeros(worlds, bool)
    res = [None] * worlds
    t0 = time.time()
    for t in range(max_decisions):
        cont, observe = policy(obs)
        obs, _, _, _, info = env.step(np.asarray(cont, np.float32), np.asarray(observe).astype(np.uint8))
        for w in np.nonzero(~done & (info["observations"] >= target))[0]:
            done[w] = True
            res[w] = {"decisions": t + 1, "observations": int(info["observations"][w]), "counts": [int(x) for x in info["counts"][w]],
                      "reached": True}
        if done.all():
            break
        if log and (t + 1) % 5000 == 0:
            log(f"env eval: {t + 1} decisions, observations {info['observations'].tolist()}, c0 {info['counts'][:, 0].tolist()}, "
                f"{time.time() - t0:.0f} s")
    for w in np.nonzero(~done)[0]:
        res[w] = {"decisions": max_decisions, "observations": int(info["observations"][w]),
                  "counts": [int(x) for x in info["counts"][w]], "reached": False}
    mean = np.mean([r["counts"] for r in res], 0).round(1).tolist()
    return {"worlds": res, "mean_counts": mean, "reached": int(sum(r["reached"] for r in res)),
            "mean_decisions": float(np.mean([r["decisions"] for r in res])), "wall_s": round(time.time() - t0, 1)}


def actor_policy(actor, deterministic=True, generator=None):
    def f(obs):
        c, d, _ = actor.act(torch.from_numpy(obs), deterministic=deterministic, generator=generator)
        return Actor.env_action(c).numpy(), d.numpy()

    return f
