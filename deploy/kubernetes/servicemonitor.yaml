# Prometheus Operator: scrape every daemon behind the rotorwatch Service. The job label is
# "rotorwatch", as the alert rules (RotorwatchDown) and the dashboards expect.
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: rotorwatch
  namespace: rotorwatch
  labels:
    app.kubernetes.io/name: rotorwatch
spec:
  jobLabel: app.kubernetes.io/name
  selector:
    matchLabels:
      app.kubernetes.io/name: rotorwatch
  namespaceSelector:
    matchNames: [rotorwatch]
  endpoints:
    - port: http
      path: /metrics
      interval: 15s
      relabelings:
        # The node's name, so that alerts and dashboards say which sensor host.
        - sourceLabels: [__meta_kubernetes_pod_node_name]
          targetLabel: node
