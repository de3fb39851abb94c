# The 4-agent LCX exploration in containers: one server, one sim, four agents.
#
#   deploy/build-images.sh                      # once: builds lcx:local offline (no registry)
#   docker compose -f deploy/compose.yaml up    # or docker-compose 1.29: the same file
#
# Every setting is an environment variable with the same default as `lcx up`
# (see deploy/README.md); e.g. LCX_CLOCK=lockstep, LCX_POLICY=lcca,
# LCX_OBSERVATIONS=300. The agents stop by themselves once the server holds
# LCX_OBSERVATIONS observations (outboxes flushed, summary line in
# `docker compose logs`); the server and the sim keep serving so that the map
# can be read from the host: curl localhost:7700/complex. Writes need the
# posting agent's token: the server creates one per agent on first start
# (the `tokens` volume, owner-only), and each agent reads its own line. The
# sim reads the same file (read-only): registering and acting need the
# agent's token, which makes agent-N agent N in the sim too. Reads are open;
# the ports are published on the host's loopback only, and
# LCX_SERVER_PORT=0.0.0.0:7700 publishes the server on every interface.

x-agent: &agent
  image: ${LCX_IMAGE:-lcx:local}
  build:
    context: ..
    dockerfile: deploy/Dockerfile.online
  user: "10001:10001"
  read_only: true
  depends_on:
    server:
      condition: service_healthy
    sim:
      condition: service_started
  volumes:
    - agent-logs:/logs
    - tokens:/tokens:ro
  tmpfs:
    - /tmp
  environment: &agent-env
    LCX_SIM: http://sim:7100
    LCX_SERVER: http://server:7700
    LCX_TOKENS_FILE: /tokens/tokens
    LCX_OBSERVATIONS: ${LCX_OBSERVATIONS:-1500}
    RUST_LOG: ${RUST_LOG:-info}

services:
  server:
    image: ${LCX_IMAGE:-lcx:local}
    build:
      context: ..
      dockerfile: deploy/Dockerfile.online
    command: ["lcx-server", "--listen", "0.0.0.0:7700", "--db", "/data/lcx-server.db", "--tokens", "/tokens/tokens", "--create-tokens", "4"]
    user: "10001:10001"
    read_only: true
    volumes:
      - server-data:/data
      - tokens:/tokens
    tmpfs:
      - /tmp
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    ports:
      - "${LCX_SERVER_PORT:-127.0.0.1:7700}:7700"
    healthcheck:
      test: ["CMD", "lcx-server", "--health-check", "--listen", "0.0.0.0:7700"]
      interval: 2s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  sim:
    image: ${LCX_IMAGE:-lcx:local}
    build:
      context: ..
      dockerfile: deploy/Dockerfile.online
    command:
      - lcx-sim
      - serve
      - --listen
      - 0.0.0.0:7100
      - --clock
      - ${LCX_CLOCK:-realtime}
      - --agents
      - "4"
      - --wait-for
      - "4"
      - --starts
      - "4"
      - --seed
      - "${LCX_SEED:-1}"
      - --obstacles
      - "${LCX_OBSTACLES:-10}"
      - --destroy
      - "${LCX_DESTROY:-0}"
      - --tokens
      - /tokens/tokens
    user: "10001:10001"
    read_only: true
    # the server writes the tokens file on its first start
    depends_on:
      server:
        condition: service_healthy
    volumes:
      - tokens:/tokens:ro
    tmpfs:
      - /tmp
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    ports:
      - "${LCX_SIM_PORT:-127.0.0.1:7100}:7100"

  agent-0:
    <<: *agent
    command: ["lcx-agent", "--policy", "${LCX_POLICY:-/opt/lcx/models/policy.onnx}", "--agent-id", "0", "--seed", "${LCX_SEED:-1}000", "--name", "agent-0", "--observations-log", "/logs/agent-0.jsonl"]
  agent-1:
    <<: *agent
    command: ["lcx-agent", "--policy", "${LCX_POLICY:-/opt/lcx/models/policy.onnx}", "--agent-id", "1", "--seed", "${LCX_SEED:-1}001", "--name", "agent-1", "--observations-log", "/logs/agent-1.jsonl"]
  agent-2:
    <<: *agent
    command: ["lcx-agent", "--policy", "${LCX_POLICY:-/opt/lcx/models/policy.onnx}", "--agent-id", "2", "--seed", "${LCX_SEED:-1}002", "--name", "agent-2", "--observations-log", "/logs/agent-2.jsonl"]
  agent-3:
    <<: *agent
    command: ["lcx-agent", "--policy", "${LCX_POLICY:-/opt/lcx/models/policy.onnx}", "--agent-id", "3", "--seed", "${LCX_SEED:-1}003", "--name", "agent-3", "--observations-log", "/logs/agent-3.jsonl"]

volumes:
  server-data:
  agent-logs:
  tokens:
