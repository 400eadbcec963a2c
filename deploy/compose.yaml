# The demo stack: rotorwatch with its simulated compressor rotor, Prometheus with the
# alert rules, Alertmanager, and Grafana with the dashboards provisioned.
#
#   podman compose -f deploy/compose.yaml up --build      (or: docker compose ...)
#
# then the viewer at http://localhost:8080, Prometheus at http://localhost:9090 (alerts),
# Alertmanager at http://localhost:9093 and Grafana at http://localhost:3000
# (dashboards folder "rotorwatch"; anonymous viewing is on, admin/admin to edit).
# Channel demo-ball develops a ball defect after 10 minutes (--fault-after 600), and
# RotorwatchBearingDefect fires 5 minutes later.
name: rotorwatch-demo

services:
  rotorwatch:
    build:
      context: ..
      dockerfile: deploy/container/Containerfile
    image: localhost/rotorwatch:latest
    command: ["serve", "--demo", "--fault-after", "600", "--bind", "0.0.0.0:8080", "--log-format", "json"]
    user: "10001:10001"
    # The samples travel through shared memory: a DAQ publisher in another container
    # joins this IPC namespace with `ipc: "service:rotorwatch"` and mounts the same
    # iceoryx2 volume. In demo mode the publisher is inside the daemon.
    ipc: shareable
    shm_size: 256m
    volumes:
      - iceoryx2:/tmp/iceoryx2
      - rotorwatch-data:/var/lib/rotorwatch
    ports:
      - "8080:8080"
    read_only: true
    tmpfs:
      - /tmp:mode=1777
    cap_drop: [ALL]
    security_opt:
      - no-new-privileges:true
    stop_signal: SIGTERM
    stop_grace_period: 20s
    restart: unless-stopped

  prometheus:
    image: docker.io/prom/prometheus:v2.53.0
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.path=/prometheus
      - --web.enable-lifecycle
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./prometheus/rules:/etc/prometheus/rules:ro
      - prometheus-data:/prometheus
    ports:
      - "9090:9090"
    depends_on: [rotorwatch, alertmanager]
    restart: unless-stopped

  alertmanager:
    image: docker.io/prom/alertmanager:v0.27.0
    command:
      - --config.file=/etc/alertmanager/alertmanager.yml
      - --storage.path=/alertmanager
    volumes:
      - ./alertmanager/alertmanager.yml:/etc/alertmanager/alertmanager.yml:ro
    ports:
      - "9093:9093"
    restart: unless-stopped

  grafana:
    image: docker.io/grafana/grafana-oss:11.1.0
    environment:
      GF_SECURITY_ADMIN_USER: admin
      GF_SECURITY_ADMIN_PASSWORD: admin
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /var/lib/grafana/dashboards/rotorwatch/fleet-overview.json
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ../dashboards:/var/lib/grafana/dashboards/rotorwatch:ro
      - grafana-data:/var/lib/grafana
    ports:
      - "3000:3000"
    depends_on: [prometheus]
    restart: unless-stopped

volumes:
  iceoryx2: {}
  rotorwatch-data: {}
  prometheus-data: {}
  grafana-data: {}
