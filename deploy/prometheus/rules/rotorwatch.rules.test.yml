# Unit tests of rotorwatch.rules.yml: `promtool test rules rotorwatch.rules.test.yml`.
# Each case shows an alert firing when it should and staying quiet just before.
rule_files:
  - rotorwatch.rules.yml

evaluation_interval: 1m

tests:
  # A ball defect diagnosed for 5 minutes fires; "normal" on the other channel does not.
  - interval: 1m
    input_series:
      - series: 'rotorwatch_verdict_class{instance="host1:8080",job="rotorwatch",channel="c1",machine="m1",bearing="6205",class="ball"}'
        values: "0 0 1 1 1 1 1 1 1"
      - series: 'rotorwatch_verdict_class{instance="host1:8080",job="rotorwatch",channel="c1",machine="m1",bearing="6205",class="normal"}'
        values: "1 1 0 0 0 0 0 0 0"
      - series: 'rotorwatch_verdict_class{instance="host1:8080",job="rotorwatch",channel="c2",machine="m1",bearing="6205",class="normal"}'
        values: "1 1 1 1 1 1 1 1 1"
      - series: 'rotorwatch_verdict_class{instance="host1:8080",job="rotorwatch",channel="c2",machine="m1",bearing="6205",class="ball"}'
        values: "0 0 0 0 0 0 0 0 0"
    alert_rule_test:
      - eval_time: 6m
        alertname: RotorwatchBearingDefect
        exp_alerts: []
      - eval_time: 7m
        alertname: RotorwatchBearingDefect
        exp_alerts:
          - exp_labels:
              severity: warning
              instance: host1:8080
              channel: c1
              machine: m1
              bearing: "6205"
              class: ball
            exp_annotations:
              summary: "m1 / 6205: ball defect on channel c1"
              description: "rotorwatch at host1:8080 has diagnosed a ball defect on channel c1 for 5 minutes. Spectra: http://host1:8080/#/channel/c1"

  # A scrape target that is down for 2 minutes.
  - interval: 1m
    input_series:
      - series: 'up{job="rotorwatch",instance="host1:8080"}'
        values: "1 1 0 0 0"
      - series: 'up{job="rotorwatch",instance="host2:8080"}'
        values: "1 1 1 1 1"
    alert_rule_test:
      - eval_time: 3m
        alertname: RotorwatchDown
        exp_alerts: []
      - eval_time: 4m
        alertname: RotorwatchDown
        exp_alerts:
          - exp_labels:
              severity: critical
              job: rotorwatch
              instance: host1:8080
            exp_annotations:
              summary: "rotorwatch at host1:8080 cannot be scraped"
              description: "No scrape of host1:8080 has succeeded for 2 minutes: its machines are not monitored."

  # A stream that goes stale for over a minute; a blip of one evaluation does not fire.
  - interval: 30s
    input_series:
      - series: 'rotorwatch_stream_stale{instance="host1:8080",job="rotorwatch",stream="rig1"}'
        values: "0 1 0 0 1 1 1 1"
    alert_rule_test:
      - eval_time: 1m
        alertname: RotorwatchStreamStale
        exp_alerts: []
      - eval_time: 3m
        alertname: RotorwatchStreamStale
        exp_alerts:
          - exp_labels:
              severity: critical
              instance: host1:8080
              stream: rig1
            exp_annotations:
              summary: "stream rig1 on host1:8080 sends no frames"
              description: "The DAQ publisher of stream rig1 has sent no good frame for its stale time, for over a minute: its channels are not analysed."

  # Reports that cease: the last report's time stays put while time goes on.
  - interval: 1m
    input_series:
      - series: 'rotorwatch_last_report_timestamp_seconds{instance="host1:8080",job="rotorwatch",channel="c1",machine="m1",bearing="6205"}'
        values: "0 60 120 120 120 120 120 120 120"
    alert_rule_test:
      - eval_time: 6m
        alertname: RotorwatchChannelSilent
        exp_alerts: []
      - eval_time: 7m
        alertname: RotorwatchChannelSilent
        exp_alerts:
          - exp_labels:
              severity: warning
              instance: host1:8080
              channel: c1
              machine: m1
              bearing: "6205"
            exp_annotations:
              summary: "channel c1 on host1:8080 has no new report"
              description: "The latest report of channel c1 (m1, 6205) is 5m 0s old."

  # Gaps: one gap now and then is tolerated; a steady rise fires.
  - interval: 1m
    input_series:
      - series: 'rotorwatch_sequence_gaps_total{instance="host1:8080",job="rotorwatch",stream="quiet"}'
        values: "0 1 1 1 1 2 2 2 2 2 2 2 2 2 2 2 2 2 2 2 2"
      - series: 'rotorwatch_sequence_gaps_total{instance="host1:8080",job="rotorwatch",stream="lossy"}'
        values: "0+1x20"
    alert_rule_test:
      - eval_time: 20m
        alertname: RotorwatchSequenceGapsRising
        exp_alerts:
          - exp_labels:
              severity: warning
              instance: host1:8080
              stream: lossy
            exp_annotations:
              summary: "stream lossy on host1:8080 loses frames"
              description: "10 sequence gaps in the last 10 minutes on stream lossy."

  # Malformed frames keep arriving for a reason; a counter at zero stays quiet.
  - interval: 1m
    input_series:
      - series: 'rotorwatch_frames_rejected_total{instance="host1:8080",job="rotorwatch",stream="rig1",reason="version"}'
        values: "0+2x12"
      - series: 'rotorwatch_frames_rejected_total{instance="host1:8080",job="rotorwatch",stream="rig1",reason="length"}'
        values: "0x12"
    alert_rule_test:
      - eval_time: 3m
        alertname: RotorwatchFramesRejected
        exp_alerts: []
      - eval_time: 12m
        alertname: RotorwatchFramesRejected
        exp_alerts:
          - exp_labels:
              severity: warning
              instance: host1:8080
              stream: rig1
              reason: version
            exp_annotations:
              summary: "stream rig1 on host1:8080 sends malformed frames (version)"
              description: "The daemon rejected frames of stream rig1 for reason version: check the DAQ publisher's frame ABI version and layout."

  # Skipped windows for ten minutes.
  - interval: 1m
    input_series:
      - series: 'rotorwatch_windows_skipped_total{instance="host1:8080",job="rotorwatch",channel="c1",machine="m1",bearing="6205",reason="busy"}'
        values: "0+1x25"
    alert_rule_test:
      - eval_time: 5m
        alertname: RotorwatchAnalysisBehind
        exp_alerts: []
      - eval_time: 25m
        alertname: RotorwatchAnalysisBehind
        exp_alerts:
          - exp_labels:
              severity: warning
              instance: host1:8080
              channel: c1
            exp_annotations:
              summary: "rotorwatch on host1:8080 skips windows of channel c1"
              description: "Windows were due but the analysis pool was busy: give the daemon more cores or analysis threads, or a longer hop."

  # A dead letter at minute 3: the alert fires at once and stays for the hour.
  - interval: 1m
    input_series:
      - series: 'rotorwatch_outbox_dead_letters{instance="host1:8080",job="rotorwatch"}'
        values: "0 0 0 1 1 1 1 1"
      - series: 'rotorwatch_outbox_dead_letters{instance="host2:8080",job="rotorwatch"}'
        values: "2 2 2 2 2 2 2 2"
    alert_rule_test:
      - eval_time: 2m
        alertname: RotorwatchNotificationDeadLettered
        exp_alerts: []
      - eval_time: 5m
        alertname: RotorwatchNotificationDeadLettered
        exp_alerts:
          - exp_labels:
              severity: critical
              instance: host1:8080
            exp_annotations:
              summary: "rotorwatch at host1:8080 gave up notifications"
              description: "1 notification(s) of host1:8080 became dead letters in the last hour: an alarm did not reach its receiver. GET /api/v1/notifications shows them and why."

  # The oldest undelivered notification ages past ten minutes, for five.
  - interval: 1m
    input_series:
      - series: 'rotorwatch_outbox_oldest_undelivered_age_seconds{instance="host1:8080",job="rotorwatch"}'
        values: "0+60x20"
      - series: 'rotorwatch_outbox_oldest_undelivered_age_seconds{instance="host2:8080",job="rotorwatch"}'
        values: "0x20"
    alert_rule_test:
      - eval_time: 14m
        alertname: RotorwatchOutboxStuck
        exp_alerts: []
      - eval_time: 16m
        alertname: RotorwatchOutboxStuck
        exp_alerts:
          - exp_labels:
              severity: critical
              instance: host1:8080
            exp_annotations:
              summary: "notifications of host1:8080 wait for delivery"
              description: "The oldest undelivered notification of host1:8080 is 16m 0s old: alarms are not reaching their receivers."

  # A sink paused by 410 Gone for over a minute.
  - interval: 1m
    input_series:
      - series: 'rotorwatch_notification_sinks_paused{instance="host1:8080",job="rotorwatch"}'
        values: "0 0 1 1 1 1"
      - series: 'rotorwatch_notification_sinks_paused{instance="host2:8080",job="rotorwatch"}'
        values: "0 0 0 0 0 0"
    alert_rule_test:
      - eval_time: 2m
        alertname: RotorwatchNotificationSinkPaused
        exp_alerts: []
      - eval_time: 4m
        alertname: RotorwatchNotificationSinkPaused
        exp_alerts:
          - exp_labels:
              severity: critical
              instance: host1:8080
            exp_annotations:
              summary: "a notification sink of host1:8080 is paused"
              description: "1 sink(s) of host1:8080 answered 410 Gone and are paused; their notifications wait. rotorwatch_notification_sink_paused names them; resume with POST /api/v1/notifications/<sink>/resume or rotorwatch notifications resume <sink>."
