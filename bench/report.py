#!/usr/bin/env python3
"""Parses the logs written by scripts/bench.sh and prints/saves one table.

usage: report.py LOGDIR OUT.md OUT.csv

Only the standard library. A figure whose log is missing or unparseable is
reported as "n/a" with the reason, and the exit status is 1.
"""

import csv
import json
import os
import re
import sys

UNITS = {"": 1.0, "K": 1e3, "M": 1e6, "G": 1e9}
TIME_UNITS = {"ps": 1e-12, "ns": 1e-9, "µs": 1e-6, "us": 1e-6, "ms": 1e-3, "s": 1.0}


def read(logdir, name):
    try:
        with open(os.path.join(logdir, name), encoding="utf-8", errors="replace") as f:
            return f.read()
    except OSError:
        return None


def fmt(x, digits=0):
    if x is None:
        return "n/a"
    return f"{x:,.{digits}f}"


class Table:
    def __init__(self):
        self.rows = []  # (key, figure, unit, target, measured, verdict)
        self.problems = []

    def add(self, key, figure, unit, target, measured, verdict="", value=None, value2=None):
        """value/value2: the numbers in the CSV (for "p50 / p99" rows, p50 and p99;
        for env rows, wall rate and per-CPU-second rate)."""
        self.rows.append((key, figure, unit, target, measured, verdict, value, value2))

    def missing(self, key, figure, unit, target, why):
        self.problems.append(f"{figure}: {why}")
        self.add(key, figure, unit, target, f"n/a ({why})", "n/a")


def step_status(steps, key):
    s = steps.get(key)
    if s is None:
        return "step not run"
    rc = s["rc"]
    if rc == "0":
        return None
    if rc in ("124", "137"):
        return f"timed out after {s['secs']} s"
    return f"exit {rc}"


def complex_insert(t, logdir, steps):
    text = read(logdir, "complex.log")
    why = step_status(steps, "complex")
    for n in (1000, 100000):
        fig = f"complex insertions, {n:,} observations of 3-8 landmarks (criterion median)"
        m = None
        if text:
            m = re.search(
                rf"complex_insert/observations/{n}\s.*?thrpt:\s*\[\s*[\d.]+ \w*elem/s\s+([\d.]+) (\w?)elem/s",
                text,
                re.S,
            )
        if m:
            rate = float(m.group(1)) * UNITS[m.group(2)]
            t.add(f"complex_insert_{n}", fig, "observations/s", "none stated (report)", fmt(rate), value=rate)
        else:
            t.missing(f"complex_insert_{n}", fig, "observations/s", "none stated (report)", why or "no 'thrpt:' line in complex.log")


def server_load(t, logdir, steps):
    text = read(logdir, "load.log") or ""
    why = step_status(steps, "load")
    phases = {}
    for m in re.finditer(
        r"^(.*?)\s+(\d+) req\s+(\d+) req/s\s+(\d+) obs/s\s+p50\s+([\d.]+) ms\s+p99\s+([\d.]+) ms", text, re.M
    ):
        phases[m.group(1).strip()] = {
            "rps": float(m.group(3)),
            "p50": float(m.group(5)),
            "p99": float(m.group(6)),
        }
    early = phases.get("empty complex, 1 obs/request")
    late_name = next((k for k in phases if k.startswith("after ") and k.endswith("observations, 1 obs/request")), None)
    late = phases.get(late_name) if late_name else None
    batched = phases.get("after that, 4 obs/request")
    unit = "requests/s"
    target = ">= 5,000"
    grown = re.sub(r",? 1 obs/request$", "", late_name) if late_name else "after growth"
    for key, label, ph in (
        ("server_rps_empty", "server acknowledged requests/s, 64 clients, empty complex (1 obs/request)", early),
        ("server_rps_grown", f"server acknowledged requests/s, 64 clients, {grown} (1 obs/request)", late),
    ):
        if ph:
            t.add(key, label, unit, target, fmt(ph["rps"]), "ok" if ph["rps"] >= 5000 else "BELOW TARGET", value=ph["rps"])
        else:
            t.missing(key, label, unit, target, why or "phase line not found in load.log")
    for key, label, ph in (
        ("server_latency_empty", "server latency p50 / p99, 64 clients, empty complex", early),
        ("server_latency_grown", f"server latency p50 / p99, 64 clients, {grown}", late),
    ):
        if ph:
            t.add(key, label, "ms", "report", f"{ph['p50']:.2f} / {ph['p99']:.2f}", value=ph["p50"], value2=ph["p99"])
        else:
            t.missing(key, label, "ms", "report", why or "phase line not found in load.log")
    if early and late:
        r = late["rps"] / early["rps"]
        t.add("server_ratio", "server rate after growth / before (no slow-down)", "ratio", "~1 (>= 0.9)", f"{r:.2f}", "ok" if r >= 0.9 else "SLOWER", value=r)
    else:
        t.missing("server_ratio", "server rate after growth / before (no slow-down)", "ratio", "~1 (>= 0.9)", why or "phases missing")
    if batched:
        t.add("server_rps_batched", "server requests/s after growth, 4 obs/request", unit, "report", f"{fmt(batched['rps'])} (p50 {batched['p50']:.2f} ms, p99 {batched['p99']:.2f} ms)", value=batched["rps"])


