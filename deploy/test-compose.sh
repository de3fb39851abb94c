#!/usr/bin/env bash
# The docker compose deployment, end to end, on this machine (run by
# scripts/test.sh when a Docker engine answers; without one, scripts/test.sh
# fails under CI=true and lists the skip in its summary elsewhere; run by
# hand without one, this script stops at once saying so). Steps:
#   1. build lcx:local offline (deploy/build-images.sh; LCX_PROFILE=debug by
#      default here: the binaries the test suite already built);
#   2. a short run on a project of its own: the agents stop by themselves at
#      LCX_OBSERVATIONS, outboxes flushed;
#   3. the main run: wait for 300 observations, /complex from the host
#      against /complex/curve;
#   4. `restart server`, then SIGKILL + start: everything acknowledged before
#      is still there, the agents carry on by themselves;
#   5. agent-1 off the network for a few seconds and back;
#   6. stop the agents (SIGTERM: final flush), then: server observations ==
#      distinct (agent, seq) in the agents' logs, the complex == the union of
#      all observations, nothing pending in any outbox;
#   7. `down -v` always (trap), leaving no container, network or volume.
# Figures (build times, observations, restart and disconnect outcomes) are
# printed as `figure: ...` lines.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
COMPOSE=(docker-compose)
command -v docker-compose >/dev/null 2>&1 || COMPOSE=(docker compose)
FILE=deploy/compose.yaml
TMP="$(mktemp -d)"
# An image tag of its own: a user's lcx:local is left as it is.
export LCX_IMAGE="${LCX_IMAGE:-lcx:test}"
PROJECTS=()

cleanup() {
    local rc=$?
    for p in "${PROJECTS[@]}"; do
        "${COMPOSE[@]}" -f "$FILE" -p "$p" down -v --remove-orphans >/dev/null 2>&1 || true
    done
    rm -rf "$TMP"
    exit $rc
}
trap cleanup EXIT

fail() { echo "test-compose: FAILED: $*" >&2; exit 1; }
docker info >/dev/null 2>&1 || fail "no Docker engine answers \`docker info\` here"
figure() { echo "figure: $*"; }
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
get() { curl -sf --max-time 10 "http://127.0.0.1:$SERVER_PORT$1"; }
observations() { get /healthz | python3 -c 'import json,sys; print(json.load(sys.stdin)["observations"])' 2>/dev/null || echo 0; }
wait_for() { # wait_for N SECONDS: until the server holds N observations
    local deadline=$(( $(date +%s) + $2 ))
    until [[ "$(observations)" -ge "$1" ]]; do
        [[ $(date +%s) -lt $deadline ]] || fail "fewer than $1 observations after $2 s (have $(observations))"
        sleep 1
    done
}
wait_healthy() {
    local deadline=$(( $(date +%s) + 60 ))
    until get /healthz >/dev/null; do
        [[ $(date +%s) -lt $deadline ]] || fail "server not healthy within 60 s"
        sleep 0.5
    done
}
container() { "${COMPOSE[@]}" -f "$FILE" -p "$1" ps -q "$2"; }
# simplices FILE: the server's simplices now, one list per line
simplices() { get /complex | python3 -c 'import json,sys; d=json.load(sys.stdin); print("\n".join(json.dumps(s) for k in "012" for s in d["simplices"][k]))' > "$1"; }
# kept BEFORE AFTER: every simplex in BEFORE is in AFTER
kept() { python3 -c 'import sys; a=set(open(sys.argv[1])); b=set(open(sys.argv[2])); sys.exit(0 if a and a <= b else 1)' "$1" "$2"; }

# --- 1. images --------------------------------------------------------------
t0=$(date +%s)
LCX_PROFILE="${LCX_PROFILE:-debug}" deploy/build-images.sh
figure "image build: $(( $(date +%s) - t0 )) s (LCX_PROFILE=${LCX_PROFILE:-debug})"
t0=$(date +%s)
LCX_PROFILE="${LCX_PROFILE:-debug}" deploy/build-images.sh
figure "image build again (warm): $(( $(date +%s) - t0 )) s"

