# Selection on a schedule: one budgeted batch from the committed dataset, daily. Idempotent: a
# run that finds no new data or labels finds its batch written and exits 0.
apiVersion: batch/v1
kind: CronJob
metadata:
  name: tessera-select
  labels:
    app.kubernetes.io/name: tessera
    app.kubernetes.io/component: select
spec:
  schedule: "0 2 * * *"
  timeZone: Etc/UTC
  # Two selections at once would race for the same batch id: the second waits for the next slot.
  concurrencyPolicy: Forbid
  startingDeadlineSeconds: 3600
  successfulJobsHistoryLimit: 3
  failedJobsHistoryLimit: 5
  jobTemplate:
    spec:
      # Exit 1 (refused input) fails the same way again; exit 3 may pass on a retry.
      backoffLimit: 2
      activeDeadlineSeconds: 7200
      template:
        metadata:
          labels:
            app.kubernetes.io/name: tessera
            app.kubernetes.io/component: select
        spec:
          restartPolicy: Never
          # The dataset's ReadWriteOnce volume is mounted on the pipeline pod's node: run there.
          affinity:
            podAffinity:
              requiredDuringSchedulingIgnoredDuringExecution:
                - labelSelector:
                    matchLabels:
                      app.kubernetes.io/name: tessera
                      app.kubernetes.io/component: pipeline
                  topologyKey: kubernetes.io/hostname
          securityContext:
            runAsNonRoot: true
            runAsUser: 999
            runAsGroup: 999
            fsGroup: 999
            fsGroupChangePolicy: OnRootMismatch
            seccompProfile:
              type: RuntimeDefault
          containers:
            - name: select
              image: tessera:0.1.0
              args: [select, --data, /var/lib/tessera/dataset, --ledger, /var/lib/tessera/ledger,
                     --budget, "1000", --out, /var/lib/tessera/batches]
              env:
                - name: TESSERA_CONFIG
                  value: /etc/tessera/tessera.toml
              resources:
                requests:
                  cpu: "1"
                  memory: 1Gi
                limits:
                  memory: 4Gi
              securityContext:
                allowPrivilegeEscalation: false
                readOnlyRootFilesystem: true
                capabilities:
                  drop: ["ALL"]
              volumeMounts:
                - name: data
                  mountPath: /var/lib/tessera
                - name: config
                  mountPath: /etc/tessera
                  readOnly: true
          volumes:
            - name: data
              persistentVolumeClaim:
                claimName: tessera-data
            - name: config
              configMap:
                name: tessera-config
