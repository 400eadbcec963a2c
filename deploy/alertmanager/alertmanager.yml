# Alertmanager for the compose demo: groups rotorwatch alerts per machine and sends them
# to one webhook receiver. Replace the receiver with the site's e-mail, chat or paging
# integration; `amtool check-config deploy/alertmanager/alertmanager.yml` checks it.
route:
  receiver: maintenance
  group_by: [alertname, machine, stream, instance]
  group_wait: 30s
  group_interval: 5m
  repeat_interval: 4h
  routes:
    - matchers: ['severity="critical"']
      receiver: maintenance
      repeat_interval: 1h

inhibit_rules:
  # A daemon that is down or a stream that is stale explains the silence of its channels.
  - source_matchers: ['alertname=~"RotorwatchDown|RotorwatchStreamStale"']
    target_matchers: ['alertname="RotorwatchChannelSilent"']
    equal: [instance]

receivers:
  - name: maintenance
    webhook_configs:
      # Nothing listens here in the demo; the alerts are visible in Alertmanager's UI
      # at http://localhost:9093.
      - url: http://maintenance-hook.invalid/rotorwatch
        send_resolved: true
