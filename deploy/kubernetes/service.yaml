# A headless Service: one endpoint per daemon, so that Prometheus scrapes each sensor host
# and the viewer of one host is reached at its pod address.
apiVersion: v1
kind: Service
metadata:
  name: rotorwatch
  namespace: rotorwatch
  labels:
    app.kubernetes.io/name: rotorwatch
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: rotorwatch
  ports:
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
