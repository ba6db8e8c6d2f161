# The master: one replica with its run directory on a persistent volume, behind a headless
# Service that gives it the stable name kinevo-master-0.kinevo-master. On SIGTERM (pod deletion,
# node drain) it writes a checkpoint and exits; when the pod comes back it resumes from it.
apiVersion: v1
kind: Service
metadata:
  name: kinevo-master
  labels:
    app.kubernetes.io/name: kinevo
    app.kubernetes.io/component: master
spec:
  clusterIP: None
  # Workers resolve the master before it is ready: they wait and retry by themselves.
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: kinevo
    app.kubernetes.io/component: master
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
    - name: metrics
      port: 9090
      targetPort: metrics
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: kinevo-master
  labels:
    app.kubernetes.io/name: kinevo
    app.kubernetes.io/component: master
spec:
  replicas: 1
  serviceName: kinevo-master
  selector:
    matchLabels:
      app.kubernetes.io/name: kinevo
      app.kubernetes.io/component: master
  template:
    metadata:
      labels:
        app.kubernetes.io/name: kinevo
        app.kubernetes.io/component: master
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
    spec:
      # Time to write the checkpoint on SIGTERM (it takes milliseconds; the rest is margin).
      terminationGracePeriodSeconds: 60
      # The image runs as user 10001; fsGroup makes the volume writable for it.
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: master
          image: kinevo:latest
          imagePullPolicy: IfNotPresent
          command: ["/bin/sh", "-c"]
          # Resume when the volume already holds the run; `exec` so SIGTERM reaches kinevo.
          # A finished run keeps serving its Monitor (for kinevo stats) until the pod is deleted.
          args:
            - |
              set -e
              common="--run-dir /data/run --listen 0.0.0.0:50051 --metrics 0.0.0.0:9090 --token-file /etc/kinevo/token/token --linger-secs 315360000"
              if ls /data/run/checkpoints/checkpoint-*.kvck >/dev/null 2>&1; then
                exec kinevo master $common --resume
              else
                exec kinevo master $common --experiment /etc/kinevo/experiment/experiment.toml
              fi
          env:
            - name: RUST_LOG
              value: info
            - name: KINEVO_LOG_FORMAT
              value: json
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9090
          # gRPC health (grpc.health.v1) answers without the token.
          readinessProbe:
            grpc:
              port: 50051
              service: kinevo.v1.WorkQueue
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
              service: kinevo.v1.WorkQueue
            initialDelaySeconds: 30
            periodSeconds: 20
            failureThreshold: 6
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              memory: 2Gi
          volumeMounts:
            - name: data
              mountPath: /data
            - name: experiment
              mountPath: /etc/kinevo/experiment
              readOnly: true
            - name: token
              mountPath: /etc/kinevo/token
              readOnly: true
      volumes:
        - name: experiment
          configMap:
            name: kinevo-experiment
        - name: token
          secret:
            secretName: kinevo-token
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 2Gi