export LCX_CLOCK=lockstep

# --- 2. a short run that stops by itself -------------------------------------
P1="lcxstop$$"; PROJECTS+=("$P1")
SERVER_PORT=$(free_port); SIM_PORT=$(free_port)
export LCX_SERVER_PORT="127.0.0.1:$SERVER_PORT" LCX_SIM_PORT="127.0.0.1:$SIM_PORT" LCX_OBSERVATIONS=200
"${COMPOSE[@]}" -f "$FILE" -p "$P1" up -d
deadline=$(( $(date +%s) + 300 ))
for i in 0 1 2 3; do
    id="$(container "$P1" "agent-$i")"
    until [[ "$(docker inspect -f '{{.State.Status}}' "$id")" == exited ]]; do
        [[ $(date +%s) -lt $deadline ]] || fail "agent-$i did not stop by itself at $LCX_OBSERVATIONS observations"
        sleep 1
    done
    code="$(docker inspect -f '{{.State.ExitCode}}' "$id")"
    [[ "$code" == 0 ]] || fail "agent-$i exited with $code"
    docker logs "$id" 2>/dev/null | tail -n 1 | python3 -c '
import json, sys
s = json.loads(sys.stdin.read())
assert s["unacked_at_exit"] == 0 and s["observations_pending"] == 0, s' || fail "agent-$i left observations unacknowledged"
done
n=$(observations)
[[ "$n" -ge 200 ]] || fail "stopped at $n < 200 observations"
figure "self-stop: 4 agents exited 0 at $n observations (target 200), nothing pending"
"${COMPOSE[@]}" -f "$FILE" -p "$P1" down -v >/dev/null 2>&1

# --- 3. the main run ---------------------------------------------------------
P="lcxtest$$"; PROJECTS+=("$P")
SERVER_PORT=$(free_port); SIM_PORT=$(free_port)
export LCX_SERVER_PORT="127.0.0.1:$SERVER_PORT" LCX_SIM_PORT="127.0.0.1:$SIM_PORT" LCX_OBSERVATIONS=100000000
t0=$(date +%s)
"${COMPOSE[@]}" -f "$FILE" -p "$P" up -d
wait_for 300 300
figure "main run: 300 observations $(( $(date +%s) - t0 )) s after up"
get /complex > "$TMP/complex.json"
get /complex/curve > "$TMP/curve.json"
python3 - "$TMP/complex.json" "$TMP/curve.json" <<'PY' || fail "/complex and /complex/curve disagree"
import json, sys
c, k = (json.load(open(p)) for p in sys.argv[1:])
# The run goes on between the two reads: the curve (read second) is at least
# as long, and its point at the complex's observation count must match.
n = c["observations"]
assert k["observations"] == len(k["counts"]) >= n, (n, k["observations"])
counts = [c["counts"][d] for d in "012"]
assert counts == k["counts"][n - 1], (counts, k["counts"][n - 1])
assert [len(c["simplices"][d]) for d in "012"] == counts
print(f"figure: /complex at {n} observations: counts {counts} == the curve's point {n}")
PY
curl -sf --max-time 10 "http://127.0.0.1:$SIM_PORT/world" >/dev/null || fail "the sim's /world is not published"
# writes need the agent's token: a client on the host posting as agent 0 is refused
code=$(curl -s -o /dev/null -w '%{http_code}' --max-time 10 -X POST -H 'Content-Type: application/json' \
    -d '{"agent":0,"observations":[{"seq":999999,"landmarks":[1]}]}' "http://127.0.0.1:$SERVER_PORT/v1/observations")
