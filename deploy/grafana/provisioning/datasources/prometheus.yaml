# Grafana datasource provisioning: the compose demo's Prometheus. The dashboards pick
# their datasource through a variable, so any Prometheus holding rotorwatch_* series works.
apiVersion: 1
datasources:
  - name: Prometheus
    uid: prometheus
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
    editable: false
    jsonData:
      timeInterval: 15s
