# Alert rules for a fleet of rotorwatch daemons (one per sensor host).
#
# Every expression is "<selection> <comparison> <number>": the test in tests/deploy.rs
# evaluates each one against a real Prometheus scraping `rotorwatch serve --demo`, both as
# written and with the comparison turned into `bool`, so that a rule whose selection
# matches no series (a renamed metric, a wrong label) fails the build instead of never
# firing. The unit tests beside this file (rotorwatch.rules.test.yml) run with
# `promtool test rules`.
groups:
  - name: rotorwatch.machine
    rules:
      # The diagnosis names a defect family (not "normal", "unclassified" or "no_signal")
      # for five minutes in a row. This is the analysis itself; the alarm engine's levels
      # (rotorwatch_alarm_level) add hysteresis, delays and latching on top of it.
      - alert: RotorwatchBearingDefect
        expr: max by (instance, channel, machine, bearing, class) (rotorwatch_verdict_class{class=~"outer_race|inner_race|ball|cage"}) == 1
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.machine }} / {{ $labels.bearing }}: {{ $labels.class }} defect on channel {{ $labels.channel }}"
          description: "rotorwatch at {{ $labels.instance }} has diagnosed a {{ $labels.class }} defect on channel {{ $labels.channel }} for 5 minutes. Spectra: http://{{ $labels.instance }}/#/channel/{{ $labels.channel }}"

  - name: rotorwatch.pipeline
    rules:
      - alert: RotorwatchDown
        expr: up{job="rotorwatch"} == 0
        for: 2m
        labels:
          severity: critical
        annotations:
          summary: "rotorwatch at {{ $labels.instance }} cannot be scraped"
          description: "No scrape of {{ $labels.instance }} has succeeded for 2 minutes: its machines are not monitored."

      - alert: RotorwatchStreamStale
        expr: max by (instance, stream) (rotorwatch_stream_stale) == 1
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "stream {{ $labels.stream }} on {{ $labels.instance }} sends no frames"
          description: "The DAQ publisher of stream {{ $labels.stream }} has sent no good frame for its stale time, for over a minute: its channels are not analysed."

      - alert: RotorwatchChannelSilent
        expr: time() - max by (instance, channel, machine, bearing) (rotorwatch_last_report_timestamp_seconds) > 120
        for: 2m
        labels:
          severity: warning
        annotations:
          summary: "channel {{ $labels.channel }} on {{ $labels.instance }} has no new report"
          description: "The latest report of channel {{ $labels.channel }} ({{ $labels.machine }}, {{ $labels.bearing }}) is {{ $value | humanizeDuration }} old."

      # Gaps in the frame sequence: frames lost between the DAQ and the daemon (a full
      # buffer, a publisher that restarted without its counter). A few are harmless; a
      # steady rise means windows are analysed with holes in them.
      - alert: RotorwatchSequenceGapsRising
        expr: sum by (instance, stream) (increase(rotorwatch_sequence_gaps_total[10m])) > 3
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "stream {{ $labels.stream }} on {{ $labels.instance }} loses frames"
          description: "{{ $value | printf \"%.0f\" }} sequence gaps in the last 10 minutes on stream {{ $labels.stream }}."

      - alert: RotorwatchFramesRejected
        expr: sum by (instance, stream, reason) (increase(rotorwatch_frames_rejected_total[10m])) > 0
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "stream {{ $labels.stream }} on {{ $labels.instance }} sends malformed frames ({{ $labels.reason }})"
          description: "The daemon rejected frames of stream {{ $labels.stream }} for reason {{ $labels.reason }}: check the DAQ publisher's frame ABI version and layout."

      - alert: RotorwatchAnalysisBehind
        expr: sum by (instance, channel) (increase(rotorwatch_windows_skipped_total[10m])) > 0
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "rotorwatch on {{ $labels.instance }} skips windows of channel {{ $labels.channel }}"
          description: "Windows were due but the analysis pool was busy: give the daemon more cores or analysis threads, or a longer hop."

  - name: rotorwatch.notifications
    rules:
      # A notification was given up (a dead letter): its receiver refused it, or did not
      # take it within max_age_s. GET /api/v1/notifications lists the dead letters.
      - alert: RotorwatchNotificationDeadLettered
        expr: max by (instance) (delta(rotorwatch_outbox_dead_letters[1h])) > 0
        labels:
          severity: critical
        annotations:
          summary: "rotorwatch at {{ $labels.instance }} gave up notifications"
          description: "{{ $value | printf \"%.0f\" }} notification(s) of {{ $labels.instance }} became dead letters in the last hour: an alarm did not reach its receiver. GET /api/v1/notifications shows them and why."

      # Notifications wait: a receiver is down or slow, or a sink is paused.
      - alert: RotorwatchOutboxStuck
        expr: max by (instance) (rotorwatch_outbox_oldest_undelivered_age_seconds) > 600
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "notifications of {{ $labels.instance }} wait for delivery"
          description: "The oldest undelivered notification of {{ $labels.instance }} is {{ $value | humanizeDuration }} old: alarms are not reaching their receivers."

      # A receiver answered 410 Gone: nothing is sent to that sink until it is resumed.
      - alert: RotorwatchNotificationSinkPaused
        expr: max by (instance) (rotorwatch_notification_sinks_paused) > 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "a notification sink of {{ $labels.instance }} is paused"
          description: "{{ $value | printf \"%.0f\" }} sink(s) of {{ $labels.instance }} answered 410 Gone and are paused; their notifications wait. rotorwatch_notification_sink_paused names them; resume with POST /api/v1/notifications/<sink>/resume or rotorwatch notifications resume <sink>."
