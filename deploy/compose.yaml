# The pipeline on one host with docker compose (or podman compose), from the repository root:
#   docker compose -f deploy/compose.yaml up -d --build
#   docker compose -f deploy/compose.yaml run --rm select      # one selection (profile "batch")
# iceoryx2 needs the aggregator and the workers to share /dev/shm and its root /tmp/iceoryx2,
# and to run as one user. deploy/README.md explains each setting and the sizing.
name: tessera

x-tessera: &tessera
  image: tessera:0.1.0
  user: "999:999"
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  environment:
    TESSERA_CONFIG: /etc/tessera/tessera.toml
  volumes:
    - iceoryx2-root:/tmp/iceoryx2
    - data:/var/lib/tessera
    - ./tessera.toml:/etc/tessera/tessera.toml:ro

services:
  aggregator:
    <<: *tessera
    build:
      context: ..
      dockerfile: deploy/Containerfile
    command: [aggregate, --out, /var/lib/tessera/dataset, --metrics-addr, "0.0.0.0:9464",
              --log-format, json]
    # The owner of the pipeline's /dev/shm, which the workers join. Docker's default is 64 MiB;
    # the transport in tessera.toml admits 16 workers of 18 MiB each (README, "Sizing shared
    # memory"): 16 x 18.1 MiB + 1 MiB for the services = 291.2 MiB,
    # rounded up.
    ipc: shareable
    shm_size: 320m
    # SIGTERM drains and commits; 120 s covers the measured drain with a wide margin.
    stop_signal: SIGTERM
    stop_grace_period: 120s
    restart: on-failure
    ports: ["127.0.0.1:9464:9464"]
    healthcheck:
      # The image has no HTTP client: bash's /dev/tcp asks /readyz for its status line.
      test: ["CMD", "bash", "-c",
             "exec 3<>/dev/tcp/127.0.0.1/9464 && printf 'GET /readyz HTTP/1.0\\r\\n\\r\\n' >&3 && head -c 12 <&3 | grep -q ' 200'"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 60s

  worker-0:
    <<: *tessera
    command: [worker, replay, --data, /var/lib/tessera/inbox/0, --follow, --worker-id, "0",
              --metrics-addr, "0.0.0.0:9470", --log-format, json]
    # Joins the aggregator's IPC namespace and /dev/shm (shm_size is the aggregator's).
    ipc: "service:aggregator"
    depends_on:
      aggregator:
        condition: service_healthy
        # A restarted aggregator gets a new /dev/shm: restart the workers with it.
        restart: true
    stop_grace_period: 45s
    restart: on-failure
    ports: ["127.0.0.1:9470:9470"]

  worker-1:
    <<: *tessera
    command: [worker, replay, --data, /var/lib/tessera/inbox/1, --follow, --worker-id, "1",
              --metrics-addr, "0.0.0.0:9471", --log-format, json]
    ipc: "service:aggregator"
    depends_on:
      aggregator:
        condition: service_healthy
        restart: true
    stop_grace_period: 45s
    restart: on-failure
    ports: ["127.0.0.1:9471:9471"]

  # One selection: `docker compose -f deploy/compose.yaml run --rm select`; schedule it from the
  # host (cron, or a systemd timer running that command). Reads only committed files.
  select:
    <<: *tessera
    profiles: [batch]
    command: [select, --data, /var/lib/tessera/dataset, --ledger, /var/lib/tessera/ledger,
              --budget, "1000", --out, /var/lib/tessera/batches]
    restart: "no"

volumes:
  # The dataset, ledger, batches and inboxes.
  data: {}
  # The iceoryx2 root, shared by every container: a tmpfs (node and service files, a few KiB),
  # owned by the pipeline's user, gone when the last container using it stops.
  iceoryx2-root:
    driver: local
    driver_opts:
      type: tmpfs
      device: tmpfs
      o: "size=16m,uid=999,gid=999,mode=0700"
