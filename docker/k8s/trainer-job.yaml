# A training run as a Kubernetes Job, spreading its lanes over the three env-servers of
# env-server.yaml by their per-pod DNS names (StatefulSet + headless Service). The image
# uavdc/trainer:latest is built by `docker/build.sh --trainer`.
#
#   kubectl apply -f docker/k8s/env-server.yaml
#   kubectl apply -f docker/k8s/trainer-job.yaml
#   kubectl logs -f job/trainer
#
# With more env-server replicas, add one `--env` per pod (and to the wait loop); see SCALING.md.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: trainer-runs
  labels:
    app.kubernetes.io/name: trainer
    app.kubernetes.io/part-of: uavdc
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 2Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: trainer
  labels:
    app.kubernetes.io/name: trainer
    app.kubernetes.io/part-of: uavdc
spec:
  backoffLimit: 2
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels:
        app.kubernetes.io/name: trainer
        app.kubernetes.io/part-of: uavdc
    spec:
      restartPolicy: Never
      enableServiceLinks: false
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      initContainers:
        # Waits until every env-server answers grpc.health.v1 SERVING (health-probe ships in the
        # env-server image).
        - name: wait-for-env-servers
          image: uavdc/env-server:latest
          imagePullPolicy: IfNotPresent
          command:
            - /bin/sh
            - -c
            - |
              for host in env-server-0.env-server env-server-1.env-server env-server-2.env-server; do
                until /usr/local/bin/health-probe --timeout 2 "http://$host:50051"; do sleep 2; done
              done
          resources:
            requests: {cpu: 10m, memory: 16Mi}
            limits: {cpu: 100m, memory: 64Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
      containers:
        - name: trainer
          image: uavdc/trainer:latest
          imagePullPolicy: IfNotPresent
          args:
            - trainer
            - train
            - --env
            - http://env-server-0.env-server:50051
            - --env
            - http://env-server-1.env-server:50051
            - --env
            - http://env-server-2.env-server:50051
            - --run-dir
            - /runs/k8s
          volumeMounts:
            - name: runs
              mountPath: /runs
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              cpu: "4"
              memory: 8Gi
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: [ALL]
      volumes:
        - name: runs
          persistentVolumeClaim:
            claimName: trainer-runs
