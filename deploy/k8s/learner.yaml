# The learner: exactly one (Recreate: an old pod stops before a new one starts), with a
# volume for its checkpoints; it resumes from the newest one when it restarts.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: armada-learner-checkpoints
  namespace: armada
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 5Gi}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: armada-learner
  namespace: armada
  labels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: learner}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: learner}
  template:
    metadata:
      labels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: learner}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsUser: 10001, fsGroup: 10001}
      containers:
        - name: learner
          image: armada:latest
          args:
            - --config=/etc/armada/client.toml
            - --run-id=$(ARMADA_RUN_ID)
            - --run-dir=/data/runs
            - --metrics-addr=0.0.0.0:9464
            - --connect=tls/armada-replay:7447
            - --zenoh=transport/link/tls/connect_certificate="certs/learner.pem"
            - --zenoh=transport/link/tls/connect_private_key="certs/learner.key"
            - learner
          env:
            - name: ARMADA_RUN_ID
              valueFrom: {configMapKeyRef: {name: armada-run, key: run_id}}
          ports:
            - {name: metrics, containerPort: 9464}
          resources:
            requests: {cpu: "2", memory: 4Gi}
          volumeMounts:
            - {name: checkpoints, mountPath: /data}
            - {name: config, mountPath: /etc/armada, readOnly: true}
            - {name: certs, mountPath: /certs, readOnly: true}
      volumes:
        - name: checkpoints
          persistentVolumeClaim: {claimName: armada-learner-checkpoints}
        - name: config
          configMap: {name: armada-config}
        - name: certs
          secret:
            secretName: armada-certs
            items:
              - {key: ca.pem, path: ca.pem}
              - {key: learner.pem, path: learner.pem}
              - {key: learner.key, path: learner.key}
