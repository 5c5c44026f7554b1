# The dataset volume: Parquet score tables, the ledger, the batches and the workers' inboxes.
# ReadWriteOnce is enough: the pipeline pod and the selection CronJob's pods run on one node
# (cronjob-select.yaml asks for that with a pod affinity). A ReadWriteMany class lifts that.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: tessera-data
  labels:
    app.kubernetes.io/name: tessera
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 200Gi
