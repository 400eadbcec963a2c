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
        seccompProfile:
          type: RuntimeDefault
      # kubelet creates a DirectoryOrCreate hostPath as root, mode 0755, and fsGroup does
      # not apply to hostPath volumes (kubelet changes ownership only of volumes it
      # manages: emptyDir, configMap, secret, most persistent volumes), so UID 10001
      # could not create the alarm database or iceoryx2's files ("unable to open database
      # file"). This step hands both directories to 10001 before the daemon starts; it
      # runs as root with only the capabilities chown and chmod need. The daemon's image
      # has the shell and coreutils, so no second image is pulled.
      initContainers:
        - name: prepare-host-dirs
          image: registry.example.internal/rotorwatch:0.1.0
          imagePullPolicy: IfNotPresent
          command:
            - sh
            - -c
            - chown 10001:10001 /var/lib/rotorwatch /tmp/iceoryx2 && chmod 0750 /var/lib/rotorwatch && chmod 0755 /tmp/iceoryx2
          securityContext:
            runAsNonRoot: false
            runAsUser: 0
            runAsGroup: 0
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
              add: ["CHOWN", "FOWNER"]
          volumeMounts:
            - name: iceoryx2
              mountPath: /tmp/iceoryx2
            - name: state
              mountPath: /var/lib/rotorwatch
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
