# The pipeline: one pod holding the aggregator and its workers, which must share /dev/shm and the
# iceoryx2 root (/tmp/iceoryx2) — two memory-backed emptyDirs — and run as one user (iceoryx2's
# files are owner-only). Not hostIPC: the baseline Pod Security Standard refuses it, and it would
# mix the pipeline with the node's. Sizing and the reasons: deploy/README.md.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: tessera
  labels:
    app.kubernetes.io/name: tessera
    app.kubernetes.io/component: pipeline
spec:
  # One aggregator per dataset (a second is refused: the dataset lock), so one pod, and
  # Recreate: the old pod has drained and released the dataset before the new one starts.
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: tessera
      app.kubernetes.io/component: pipeline
  template:
    metadata:
      labels:
        app.kubernetes.io/name: tessera
        app.kubernetes.io/component: pipeline
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # Workers get SIGTERM first (45 s: one blocked send is 30 s), then the aggregator drains
      # (120 s; deploy/README.md, "Stop timeout"). Past the grace period the kubelet sends SIGKILL,
      # which loses nothing committed.
      terminationGracePeriodSeconds: 180
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        runAsGroup: 999
        fsGroup: 999
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      # The aggregator is a native sidecar (an init container with restartPolicy: Always;
      # Kubernetes >= 1.29): it starts and passes its startup probe before the workers start,
      # and it is stopped only after they have exited, so its drain commits what they sent.
      initContainers:
        - name: aggregator
          image: tessera:0.1.0
          restartPolicy: Always
          args:
            - aggregate
            - --out
            - /var/lib/tessera/dataset
            - --metrics-addr
            - 0.0.0.0:9464
            - --log-format
            - json
          env:
            - name: TESSERA_CONFIG
              value: /etc/tessera/tessera.toml
          ports:
            - name: aggregator
              containerPort: 9464
          startupProbe:
            httpGet:
              path: /healthz
              port: aggregator
            periodSeconds: 2
            # Opening a large dataset replays its commit log: up to 5 minutes.
            failureThreshold: 150
          livenessProbe:
            httpGet:
              path: /healthz
              port: aggregator
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 6
          readinessProbe:
            httpGet:
              path: /readyz
              port: aggregator
            periodSeconds: 5
            timeoutSeconds: 3
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              memory: 2Gi
          securityContext: &restricted
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts: &mounts
            - name: dshm
              mountPath: /dev/shm
            - name: iceoryx2-root
              mountPath: /tmp/iceoryx2
            - name: data
              mountPath: /var/lib/tessera
            - name: config
              mountPath: /etc/tessera
              readOnly: true
      containers:
        # Tessera's replaying worker publishes the prediction logs a model job leaves in its
        # inbox. Your inference container takes its place with the same mounts, user and
        # tessera.toml. It exits 0 once every scene is acknowledged as committed; the kubelet
        # then restarts it (restartPolicy Always), and the re-sent scenes are dropped as
        # duplicates of committed ones.
        - name: worker-0
          image: tessera:0.1.0
          args: [worker, replay, --data, /var/lib/tessera/inbox/0, --follow, --worker-id, "0",
                 --metrics-addr, "0.0.0.0:9470", --log-format, json]
          env:
            - name: TESSERA_CONFIG
              value: /etc/tessera/tessera.toml
          ports:
            - name: worker-0
              containerPort: 9470
          livenessProbe:
            httpGet:
              path: /healthz
              port: worker-0
            periodSeconds: 10
            failureThreshold: 6
          readinessProbe:
            httpGet:
              path: /readyz
              port: worker-0
            periodSeconds: 5
          resources:
            # Its own memory plus its iceoryx2 segment in the dshm emptyDir, which is charged
            # to this container (deploy/README.md, "Sizing shared memory").
            requests:
              cpu: 500m
              memory: 256Mi
            limits:
              memory: 512Mi
          securityContext: *restricted
          volumeMounts: *mounts
        - name: worker-1
          image: tessera:0.1.0
          args: [worker, replay, --data, /var/lib/tessera/inbox/1, --follow, --worker-id, "1",
                 --metrics-addr, "0.0.0.0:9471", --log-format, json]
          env:
            - name: TESSERA_CONFIG
              value: /etc/tessera/tessera.toml
          ports:
            - name: worker-1
              containerPort: 9471
          livenessProbe:
            httpGet:
              path: /healthz
              port: worker-1
            periodSeconds: 10
            failureThreshold: 6
          readinessProbe:
            httpGet:
              path: /readyz
              port: worker-1
            periodSeconds: 5
          resources:
            requests:
              cpu: 500m
              memory: 256Mi
            limits:
              memory: 512Mi
          securityContext: *restricted
          volumeMounts: *mounts
      volumes:
        # /dev/shm: the iceoryx2 segments. sizeLimit = workers x per-worker segment + the
        # services' own memory (deploy/README.md, "Sizing shared memory"): 2 x 18.1 MiB + 1 MiB =
        # 37.3 MiB, rounded up. The pages count against the memory limit of the container that
        # writes them.
        - name: dshm
          emptyDir:
            medium: Memory
            sizeLimit: 64Mi
        # The iceoryx2 root: node and service files (a few KiB).
        - name: iceoryx2-root
          emptyDir:
            medium: Memory
            sizeLimit: 16Mi
        - name: data
          persistentVolumeClaim:
            claimName: tessera-data
        - name: config
          configMap:
            name: tessera-config