def env(t, logdir, steps):
    text = read(logdir, "env.log") or ""
    why = step_status(steps, "env")
    # each result line is preceded by its "... per CPU-second" line
    cpu_rates = [float(m.group(1)) for m in re.finditer(r"s CPU: (\d+) per CPU-second", text)]
    results = list(re.finditer(r"^\[(.*?)\] (single thread|all cores \((\d+)\)): (\d+) agent-decisions/s", text, re.M))
    found = {}
    for i, m in enumerate(results):
        conf = "shortcut" if m.group(1).startswith("free-space") else "rapier"
        mode = "single" if m.group(2) == "single thread" else "all"
        found[(conf, mode)] = (float(m.group(4)), cpu_rates[i] if i < len(cpu_rates) else None, m.group(3))
    for conf, conf_label in (("shortcut", "free-space shortcut on (default)"), ("rapier", "rapier every physics step")):
        for mode in ("single", "all"):
            v = found.get((conf, mode))
            cores = v[2] if v and v[2] else "all"
            label = f"batched env agent-decisions/s, {conf_label}, " + ("single thread" if mode == "single" else f"all cores ({cores})")
            target = ">= 100,000 (total)" if (conf == "shortcut" and mode == "all") else "report"
            key = f"env_{conf}_{mode}"
            if v:
                measured = f"{fmt(v[0])} wall" + (f" ({fmt(v[1])} per CPU-second)" if v[1] is not None else "")
                verdict = ("ok" if v[0] >= 100000 else "BELOW TARGET") if target != "report" else ""
                t.add(key, label, "agent-decisions/s", target, measured, verdict, value=v[0], value2=v[1])
            else:
                t.missing(key, label, "agent-decisions/s", target, why or "result line not found in env.log")


def lockstep(t, logdir, steps):
    text = read(logdir, "lockstep.log") or ""
    why = step_status(steps, "lockstep")
    for key, name, label in (
        ("lockstep_http", "HTTP", "lockstep sim over HTTP, 4 agents (loopback)"),
        ("lockstep_stream", "the act stream", "lockstep sim over the act stream (WebSocket), 4 agents (loopback)"),
    ):
        m = re.search(r"lockstep over " + re.escape(name) + r", 4 agents: .*?= (\d+) ticks/s = (\d+) agent-decisions/s", text)
        if m:
            t.add(key, label, "agent-decisions/s", "report", f"{fmt(float(m.group(2)))} ({fmt(float(m.group(1)))} ticks/s)", value=float(m.group(2)))
        else:
            t.missing(key, label, "agent-decisions/s", "report", why or "result line not found in lockstep.log")


def inference(t, logdir, steps):
    text = read(logdir, "inference.log") or ""
    why = step_status(steps, "inference")
    rows = {}
    for m in re.finditer(r"^(.*?)\s+n=(\d+)\s+p50\s+([\d.]+) us\s+p99\s+([\d.]+) us\s+mean\s+([\d.]+) us", text, re.M):
        rows[m.group(1).strip()] = (float(m.group(3)), float(m.group(4)), float(m.group(5)))
    for key, name, label in (
        ("inference_det", "onnx deterministic (infer)", "policy inference p50 / p99, ONNX deterministic, batch 1, 1 thread"),
        ("inference_sto", "onnx stochastic (infer)", "policy inference p50 / p99, ONNX stochastic, batch 1, 1 thread"),
        ("inference_whole", "onnx deterministic, whole graph", "policy inference p50 / p99, ONNX deterministic, whole graph (--full-graph)"),
        ("decision_onnx", "decision: encode + onnx deterministic", "decision p50 / p99: encode + ONNX deterministic (a new grid each call)"),
        ("decision_greedy", "decision: encode + greedy", "decision p50 / p99: encode + greedy"),
    ):
        v = rows.get(name)
        if v:
            t.add(key, label, "us", "report", f"{v[0]:.1f} / {v[1]:.1f} (mean {v[2]:.1f})", value=v[0], value2=v[1])
        else:
            t.missing(key, label, "us", "report", why or f"'{name}' line not found in inference.log")
    for key, name in (("criterion_det", "onnx_deterministic_infer"), ("criterion_sto", "onnx_stochastic_infer")):
        m = re.search(rf"{name}\s.*?time:\s*\[\s*[\d.]+ \S+\s+([\d.]+) (\S+)", text, re.S)
        if m and m.group(2) in TIME_UNITS:
            us = float(m.group(1)) * TIME_UNITS[m.group(2)] * 1e6
            t.add(key, f"criterion {name} (median of means)", "us", "report", f"{us:.1f}", value=us)


