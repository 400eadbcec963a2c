# Grafana dashboard provisioning: loads every JSON file of the repository's dashboards/
# folder, mounted at /var/lib/grafana/dashboards/rotorwatch (see deploy/compose.yaml).
apiVersion: 1
providers:
  - name: rotorwatch
    orgId: 1
    folder: rotorwatch
    type: file
    disableDeletion: true
    allowUiUpdates: false
    updateIntervalSeconds: 60
    options:
      path: /var/lib/grafana/dashboards/rotorwatch
      foldersFromFilesStructure: false
