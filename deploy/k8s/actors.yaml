# The actors: replicas = the actor count. A StatefulSet rather than a Deployment, so
# that each pod's name ends in a stable ordinal (armada-actor-0, -1, …) that becomes its
# --index (its seed and its name on the bus); pods start and stop in parallel. All
# actors present the one "actor" certificate, which the access rules let publish
# transitions only.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: armada-actor
  namespace: armada
  labels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: actor}
spec:
  serviceName: armada-actor
  replicas: 4
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: actor}
  template:
    metadata:
      labels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: actor}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsUser: 10001}
      containers:
        - name: actor
          image: armada:latest
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec /usr/local/bin/armada
              --config=/etc/armada/client.toml
              --run-id="$ARMADA_RUN_ID"
              --run-dir=/tmp/runs
              --metrics-addr=0.0.0.0:9464
              --connect=tls/armada-replay:7447
              --zenoh='transport/link/tls/connect_certificate="certs/actor.pem"'
              --zenoh='transport/link/tls/connect_private_key="certs/actor.key"'
              actor --index "${HOSTNAME##*-}"
          env:
            - name: ARMADA_RUN_ID
              valueFrom: {configMapKeyRef: {name: armada-run, key: run_id}}
          ports:
            - {name: metrics, containerPort: 9464}
          resources:
            requests: {cpu: "1", memory: 1Gi}
          volumeMounts:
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
              - {key: actor.pem, path: actor.pem}
              - {key: actor.key, path: actor.key}
---
# The StatefulSet's governing Service (headless: the actors serve only metrics).
apiVersion: v1
kind: Service
metadata:
  name: armada-actor
  namespace: armada
  labels: {app.kubernetes.io/name: armada, app.kubernetes.io/component: actor}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: armada, app.kubernetes.io/component: actor}
  ports:
    - {name: metrics, port: 9464, targetPort: metrics}
