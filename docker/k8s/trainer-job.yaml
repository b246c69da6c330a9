# A training run as a Kubernetes Job, spreading its lanes over every env-server behind the headless
# Service of env-server.yaml: `--env dns:///env-server.<namespace>.svc:50051` resolves every ready
# pod's address and the trainer re-resolves it every 30 s and whenever no usable server is left,
# so servers that come and go are followed (a server that leaves has its lanes rebuilt exactly on
# the others). The image uavdc/trainer:latest is built by `docker/build.sh --trainer`.
#
#   kubectl apply -f docker/k8s/env-server.yaml
#   kubectl apply -f docker/k8s/trainer-job.yaml
#   kubectl logs -f job/trainer
#
# With more env-server replicas nothing here changes but MIN_ENV_SERVERS (how many the trainer
# waits for before it starts: lanes are spread over the servers listed then); see SCALING.md.
# The trainer sends the first token of the env-servers' Secret env-server-tokens.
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
        # Waits until the headless Service lists MIN_ENV_SERVERS addresses (it lists ready pods
        # only: readiness is grpc.health.v1 SERVING; getent ships in the env-server image).
        - name: wait-for-env-servers
          image: uavdc/env-server:latest
          imagePullPolicy: IfNotPresent
          env:
            - name: POD_NAMESPACE
              valueFrom:
                fieldRef:
                  fieldPath: metadata.namespace
            - name: ENV_SERVICE
              value: env-server.$(POD_NAMESPACE).svc
            # The StatefulSet's replicas.
            - name: MIN_ENV_SERVERS
              value: "3"
          command:
            - /bin/sh
            - -c
            - |
              until [ "$(getent ahosts "$ENV_SERVICE" | awk '{print $1}' | sort -u | wc -l)" -ge "$MIN_ENV_SERVERS" ]; do
                sleep 2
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
            - dns:///env-server.$(POD_NAMESPACE).svc:50051
            - --run-dir
            - /runs/k8s
          env:
            - name: POD_NAMESPACE
              valueFrom:
                fieldRef:
                  fieldPath: metadata.namespace
            - name: UAVDC_TOKEN_FILE
              value: /run/secrets/uavdc/tokens/tokens
          volumeMounts:
            - name: runs
              mountPath: /runs
            - name: tokens
              mountPath: /run/secrets/uavdc/tokens
              readOnly: true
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
        - name: tokens
          secret:
            secretName: env-server-tokens
            defaultMode: 0440