def runs(t, logdir, steps, meta):
    obs_target = 300 if meta.get("quick") == "1" else 1500
    for key, label in (
        ("up-lcca", "lcca"),
        ("up-greedy", "greedy"),
        ("up-onnx", "models/test-policy.onnx --stochastic"),
    ):
        fig = f"wall time, 4-agent {obs_target}-observation lockstep run, --policy {label}"
        why = step_status(steps, key)
        s = read(logdir, f"{key}.summary.json")
        if s is None:
            t.missing(key, fig, "s", "report", why or "no summary.json")
            continue
        try:
            j = json.loads(s)
        except ValueError as e:
            t.missing(key, fig, "s", "report", f"summary.json unparseable: {e}")
            continue
        c = j.get("counts_at_target", [None] * 3)
        measured = (
            f"{j['wall_s']:.1f} ({j.get('observations')} obs, {j.get('ticks')} ticks, "
            f"{j.get('requests')} requests, simplices {c[0]}/{c[1]}/{c[2]})"
        )
        verdict = ""
        if why or j.get("failures") or (j.get("observations") or 0) < obs_target:
            verdict = ("FAILED: " + "; ".join(j.get("failures") or [why])) if why or j.get("failures") else "short"
            t.problems.append(f"{fig}: {why or ''} {'; '.join(j.get('failures') or [])}".strip())
        t.add(key, fig, "s", "report", measured, verdict, value=j["wall_s"])


def main():
    logdir, out_md, out_csv = sys.argv[1:4]
    meta = {}
    for line in (read(logdir, "meta.env") or "").splitlines():
        if "=" in line:
            k, v = line.split("=", 1)
            meta[k] = v
    steps = {}
    steps_text = read(logdir, "steps.tsv") or ""
    step_rows = list(csv.DictReader(steps_text.splitlines(), delimiter="\t"))
    for r in step_rows:
        steps[r["key"]] = r

    t = Table()
    complex_insert(t, logdir, steps)
    server_load(t, logdir, steps)
    env(t, logdir, steps)
    lockstep(t, logdir, steps)
    inference(t, logdir, steps)
    runs(t, logdir, steps, meta)

    def cell(r):
        measured = r[4] + (f" **{r[5]}**" if r[5] and r[5] != "ok" and r[5] != "n/a" else (" ok" if r[5] == "ok" else ""))
        return [r[1], r[2], r[3], measured]

    header = ["figure", "unit", "target", "measured"]
    body = [cell(r) for r in t.rows]
    widths = [max(len(x[i]) for x in [header] + body) for i in range(4)]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"

    table = [line(header), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [line(b) for b in body]
    print("\n".join(table))

    quick = meta.get("quick") == "1"
    md = []
    md.append(f"# LCX benchmarks, {meta.get('date_utc', '?')}{' (--quick)' if quick else ''}")
    md.append("")
    md.append(f"Command: `scripts/bench.sh{' --quick' if quick else ''}`; commit `{meta.get('commit_short', '?')}` "
              f"({meta.get('commit_subject', '')}); {meta.get('dirty_files', '?')} tracked files modified in the work tree "
              "(other engineers edit it concurrently).")
    md.append("")
    md.append("Machine: " + ", ".join(
        [f"{meta.get('nproc', '?')} cores ({meta.get('cpu_model', '?')})", meta.get("mem_total", "?"), meta.get("kernel", "?"), meta.get("rustc", "?")]
    ) + ".")
    md.append(f"Load average (1/5/15 min) before: {meta.get('load_before', '?')}; after: {meta.get('load_after', '?')}. "
              "This machine is shared with other engineers' builds and tests, so wall-clock figures are noisy "
              "and pessimistic; the env bench also gives per-CPU-second rates, which are less affected.")
    md.append("")
    md += table
    md.append("")
    md.append("Steps (wall time and load average at start/end of each):")
    md.append("")
    md.append("| step | exit | seconds | load at start | load at end |")
    md.append("|---|---|---|---|---|")
    for r in step_rows:
        md.append(f"| {r['name']} | {r['rc']} | {r['secs']} | {r['load_at_start']} | {r['load_at_end']} |")
    md.append("")
    logs_rel = os.path.basename(os.path.normpath(logdir))
    md.append(f"Raw output of every step: [`{logs_rel}/`]({logs_rel}/).")
    if t.problems:
        md.append("")
        md.append("Problems:")
        md.append("")
        md += [f"- {p}" for p in t.problems]
    with open(out_md, "w", encoding="utf-8") as f:
        f.write("\n".join(md) + "\n")

    with open(out_csv, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["key", "figure", "unit", "target", "measured", "verdict", "value", "value2", "date_utc", "commit", "nproc", "load_before", "load_after"])
        for r in t.rows:
            w.writerow(list(r[:6]) + ["" if x is None else f"{x:.6g}" for x in r[6:]] + [meta.get("date_utc", ""), meta.get("commit_short", ""), meta.get("nproc", ""),
                                  meta.get("load_before", ""), meta.get("load_after", "")])
    if t.problems:
        print("\nproblems:", *t.problems, sep="\n- ")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
