"""MA-POCA training loop over lcx_env.BatchedEnv.

One update: every world runs ``time_horizon`` decisions (synchronous
rollout, M worlds x N agents), then the centralised value of each group
step, the per-agent counterfactual baselines, TD(lambda) returns and
advantages are computed with the networks as they were during the rollout,
and ``num_epoch`` passes of minibatches (``batch_size`` agent samples, whole
groups) minimise policy + 0.5 (value + 0.5 baseline) - beta * entropy.

Rewards: every agent of a world trains on the POCA total (own + group-mates'
individual rewards + group reward), scaled by ``reward_strength``.

Episode ends: the env resets a finished world at the next step and ignores
that step's actions, so that transition is masked out; a terminated step
bootstraps with 0, a truncated one (the step limit) with the value of its
terminal observation, the last step of a segment with the value of the next
observation. All agents of a world end together in this environment, so the
posthumous case (an agent gone while its group goes on) never occurs here;
the critic and baseline still take an ``absent`` mask, so an env with
agents that leave early would pad them out of the attention as ML-Agents
does.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import random
import sys
import time

import numpy as np
import torch

import lcx_env

from . import config, poca
from .networks import Actor, PocaCritic
from .spaces import N_CONT, OBS_SHAPE

CSV_FIELDS = [
    "update", "steps", "decisions", "wall_s", "steps_per_s", "env_steps_per_s", "stage", "obstacles", "destroy",
    "episodes", "ep_return", "ep_len", "ep_c0", "ep_c1", "ep_c2", "ep_observations", "ep_collisions", "completed",
    "policy_loss", "value_loss", "baseline_loss", "entropy", "value_mean", "lr", "beta", "epsilon", "bc_loss", "ep_obs_per_c0",
]


def _curriculum_kwargs(cfg):
    c = cfg.curriculum
    return dict(stage_decisions=max(1, int(c.stage_steps) // cfg.env.agents), n_o=c.n_o, n_l=c.n_l,
                max_obstacles=c.max_obstacles, p_start=c.p_start, p_step=c.p_step, p_max=c.p_max)


def make_env(cfg, seed):
    e = cfg.env
    # the reward's fields are BatchedEnv's keyword arguments (lcx_env.default_reward() names them)
    kw = dict(max_steps=e.max_steps, threads=e.threads, **dataclasses.asdict(e.reward))
    if e.arena:
        kw["arena"] = tuple(e.arena)
    if e.footprints:
        kw["footprints"] = list(e.footprints)
    return lcx_env.BatchedEnv(e.worlds, e.agents, seed, cfg.obstacles, cfg.destroy, **kw, **preset_kwargs(cfg))


def preset_kwargs(cfg):
    """The world preset of ``cfg.env`` as BatchedEnv keyword arguments (drive, encoder)."""
    return {"drive": cfg.env.drive, "encoder": cfg.env.encoder}


class Trainer:
    def __init__(self, cfg: config.Config | dict, run_dir, resume=False, quiet=False):
        cfg = config.coerce(cfg)
        self.cfg = cfg
        self.run_dir = run_dir
        self.quiet = quiet
        os.makedirs(run_dir, exist_ok=True)
        if cfg.torch_threads:  # 0 or null: leave torch's default
            torch.set_num_threads(int(cfg.torch_threads))
        # every generator from the run's seed: torch's global one (initial weights), the sampling generator,
        # numpy's (minibatch order) and Python's; the envs' seeds are derived from it below
        torch.manual_seed(cfg.seed)
        self.gen = torch.Generator().manual_seed(cfg.seed + 1)
        self.rng = np.random.default_rng(cfg.seed + 2)
        random.seed(cfg.seed + 3)
        net = cfg.network
        self.m, self.n = cfg.env.worlds, cfg.env.agents
        self.actor = Actor(net.hidden_units, net.num_layers)
        self.critic = PocaCritic(net.hidden_units, net.num_layers, max_agents=self.n)
        p = cfg.poca
        # one fused kernel for Adam's step over all parameters
        self.opt = torch.optim.Adam(list(self.actor.parameters()) + list(self.critic.parameters()), lr=p.learning_rate,
                                    fused=True)
        self.steps = 0  # agent steps
        self.decisions = 0  # world decisions (the curriculum's clock)
        self.updates = 0
        self.episodes = 0
        self.wall_before = 0.0  # wall seconds of earlier sittings
        self.episode_ends = []  # world-decision clock at each finished episode (replays the curriculum on resume)
        self.bc_summary = None  # set once the BC initialisation (cfg.bc) has run
        self.freeze_actor = False
        self.curriculum = lcx_env.Curriculum(**_curriculum_kwargs(cfg)) if cfg.curriculum is not None else None
        self.ckpt_path = os.path.join(run_dir, "checkpoint.pt")
        if resume and os.path.exists(self.ckpt_path):
            self._load(self.ckpt_path)
        elif resume and not quiet:
            print(f"no checkpoint at {self.ckpt_path}: starting fresh", file=sys.stderr)
        # a resumed run continues on new maps: the env seed moves with the update count
        self.env = make_env(cfg, cfg.seed * 1_000_003 + self.updates)
        self.obs = self.env.reset(cfg.seed * 1_000_003 + self.updates)
        self._stage = None
        self._apply_stage()
        with open(os.path.join(run_dir, "config.json"), "w") as f:
            json.dump(config.to_dict(cfg), f, indent=1)
        self.csv_path = os.path.join(run_dir, "progress.csv")
        new_csv = not os.path.exists(self.csv_path)
        self.csv_file = open(self.csv_path, "a", newline="")
        self.csv = csv.DictWriter(self.csv_file, CSV_FIELDS)
        if new_csv:
            self.csv.writeheader()
        self.ep_file = open(os.path.join(run_dir, "episodes.csv"), "a", newline="")
        self.ep_csv = csv.writer(self.ep_file)
        if new_csv:
            self.ep_csv.writerow(["steps", "world", "return", "decisions", "c0", "c1", "c2", "observations", "collisions",
                                  "completed", "stage", "obstacles", "destroy"])
        self.recent = []

    # --- curriculum --------------------------------------------------------------
    def stage(self):
        if self.curriculum is None:
            return {"stage": 0, "obstacles": self.cfg.obstacles, "destroy": self.cfg.destroy}
        return self.curriculum.current()

    def _apply_stage(self):
        if self.curriculum is None:
            return
        # the scheduler moves on only when an episode ends (as inside the sim's env)
        s = self.curriculum.current()
        key = (s["obstacles"], round(s["destroy"], 6))
        if key != self._stage:
            self.env.set_stage(s["obstacles"], float(s["destroy"]))
            self._stage = key

    # --- rollout -------------------------------------------------------------------
    def collect(self):
        m, n, t_len = self.m, self.n, self.cfg.poca.time_horizon
        k = m * n
        obs = np.zeros((t_len + 1, k, *OBS_SHAPE), np.uint8)
        cont = np.zeros((t_len, k, N_CONT), np.float32)
        disc = np.zeros((t_len, k), np.int64)
        logp = np.zeros((t_len, k, N_CONT + 1), np.float32)  # per-component log probs
        rew = np.zeros((t_len, m), np.float32)
        term = np.zeros((t_len, m), bool)
        trunc = np.zeros((t_len, m), bool)
        valid = np.zeros((t_len, m), bool)
        strength = self.cfg.poca.reward_strength
        env_time = 0.0
        for t in range(t_len):
            obs[t] = self.obs
            c, d, lp = self.actor.act(self._images(torch.from_numpy(self.obs)), generator=self.gen)
            cont[t], disc[t], logp[t] = c.numpy(), d.numpy(), lp.numpy()
            t0 = time.perf_counter()
            nobs, r, te, tr, info = self.env.step(Actor.env_action(c).numpy(), d.numpy().astype(np.uint8))
            env_time += time.perf_counter() - t0
            self.obs = nobs
            valid[t] = ~info["reset"]
            te_w, tr_w = te[::n], tr[::n]
            term[t], trunc[t] = te_w & valid[t], tr_w & valid[t]
            rew[t] = strength * (r.reshape(m, n).sum(1) + info["group_rewards"])
            self.decisions += m
            self.steps += int(valid[t].sum()) * n
            done = np.nonzero(term[t] | trunc[t])[0]
            for w in done:
                self._episode_end(w, info, bool(term[t][w]))
            self._apply_stage()
        obs[t_len] = self.obs
        return dict(obs=obs, cont=cont, disc=disc, logp=logp, rew=rew, term=term, trunc=trunc, valid=valid,
                    env_time=env_time)

    def _episode_end(self, w, info, completed):
        self.episodes += 1
        st = self.stage()
        if self.curriculum is not None:
            self.curriculum.episode_finished(self.decisions)
            self.episode_ends.append(self.decisions)
        c = info["counts"][w]
        row = dict(ret=float(info["episode_return"][w]), len=int(info["steps"][w]) // 5, c0=int(c[0]), c1=int(c[1]),
                   c2=int(c[2]), observations=int(info["observations"][w]), collisions=int(info["collisions"][w]),
                   completed=completed)
        self.recent.append(row)
        self.ep_csv.writerow([self.steps, int(w), row["ret"], row["len"], row["c0"], row["c1"], row["c2"],
                              row["observations"], row["collisions"], int(completed), st["stage"], st["obstacles"],
                              round(float(st["destroy"]), 4)])

    # --- critic evaluation ---------------------------------------------------------
    @torch.no_grad()
    def _values_baselines(self, obs, cont, disc, chunk=256):
        """obs [(T+1) * M, N, ...] uint8 (:meth:`_group_obs`) -> values [T+1, M], baselines [T, M, N]."""
        m, n = self.m, self.n
        t1 = obs.shape[0] // m
        # the observations after the segment have no action: zeros, and their baselines are dropped
        cg = torch.cat([torch.from_numpy(cont).view(-1, n, N_CONT), torch.zeros(m, n, N_CONT)])
        dg = torch.cat([torch.from_numpy(disc).view(-1, n), torch.zeros(m, n, dtype=torch.int64)])
        vals, bases = [], []
        absent = torch.zeros(chunk, n)
        for s in range(0, t1 * m, chunk):
            e = min(s + chunk, t1 * m)
            enc = self.critic.encode(self._images(obs[s:e], nhwc=True).view(e - s, n, *OBS_SHAPE))
            v, b = self.critic.value_and_baseline(enc, cg[s:e], dg[s:e], absent[: e - s])
            vals.append(v)
            bases.append(b)
        v = torch.cat(vals).view(t1, m).numpy()
        b = torch.cat(bases)[: (t1 - 1) * m].view(t1 - 1, m, n).numpy()
        return v, b

    # --- update --------------------------------------------------------------------
    def schedules(self):
        p = self.cfg.poca
        sch, mx = p.learning_rate_schedule, self.cfg.max_steps
        return (poca.decayed(p.learning_rate, 1e-10, self.steps, mx, sch), poca.decayed(p.beta, 1e-5, self.steps, mx, sch),
                poca.decayed(p.epsilon, 0.1, self.steps, mx, sch))

    def update(self, roll):
        """One MA-POCA update over a rollout: advantages, then num_epoch passes of minibatches."""
        p = self.cfg.poca
        obs = self._group_obs(roll)
        values, baselines, returns, adv = self._advantages(roll, obs)
        lr, beta, eps = self.schedules()
        for g in self.opt.param_groups:
            g["lr"] = lr
        batch = self._flat_batch(roll, obs, values, baselines, returns, adv)
        idx = np.nonzero(roll["valid"].reshape(-1))[0]  # group steps (t * M + w)
        groups = max(1, p.batch_size // self.n)
        stats = {"policy_loss": [], "value_loss": [], "baseline_loss": [], "entropy": [], "bc_loss": []}
        keep = self._bc_keep_weight()
        if keep > 0:
            batch.update(self._teacher_targets(roll))
        for _ in range(p.num_epoch):
            perm = idx[self.rng.permutation(len(idx))]
            for s in range(0, len(perm), groups):
                self._minibatch_step(batch, torch.from_numpy(perm[s:s + groups]), beta, eps, keep, stats)
        self.updates += 1
        out = {k: float(np.mean(v)) if v else math.nan for k, v in stats.items()}
        out.update(value_mean=float(values.mean()), lr=lr, beta=beta, epsilon=eps)
        return out

    def _advantages(self, roll, obs):
        """Values, per-agent baselines, lambda-returns and normalised advantages of a rollout (obs: _group_obs)."""
        p = self.cfg.poca
        values, baselines = self._values_baselines(obs, roll["cont"], roll["disc"])
        returns = poca.lambda_returns(roll["rew"], values, roll["term"], roll["trunc"], p.gamma, p.lambd)  # [T, M]
        adv = returns[:, :, None] - baselines  # [T, M, N]
        va = adv[roll["valid"]]
        adv = (adv - va.mean()) / (va.std() + 1e-10)
        return values, baselines, returns, adv

    def _group_obs(self, roll):
        """The rollout's uint8 observations by group step (t * M + w), [(T+1) * M, N, H, W, C]: NHWC, the layout
        the critic's pass and the minibatches read (one conversion per update, for both)."""
        obs = torch.from_numpy(roll["obs"]).view(-1, self.n, *OBS_SHAPE)
        return obs.movedim(-3, -1).contiguous()

    def _flat_batch(self, roll, obs, values, baselines, returns, adv):
        """The rollout as tensors indexed by group step (t * M + w); obs from :meth:`_group_obs`."""
        m, n = self.m, self.n
        t_len = roll["rew"].shape[0]
        return {
            "obs": obs[: t_len * m],
            "cont": torch.from_numpy(roll["cont"]).view(t_len * m, n, N_CONT),
            "disc": torch.from_numpy(roll["disc"]).view(t_len * m, n),
            "old_lp": torch.from_numpy(roll["logp"]).view(t_len * m, n, N_CONT + 1),
            "adv": torch.from_numpy(adv.astype(np.float32)).view(t_len * m, n),
            "ret": torch.from_numpy(returns).view(t_len * m),
            "old_v": torch.from_numpy(values[:t_len]).reshape(t_len * m),
            "old_b": torch.from_numpy(baselines).view(t_len * m, n),
        }

    def _teacher_targets(self, roll):
        """The behaviour-cloning teacher's actions on the rollout's observations."""
        from .teacher import teacher_actions

        m, n = self.m, self.n
        t_len = roll["rew"].shape[0]
        tc, to = teacher_actions(roll["obs"][:t_len].reshape(-1, *OBS_SHAPE), self.cfg.bc.teacher,
                                 encoder=self.cfg.env.encoder, speed=self.cfg.bc.teacher_speed)
        return {
            "t_cont": torch.from_numpy(tc).view(t_len * m, n, N_CONT),
            "t_obs": torch.from_numpy(to.astype(np.int64)).view(t_len * m, n),
        }

    def _images(self, obs, nhwc=False):
        """uint8 observations [..., C, H, W] (or [..., H, W, C] if nhwc) -> float32 images [K, C, H, W], NHWC in
        memory (channels_last: oneDNN's fast layout for these convolutions; converting uint8 that is already
        NHWC costs a quarter of converting to NHWC on the way)."""
        if nhwc:
            return obs.reshape(-1, *OBS_SHAPE[1:], OBS_SHAPE[0]).float().permute(0, 3, 1, 2)
        return obs.reshape(-1, *OBS_SHAPE).to(torch.float32, memory_format=torch.channels_last)

    def _minibatch_step(self, batch, mb, beta, eps, keep, stats):
        """Loss on the group steps `mb`, one optimiser step, losses appended to `stats`."""
        p = self.cfg.poca
        n = self.n
        b = len(mb)
        cont, disc = batch["cont"][mb], batch["disc"][mb]
        images = self._images(batch["obs"][mb], nhwc=True)  # [b * n, C, H, W], actor and critic
        mu, ls, probs = self.actor.dist(images)
        lp, ent = Actor.log_prob_entropy(mu, ls, probs, cont.view(b * n, N_CONT), disc.view(b * n))
        ones = torch.ones(b * n)
        pl = poca.policy_loss(batch["adv"][mb].view(-1), lp, batch["old_lp"][mb].view(b * n, N_CONT + 1), ones, eps)
        absent = torch.zeros(b, n)
        enc = self.critic.encode(images.view(b, n, *OBS_SHAPE))
        v, bl_est = self.critic.value_and_baseline(enc, cont, disc, absent)
        ret = batch["ret"][mb]
        vl = poca.value_loss(v, batch["old_v"][mb], ret, torch.ones(b), eps)
        bl = poca.value_loss(bl_est, batch["old_b"][mb], ret.unsqueeze(-1).expand(b, n), torch.ones(b, n), eps)
        if self.freeze_actor:  # critic warm-up after BC: value and baseline only
            loss = 0.5 * (vl + 0.5 * bl)
        else:
            loss = poca.poca_loss(pl, vl, bl, ent, ones, beta)
        if keep > 0 and not self.freeze_actor:
            from .bc import bc_loss

            bcl, _, _ = bc_loss(self.actor, images, batch["t_cont"][mb].view(b * n, N_CONT),
                                batch["t_obs"][mb].view(b * n))
            loss = loss + keep * bcl
            stats["bc_loss"].append(bcl.item())
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        if p.max_grad_norm:
            torch.nn.utils.clip_grad_norm_(list(self.actor.parameters()) + list(self.critic.parameters()), p.max_grad_norm)
        self.opt.step()
        stats["policy_loss"].append(pl.item())
        stats["value_loss"].append(vl.item())
        stats["baseline_loss"].append(bl.item())
        stats["entropy"].append(ent.mean().item())

    # --- checkpoints -----------------------------------------------------------------
    def save(self, path=None):
        path = path or self.ckpt_path
        tmp = path + ".tmp"
        torch.save({
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(), "opt": self.opt.state_dict(),
            "steps": self.steps, "decisions": self.decisions, "updates": self.updates, "episodes": self.episodes,
            "wall_s": self.wall(), "episode_ends": self.episode_ends, "cfg": config.to_dict(self.cfg), "bc": self.bc_summary,
            "torch_rng": torch.get_rng_state(), "gen": self.gen.get_state(), "np_rng": self.rng.bit_generator.state,
            "py_rng": random.getstate(),
        }, tmp)
        os.replace(tmp, path)
        return path

    def _load(self, path):
        ck = torch.load(path, weights_only=False)
        self.actor.load_state_dict(ck["actor"])
        self.critic.load_state_dict(ck["critic"])
        self.opt.load_state_dict(ck["opt"])
        for g in self.opt.param_groups:  # a checkpoint of an unfused optimiser carries fused = None
            g["fused"] = True
        self.steps, self.decisions, self.updates, self.episodes = ck["steps"], ck["decisions"], ck["updates"], ck["episodes"]
        self.wall_before = ck["wall_s"]
        self.episode_ends = list(ck["episode_ends"])
        self.bc_summary = ck.get("bc")
        torch.set_rng_state(ck["torch_rng"])
        self.gen.set_state(ck["gen"])
        if isinstance(ck.get("np_rng"), dict):  # a checkpoint with numpy's legacy global state instead: start from the seed
            self.rng.bit_generator.state = ck["np_rng"]
        if "py_rng" in ck:
            random.setstate(ck["py_rng"])
        if self.curriculum is not None:
            for d in self.episode_ends:
                self.curriculum.episode_finished(d)
        if not self.quiet:
            print(f"resumed from {path}: {self.steps} steps, {self.updates} updates, stage {self.stage()}", file=sys.stderr)

    def wall(self):
        return self.wall_before + (time.time() - self._t0 if hasattr(self, "_t0") else 0.0)

    # --- main loop ---------------------------------------------------------------------
    def run(self, max_wall_s=None):
        self._t0 = time.time()
        sitting_t0 = self._t0
        last_ckpt = time.time()
        steps0 = self.steps
        every = self.cfg.checkpoint_minutes * 60.0
        if self.cfg.bc.enabled and self.bc_summary is None:
            self.pretrain_bc()
            last_ckpt = time.time()
        while self.steps < self.cfg.max_steps:
            if max_wall_s is not None and time.time() - sitting_t0 >= max_wall_s:
                break
            t0 = time.perf_counter()
            s0 = self.steps
            roll = self.collect()
            st = self.update(roll)
            dt = time.perf_counter() - t0
            self._log(st, (self.steps - s0) / dt, (self.steps - s0) / max(roll["env_time"], 1e-9))
            if time.time() - last_ckpt >= every:
                self.checkpoint()
                last_ckpt = time.time()
        self.checkpoint()
        return {"steps": self.steps, "steps_this_sitting": self.steps - steps0, "wall_s": self.wall(),
                "updates": self.updates, "episodes": self.episodes, "stage": self.stage()}

    def _bc_keep_weight(self):
        b = self.cfg.bc
        if not b.enabled or not b.keep_weight:
            return 0.0
        return float(b.keep_weight) * max(0.0, 1.0 - self.steps / max(1.0, float(b.keep_steps)))

    def pretrain_bc(self):
        """BC initialisation (lcx_train/bc.py), then critic warm-up updates with the actor frozen; checkpointed."""
        from . import bc

        log = None if self.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
        t0 = time.time()
        summary = bc.pretrain(self, log=log)
        warm = int(self.cfg.bc.critic_warmup_updates)
        self.freeze_actor = True
        steps0, dec0, ep0, ends0 = self.steps, self.decisions, self.episodes, list(self.episode_ends)
        for i in range(warm):
            roll = self.collect()
            st = self.update(roll)
            if log:
                log(f"critic warm-up {i + 1}/{warm}: vl {st['value_loss']:.3g} bl {st['baseline_loss']:.3g}")
        self.freeze_actor = False
        # warm-up steps are not training steps of the policy: the clocks and the curriculum restart from 0
        self.steps, self.decisions, self.episodes, self.updates = steps0, dec0, ep0, 0
        self.episode_ends = ends0
        self.curriculum = lcx_env.Curriculum(**_curriculum_kwargs(self.cfg)) if self.cfg.curriculum is not None else None
        self._stage = None
        self._apply_stage()
        self.recent = []
        summary["critic_warmup_updates"] = warm
        summary["wall_s_with_warmup"] = round(time.time() - t0, 1)
        self.bc_summary = summary
        self.wall_before += time.time() - t0  # BC time counts in the run's wall time
        self._t0 = time.time()
        self.save()
        self.save(os.path.join(self.run_dir, "checkpoint-bc.pt"))
        with open(os.path.join(self.run_dir, "bc.json"), "w") as f:
            json.dump(summary, f, indent=1)
        return summary

    def checkpoint(self):
        self.save()
        self.csv_file.flush()
        self.ep_file.flush()
        try:
            from .plot import plot_run

            plot_run(self.run_dir)
        except Exception as e:  # plotting must never stop training
            print(f"plot failed: {e}", file=sys.stderr)

    def _log(self, st, sps, env_sps):
        st_p = self.stage()
        rec = self.recent
        self.recent = []

        def mean(key):
            return float(np.mean([r[key] for r in rec])) if rec else math.nan

        row = {"update": self.updates, "steps": self.steps, "decisions": self.decisions, "wall_s": round(self.wall(), 1),
               "steps_per_s": round(sps, 1), "env_steps_per_s": round(env_sps, 1), "stage": st_p["stage"],
               "obstacles": st_p["obstacles"], "destroy": round(float(st_p["destroy"]), 4), "episodes": self.episodes,
               "ep_return": mean("ret"), "ep_len": mean("len"), "ep_c0": mean("c0"), "ep_c1": mean("c1"), "ep_c2": mean("c2"),
               "ep_observations": mean("observations"), "ep_collisions": mean("collisions"), "completed": mean("completed")}
        row.update({k: st[k] for k in ("policy_loss", "value_loss", "baseline_loss", "entropy", "value_mean", "lr", "beta", "epsilon",
                                       "bc_loss")})
        row["ep_obs_per_c0"] = mean("observations") / mean("c0") if rec and mean("c0") > 0 else math.nan
        self.csv.writerow(row)
        if self.updates % max(1, self.cfg.log_every_updates) == 0:
            self.csv_file.flush()
            self.ep_file.flush()
            if not self.quiet:
                frac = 100.0 * self.steps / self.cfg.max_steps
                ep = f" ep_ret {row['ep_return']:.0f} c0 {row['ep_c0']:.0f}" if rec else ""
                print(f"[{frac:5.1f}%] upd {self.updates} steps {self.steps} ({sps:.0f}/s) stage {st_p['stage']} "
                      f"obst {st_p['obstacles']} p_l {float(st_p['destroy']):.2f} eps {self.episodes}{ep} "
                      f"pl {st['policy_loss']:.3f} vl {st['value_loss']:.3g} bl {st['baseline_loss']:.3g} "
                      f"ent {st['entropy']:.2f}" + (f" obs/c0 {row['ep_obs_per_c0']:.2f}" if rec else "")
                      + (f" bc {st['bc_loss']:.3f}" if not math.isnan(st["bc_loss"]) else ""), flush=True)