[[ "$code" == 401 ]] || fail "a post without a token got $code, not 401"
figure "a post as agent 0 without its token: 401"
# and so does the sim: a registration from the host without a token is refused
code=$(curl -s -o /dev/null -w '%{http_code}' --max-time 10 -X POST -H 'Content-Type: application/json' \
    -d '{}' "http://127.0.0.1:$SIM_PORT/v1/register")
[[ "$code" == 401 ]] || fail "a sim registration without a token got $code, not 401"
figure "a sim registration without a token: 401"

# --- 4. server restart, then SIGKILL -----------------------------------------
# survives WHAT CMD...: runs CMD against the server, then checks that every
# simplex acknowledged before is still there and that the agents go on
survives() {
    local what="$1"; shift
    local n_before; n_before=$(observations); simplices "$TMP/before"
    "$@" >/dev/null 2>&1
    wait_healthy
    simplices "$TMP/after"
    kept "$TMP/before" "$TMP/after" || fail "simplices acknowledged before the $what are missing"
    [[ $(observations) -ge $n_before ]] || fail "observations went down across the $what"
    wait_for $(( n_before + 50 )) 180
    figure "$what: $n_before observations before, all there after; agents went on to $(observations)"
}
kill_and_start() {
    docker kill -s KILL "$(container "$P" server)"
    "${COMPOSE[@]}" -f "$FILE" -p "$P" start server
}
survives restart "${COMPOSE[@]}" -f "$FILE" -p "$P" restart server
survives SIGKILL kill_and_start

# --- 5. one agent off the network ---------------------------------------------
net="${P}_default"
agent1="$(container "$P" agent-1)"
docker network disconnect "$net" "$agent1"
sleep 5
docker network connect "$net" "$agent1"
n_before=$(observations)
wait_for $(( n_before + 50 )) 180
figure "agent-1 off the network for 5 s and back; the run went on to $(observations)"

# --- 6. stop the agents, then check every observation ---------------------------
"${COMPOSE[@]}" -f "$FILE" -p "$P" stop -t 60 agent-0 agent-1 agent-2 agent-3 >/dev/null 2>&1
mkdir -p "$TMP/logs"
for i in 0 1 2 3; do
    id="$(container "$P" "agent-$i")"
    code="$(docker inspect -f '{{.State.ExitCode}}' "$id")"
    [[ "$code" == 0 ]] || { docker logs --tail 20 "$id" >&2; fail "agent-$i exited with $code"; }
    docker logs "$id" 2>/dev/null | tail -n 1 > "$TMP/logs/summary-$i.json"
done
docker cp "$(container "$P" agent-0):/logs/." "$TMP/logs/" >/dev/null
get /complex > "$TMP/complex.json"
python3 - "$TMP/logs" "$TMP/complex.json" <<'PY' || fail "the server's complex is not the union of the agents' observations"
import itertools, json, pathlib, sys
logs, complex_path = pathlib.Path(sys.argv[1]), sys.argv[2]
made, union = set(), set()
for path in sorted(logs.glob("agent-*.jsonl")):
    for line in path.read_text().splitlines():
        o = json.loads(line)
        key = (o["agent"], o["seq"])
        assert key not in made, f"(agent, seq) {key} logged twice"
        made.add(key)
        ids = sorted(set(o["landmarks"]))
        for k in (1, 2, 3):
            union.update(itertools.combinations(ids, k))
for i in range(4):
    s = json.loads((logs / f"summary-{i}.json").read_text())
    assert s["unacked_at_exit"] == 0 and s["observations_pending"] == 0, f"agent {i} left observations pending: {s}"
c = json.load(open(complex_path))
server = {tuple(s) for d in "012" for s in c["simplices"][d]}
assert c["observations"] == len(made), f"server holds {c['observations']} observations, the agents made {len(made)}"
assert server == union, f"{len(server - union)} simplices only on the server, {len(union - server)} only in the logs"
print(f"figure: end: {c['observations']} observations == {len(made)} distinct (agent, seq) in the logs; "
      f"complex ({len(server)} simplices) == their union; nothing pending")
PY
echo "test-compose: ok"
