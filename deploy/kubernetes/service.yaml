# The pipeline's metrics endpoints, for Prometheus (its annotations, or a ServiceMonitor if you
# run the Prometheus operator): the aggregator on 9464, worker i on 9470 + i.
apiVersion: v1
kind: Service
metadata:
  name: tessera-metrics
  labels:
    app.kubernetes.io/name: tessera
    app.kubernetes.io/component: pipeline
spec:
  selector:
    app.kubernetes.io/name: tessera
    app.kubernetes.io/component: pipeline
  ports:
    - name: aggregator
      port: 9464
      targetPort: aggregator
    - name: worker-0
      port: 9470
      targetPort: worker-0
    - name: worker-1
      port: 9471
      targetPort: worker-1
