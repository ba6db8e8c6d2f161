# Stateless workers: scale with `kubectl scale deployment/kinevo-worker --replicas=N`. They hold
# nothing the run needs; a worker that disappears only delays its job until the lease expires.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: kinevo-worker
  labels:
    app.kubernetes.io/name: kinevo
    app.kubernetes.io/component: worker
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: kinevo
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: kinevo
        app.kubernetes.io/component: worker
    spec:
      # Time to finish and report the job in hand on SIGTERM (kinevo worker allows 30 s).
      terminationGracePeriodSeconds: 40
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: worker
          image: kinevo:latest
          imagePullPolicy: IfNotPresent
          args:
            - worker
            - --master
            - http://kinevo-master-0.kinevo-master:50051
            - --token-file
            - /etc/kinevo/token/token
          env:
            - name: RUST_LOG
              value: info
            - name: KINEVO_LOG_FORMAT
              value: json
          resources:
            # One simulation thread per core of the request (--threads defaults to the cores
            # the container sees).
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 1Gi
          volumeMounts:
            - name: token
              mountPath: /etc/kinevo/token
              readOnly: true
      volumes:
        - name: token
          secret:
            secretName: kinevo-token
