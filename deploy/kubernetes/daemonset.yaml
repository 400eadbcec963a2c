# One rotorwatch per sensor host: label the nodes that have a DAQ with
#   kubectl label node <node> rotorwatch.io/sensor-host=true
# The DAQ publisher on the node (a host process or another pod with hostIPC) shares
# /dev/shm and /tmp/iceoryx2 with the daemon, and runs as UID 10001 as well.
apiVersion: apps/v1
kind: DaemonSet
metadata:
  name: rotorwatch
  namespace: rotorwatch
  labels:
    app.kubernetes.io/name: rotorwatch
    app.kubernetes.io/component: daemon
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: rotorwatch
  updateStrategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rotorwatch
        app.kubernetes.io/component: daemon
    spec:
      nodeSelector:
        rotorwatch.io/sensor-host: "true"
      # The samples arrive through the host's shared memory.
      hostIPC: true
      automountServiceAccountToken: false
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: rotorwatch
          image: registry.example.internal/rotorwatch:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["serve", "--config", "/etc/rotorwatch/rotorwatch.toml", "--bind", "0.0.0.0:8080", "--log-format", "json"]
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 10
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            initialDelaySeconds: 10
            periodSeconds: 20
          resources:
            requests:
              cpu: 500m
              memory: 256Mi
            limits:
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/rotorwatch
              readOnly: true
            - name: dev-shm
              mountPath: /dev/shm
            - name: iceoryx2
              mountPath: /tmp/iceoryx2
            - name: state
              mountPath: /var/lib/rotorwatch
      volumes:
        - name: config
          configMap:
            name: rotorwatch-config
        # The host's /dev/shm (hostIPC shares the IPC namespace; this makes the mount
        # explicit whatever the runtime does with /dev/shm).
        - name: dev-shm
          hostPath:
            path: /dev/shm
            type: Directory
        - name: iceoryx2
          hostPath:
            path: /tmp/iceoryx2
            type: DirectoryOrCreate
        # The alarm database and signature library survive a pod restart on its node.
        - name: state
          hostPath:
            path: /var/lib/rotorwatch
            type: DirectoryOrCreate
