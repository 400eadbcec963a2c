apiVersion: v1
kind: Namespace
metadata:
  name: rotorwatch
  labels:
    app.kubernetes.io/part-of: rotorwatch
    # hostIPC and hostPath need the privileged Pod Security level in this namespace.
    pod-security.kubernetes.io/enforce: privileged
