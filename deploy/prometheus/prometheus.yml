# Prometheus for rotorwatch: the compose demo's configuration, and the model for a fleet.
# `promtool check config deploy/prometheus/prometheus.yml` checks it (tests/deploy.rs does).
global:
  scrape_interval: 15s
  evaluation_interval: 15s
  external_labels:
    # Names this Prometheus when several send to one global view (federation or
    # remote write, see deploy/README.md "Running a fleet").
    site: demo

rule_files:
  - rules/rotorwatch.rules.yml

alerting:
  alertmanagers:
    - static_configs:
        - targets: ["alertmanager:9093"]

scrape_configs:
  - job_name: rotorwatch
    metrics_path: /metrics
    static_configs:
      # One daemon per sensor host. In a fleet, list the hosts here or, better, in a file
      # that the inventory writes:
      #   file_sd_configs:
      #     - files: ["/etc/prometheus/rotorwatch-hosts/*.yml"]
      - targets: ["rotorwatch:8080"]
        labels:
          site: demo
    relabel_configs:
      # The dashboards link a channel to http://<instance>/#/channel/<id>. Inside compose
      # the daemon is rotorwatch:8080, which the browser on the host cannot resolve; the
      # compose file publishes it as localhost:8080, so that is what the link must say.
      # Drop this rule where the scrape address is also the address people use.
      - source_labels: [__address__]
        regex: rotorwatch:8080
        target_label: instance
        replacement: localhost:8080

  - job_name: prometheus
    static_configs:
      - targets: ["localhost:9090"]

# Beyond one site: each site's Prometheus keeps scraping its own daemons and forwards
# the rotorwatch series to a central store (Thanos, Mimir, VictoriaMetrics, or another
# Prometheus started with --web.enable-remote-write-receiver):
#
# remote_write:
#   - url: https://metrics.example.internal/api/v1/write
#     write_relabel_configs:
#       - source_labels: [__name__]
#         regex: "rotorwatch_.*|up"
#         action: keep
