# Alertmanager for rotorwatch: groups the alerts per machine and channel, pages the
# on-call receiver for critical ones and tells maintenance of the warnings. Replace the
# receivers with the site's e-mail, chat or paging integration;
# `amtool check-config deploy/alertmanager/alertmanager.yml` checks it.
#
# One severity vocabulary, `warning` and `critical`, for both sources of alerts:
# - the Prometheus rules (deploy/prometheus/rules) set it on each rule;
# - the daemon's alarms (alertname RotorwatchAlarm) map their level onto it: alert and
#   sensor_fault are warning, danger is critical. Their own level stays in the label
#   `level`, the rule's kind (verdict, iso20816, limit, baseline, sensor) in `kind`.
route:
  receiver: maintenance
  group_by: [alertname, machine, channel, stream, instance]
  group_wait: 30s
  group_interval: 5m
  repeat_interval: 4h
  routes:
    - matchers: ['severity="critical"']
      receiver: on-call
      repeat_interval: 1h

inhibit_rules:
  # A daemon that is down or a stream that is stale explains the silence of its channels.
  - source_matchers: ['alertname=~"RotorwatchDown|RotorwatchStreamStale"']
    target_matchers: ['alertname="RotorwatchChannelSilent"']
    equal: [instance]
  # One defect, one page: the daemon's verdict alarm (with its delays, hysteresis and
  # acknowledgement) and the rule RotorwatchBearingDefect see the same diagnosis. While
  # the daemon's alarm fires for a channel, the rule's alert of that channel is muted;
  # where the daemon sends no alerts (no [alarms.alertmanager]), the rule pages alone.
  - source_matchers: ['alertname="RotorwatchAlarm"', 'kind="verdict"']
    target_matchers: ['alertname="RotorwatchBearingDefect"']
    equal: [machine, channel]
  # A danger of a channel's alarm supersedes a warning of the same rule and channel.
  - source_matchers: ['alertname="RotorwatchAlarm"', 'severity="critical"']
    target_matchers: ['alertname="RotorwatchAlarm"', 'severity="warning"']
    equal: [machine, channel, rule]

receivers:
  # Nothing listens at these addresses in the demo; the alerts are visible in
  # Alertmanager's UI at http://localhost:9093.
  - name: maintenance
    webhook_configs:
      - url: http://maintenance-hook.invalid/rotorwatch
        send_resolved: true
  - name: on-call
    webhook_configs:
      - url: http://on-call-hook.invalid/rotorwatch
        send_resolved: true
