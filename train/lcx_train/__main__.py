"""Command line: python -m lcx_train {train,export,bench,plot,env-eval,make-test-model} ...

  train  --config train/config/paper.yaml --run-dir runs/train-X [--resume] [--max-wall-minutes M]
         [--set poca.learning_rate=1e-4 ...]
  export --checkpoint runs/train-X/checkpoint.pt --out models/policy.onnx [--yaml models/policy.yaml]
  bench  [--worlds 16 --agents 4 --decisions 500] [--preset bounded]   env steps/s through the bindings, actor samples/s
  bench  --trainer train/config/paper.yaml [--updates 3] [--set ...]   the trainer end to end: agent steps/s
  plot   --run-dir runs/train-X
  env-eval [--teacher greedy_plus | --checkpoint C [--stochastic]] [--worlds 4 --obstacles 10 --target 1500]
  make-test-model [--out models/test-policy.onnx] [--wrong-shape] [--seed 7] [--hidden 256] [--no-mask]
         [--float-discrete] [--continuous 3] [--symbolic-outputs]   random-weight models for lcx-agent's tests
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
import time

import numpy as np
import yaml


def _parse_set(items):
    out = {}
    for it in items or []:
        key, _, val = it.partition("=")
        d = out
        parts = key.split(".")
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = yaml.safe_load(val)
    return out


def cmd_train(a):
    from . import config
    from .trainer import Trainer

    if a.resume and os.path.exists(os.path.join(a.run_dir, "checkpoint.pt")) and not a.config:
        import torch

        cfg = torch.load(os.path.join(a.run_dir, "checkpoint.pt"), weights_only=False)["cfg"]
        cfg = config.merge(config.from_dict(cfg), _parse_set(a.set))
    else:
        cfg = config.load(a.config, _parse_set(a.set))
    print(f"run dir {a.run_dir}; buffer {config.buffer_size(cfg)} agent samples per update; "
          f"{cfg.env.worlds} worlds x {cfg.env.agents} agents", file=sys.stderr)
    tr = Trainer(cfg, a.run_dir, resume=a.resume)
    res = tr.run(max_wall_s=None if a.max_wall_minutes is None else 60.0 * a.max_wall_minutes)
    print(json.dumps(res), flush=True)
    if a.export:
        from .export import export

        export(tr.actor, a.export, doc=f"lcx-train {a.run_dir} steps {tr.steps}")
        print(f"exported {a.export}", file=sys.stderr)


def cmd_export(a):
    import torch

    from . import config
    from .export import OPSET, export
    from .networks import Actor

    ck = torch.load(a.checkpoint, weights_only=False)
    cfg = config.from_dict(ck["cfg"])
    actor = Actor(cfg.network.hidden_units, cfg.network.num_layers)
    actor.load_state_dict(ck["actor"])
    export(actor, a.out, doc=f"lcx-train {a.checkpoint} steps {ck['steps']}")
    print(f"exported {a.out} ({os.path.getsize(a.out)} bytes) from {a.checkpoint}: {ck['steps']} steps", file=sys.stderr)
    if a.yaml:
        from .trainer import Trainer  # noqa: F401 (import check only)

        meta = {
            "model": os.path.basename(a.out),
            "format": f"ML-Agents 2.0 ONNX layout (docs/design.md#6-policy-file-format), opset {OPSET}",
            "algorithm": "MA-POCA (lcx_train, PyTorch)",
            "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%MZ"),
            "seed": cfg.seed,
            "steps": int(ck["steps"]),
            "updates": int(ck["updates"]),
            "episodes": int(ck["episodes"]),
            "wall_s": round(float(ck["wall_s"]), 1),
            "steps_per_s": round(ck["steps"] / max(ck["wall_s"], 1e-9), 1),
            "config": config.to_dict(cfg),
            "evaluation": a.evaluation or "not evaluated",
        }
        if cfg.curriculum is not None:
            import lcx_env

            from .trainer import _curriculum_kwargs

            c = lcx_env.Curriculum(**_curriculum_kwargs(cfg))
            for d in ck["episode_ends"]:
                c.episode_finished(d)
            meta["final_curriculum"] = dict(c.current())
        with open(a.yaml, "w") as f:
            yaml.safe_dump(meta, f, sort_keys=False)
        print(f"wrote {a.yaml}", file=sys.stderr)


def cmd_bench(a):
    if a.trainer:
        import torch

        from .trainer_bench import measure

        res = measure(a.trainer, a.updates, _parse_set(a.set), log=lambda s: print(s, file=sys.stderr, flush=True))
        res.update(config=a.trainer, torch_threads=torch.get_num_threads(), gomp_spincount=os.environ.get("GOMP_SPINCOUNT"),
                   loadavg=os.getloadavg()[0])
        print(json.dumps(res), flush=True)
        return
    import torch

    import lcx_env

    from .networks import Actor

    if a.torch_threads:
        torch.set_num_threads(a.torch_threads)
    presets = lcx_env.presets()
    if a.preset not in presets:
        from .config import ConfigError

        raise ConfigError(f"--preset {a.preset!r}: not one of {', '.join(sorted(presets))}")
    env = lcx_env.BatchedEnv(a.worlds, a.agents, 1, a.obstacles, 0.0, threads=a.threads, **presets[a.preset])
    k = a.worlds * a.agents
    rng = np.random.default_rng(0)
    cont = rng.uniform(-1, 1, (k, 3)).astype(np.float32)
    disc = (rng.random(k) < 0.1).astype(np.uint8)
    env.reset(1)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    for i in range(a.decisions):
        if i % 10 == 0:
            cont = rng.uniform(-1, 1, (k, 3)).astype(np.float32)
        env.step(cont, disc)
    dt_env = time.perf_counter() - t0
    cpu_env = time.process_time() - cpu0
    actor = Actor(256, 2)
    obs = torch.from_numpy(env.observations())
    actor.act(obs)
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < a.secs:
        actor.act(obs)
        n += k
    dt_act = time.perf_counter() - t0
    res = {
        "worlds": a.worlds, "agents": a.agents, "obstacles": a.obstacles, "decisions": a.decisions, "preset": a.preset,
        "env_agent_steps_per_s": round(a.decisions * k / dt_env), "env_agent_steps_per_cpu_s": round(a.decisions * k / max(cpu_env, 1e-9)),
        "actor_samples_per_s": round(n / dt_act), "torch_threads": torch.get_num_threads(),
        "loadavg": os.getloadavg()[0],
    }
    print(json.dumps(res))


def cmd_env_eval(a):
    """Teacher or checkpoint in the training env until 1500 observations (a quick stand-in for eval_lcx_up.py)."""
    import torch

    from . import bc

    if a.torch_threads:
        torch.set_num_threads(a.torch_threads)
    if a.checkpoint:
        from .config import from_dict
        from .networks import Actor

        ck = torch.load(a.checkpoint, weights_only=False)
        net = from_dict(ck["cfg"]).network
        actor = Actor(net.hidden_units, net.num_layers)
        actor.load_state_dict(ck["actor"])
        pol = bc.actor_policy(actor, deterministic=not a.stochastic, generator=torch.Generator().manual_seed(a.seed))
        name = a.checkpoint + (" stochastic" if a.stochastic else " deterministic")
    else:
        from .teacher import teacher_actions

        pol = lambda o: teacher_actions(o, a.teacher)  # noqa: E731
        name = "teacher " + a.teacher
    res = bc.env_eval(pol, worlds=a.worlds, seed=a.seed, obstacles=a.obstacles, target=a.target, max_decisions=a.max_decisions,
                      log=lambda s: print(s, file=sys.stderr, flush=True))
    res["policy"] = name
    print(json.dumps(res))


def cmd_plot(a):
    from .plot import plot_run

    print(plot_run(a.run_dir))


def cmd_make_test_model(a):
    from .make_test_model import run

    run(a)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m lcx_train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--config")
    t.add_argument("--run-dir", required=True)
    t.add_argument("--resume", action="store_true")
    t.add_argument("--max-wall-minutes", type=float)
    t.add_argument("--export", help="write an ONNX policy here at the end")
    t.add_argument("--set", action="append", help="override, e.g. poca.learning_rate=1e-4")
    e = sub.add_parser("export")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--out", required=True)
    e.add_argument("--yaml")
    e.add_argument("--evaluation", help="evaluation status text for the YAML")
    b = sub.add_parser("bench")
    b.add_argument("--worlds", type=int, default=16)
    b.add_argument("--agents", type=int, default=4)
    b.add_argument("--obstacles", type=int, default=10)
    b.add_argument("--decisions", type=int, default=300)
    b.add_argument("--threads", type=int, default=1)
    b.add_argument("--torch-threads", type=int, default=0)
    b.add_argument("--secs", type=float, default=3.0)
    b.add_argument("--preset", default="bounded", help="the env's world preset: a name in lcx_env.presets()")
    b.add_argument("--trainer", help="a training config: time the trainer end to end on it instead")
    b.add_argument("--updates", type=int, default=3, help="with --trainer: timed updates (after one warm-up)")
    b.add_argument("--set", action="append", help="with --trainer: override, e.g. poca.num_epoch=1")
    v = sub.add_parser("env-eval", help="a teacher or a checkpoint in the training env until 1500 observations")
    v.add_argument("--teacher", default="greedy_plus")
    v.add_argument("--checkpoint")
    v.add_argument("--stochastic", action="store_true")
    v.add_argument("--worlds", type=int, default=4)
    v.add_argument("--seed", type=int, default=1)
    v.add_argument("--obstacles", type=int, default=10)
    v.add_argument("--target", type=int, default=1500)
    v.add_argument("--max-decisions", type=int, default=100_000)
    v.add_argument("--torch-threads", type=int, default=1)
    p = sub.add_parser("plot")
    p.add_argument("--run-dir", required=True)
    from .make_test_model import __doc__ as mtm_doc
    from .make_test_model import add_arguments as mtm_arguments

    mtm = sub.add_parser("make-test-model", help="a random-weight ML-Agents-layout model for lcx-agent's tests",
                         description=mtm_doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    mtm_arguments(mtm)
    a = ap.parse_args(argv)
    cmds = {"train": cmd_train, "export": cmd_export, "bench": cmd_bench, "plot": cmd_plot, "env-eval": cmd_env_eval,
            "make-test-model": cmd_make_test_model}
    from .config import ConfigError

    try:
        cmds[a.cmd](a)
    except ConfigError as e:  # an unknown key or a bad value in --config / --set: a usage error, not a traceback
        ap.exit(2, f"{ap.prog}: error: {e}\n")


if __name__ == "__main__":
    main()
