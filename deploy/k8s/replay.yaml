# The replay: the run's Zenoh router on mutual TLS with the access-control rules of
# deploy/secure/replay.toml, one pod with a persistent volume for its log and snapshots.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: armada-replay
  namespace: armada
  labels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: replay}
spec:
  serviceName: armada-replay
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: replay}
  template:
    metadata:
      labels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: replay}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsUser: 10001, fsGroup: 10001}
      containers:
        - name: replay
          image: armada:latest
          args:
            - --config=/etc/armada/replay.toml
            - --run-id=$(ARMADA_RUN_ID)
            - --run-dir=/data/runs
            - --metrics-addr=0.0.0.0:9464
            - replay
            - --data-dir=/data/replay
          env:
            - name: ARMADA_RUN_ID
              valueFrom: {configMapKeyRef: {name: armada-run, key: run_id}}
          ports:
            - {name: zenoh, containerPort: 7447}
            - {name: metrics, containerPort: 9464}
          readinessProbe:
            httpGet: {path: /metrics, port: metrics}
            periodSeconds: 10
          resources:
            requests: {cpu: "1", memory: 2Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: config, mountPath: /etc/armada, readOnly: true}
            - {name: certs, mountPath: /certs, readOnly: true}
      volumes:
        - name: config
          configMap: {name: armada-config}
        - name: certs
          secret:
            secretName: armada-certs
            items:
              - {key: ca.pem, path: ca.pem}
              - {key: replay.pem, path: replay.pem}
              - {key: replay.key, path: replay.key}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 20Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: armada-replay
  namespace: armada
  labels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: replay}
spec:
  selector: {app.kubernetes.io/name: armada, app.kubernetes.io/component: replay}
  ports:
    - {name: zenoh, port: 7447, targetPort: zenoh}
    - {name: metrics, port: 9464, targetPort: metrics}
