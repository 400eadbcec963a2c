# The daemon's configuration, one for every sensor host of the DaemonSet; keep it equal
# to deploy/rotorwatch.toml (tests/deploy.rs checks that it is).
apiVersion: v1
kind: ConfigMap
metadata:
  name: rotorwatch-config
  namespace: rotorwatch
  labels:
    app.kubernetes.io/name: rotorwatch
data:
  rotorwatch.toml: |
    # rotorwatch on one sensor host: the configuration that deploy/systemd/rotorwatch.service,
    # the container image (/etc/rotorwatch/rotorwatch.toml) and the Kubernetes ConfigMap use.
    # `rotorwatch check-config deploy/rotorwatch.toml` checks it (tests/deploy.rs does).
    #
    # One daemon per sensor host: its DAQ publishes the host's accelerometers through shared
    # memory, and the site's Prometheus scrapes every host's /metrics.

    # The state directory of the systemd unit (StateDirectory=rotorwatch).
    data_dir = "/var/lib/rotorwatch"

    [http]
    # Prometheus on another host must reach /metrics: listen beyond loopback, and let the
    # host's firewall admit only the monitoring network. Reads need no token; the endpoints
    # that change state do: acknowledging an alarm (POST /api/v1/alarms/{id}/ack, right
    # "ack"), resetting a channel's baselines (POST .../baseline/reset, right "baseline") and
    # resuming a paused notification sink (POST /api/v1/notifications/{sink}/resume, "ack").
    # Without a token configured ([[alarms.tokens]] or ROTORWATCH_API_TOKEN, 16 characters or
    # more) they answer 401.
    bind = "0.0.0.0:8080"
    # The HTTP limits (these are the defaults): connections served at once, the time a
    # client has to send a request's headers (an idle connection is closed after it too),
    # and the time a request may take.
    # max_connections = 256
    # header_read_timeout_ms = 5000
    # request_timeout_ms = 10000
    # Reads are open by default, which suits loopback or a firewalled monitoring network.
    # Beyond that, give an [[alarms.tokens]] entry the right "read": every read but /healthz,
    # /readyz and the viewer's page then needs `Authorization: Bearer <token>` (Prometheus:
    # `authorization` in its scrape config). Ten failed authentications from one address
    # within a minute make that address wait out the minute; each failure is counted in
    # rotorwatch_http_auth_failures_total and logged.

    [analysis]
    window = 65536
    hop = 16384

    # A two-channel DAQ at 25.6 kHz: drive end and non-drive end of one compressor.
    [[streams]]
    name = "compressor-1"
    channels = 2
    sample_rate_hz = 25600
    stale_after_ms = 2000

    [[channels]]
    id = "compressor-1-de"
    stream = "compressor-1"
    index = 0
    machine = "compressor-1"
    bearing = "cwru-6205"
    unit = "g"
    speed = { source = "tachometer", fallback_rpm = 1797 }

    [[channels]]
    id = "compressor-1-nde"
    stream = "compressor-1"
    index = 1
    machine = "compressor-1"
    bearing = "cwru-6203"
    unit = "g"
    speed = { source = "tachometer", fallback_rpm = 1797 }

    # Alarm notifications (uncomment to use). A webhook sink retries a failure (no answer, a
    # 5xx, 408, 425 or 429) at most 5 s apart until max_age_s, then keeps it as a dead letter;
    # a refusal (any other 4xx) after max_refusals attempts, so that the notifications behind
    # it keep flowing. A 410 Gone means "this receiver is gone for good, stop sending": the
    # sink is paused, not deleted — its notifications wait in the outbox, a warning is logged,
    # rotorwatch_notification_sink_paused{sink} is 1 and GET /api/v1/notifications shows it
    # paused, until `rotorwatch notifications resume <sink> --config <this file>` or
    # POST /api/v1/notifications/<sink>/resume sends what waited, oldest first.
    #
    # [[alarms.webhooks]]
    # name = "ops"
    # url = "https://hooks.example.net/rotorwatch"
    # secret_env = "ROTORWATCH_WEBHOOK_SECRET"
    # timeout_ms = 5000
    # max_age_s = 86400
    # max_refusals = 3
    #
    # History kept in the alarm database (pending notifications are never deleted):
    # [alarms]
    # retain_days = 400
    # retain_transitions = 1000000
    # retain_notifications = 1000000
