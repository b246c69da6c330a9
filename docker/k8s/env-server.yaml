# uavdc env-servers on Kubernetes: a headless Service and a StatefulSet of 3 pods, each reachable
# under a stable DNS name env-server-<i>.env-server(.<namespace>.svc.cluster.local):50051.
#
# Why a StatefulSet, not a Deployment: the trainer spreads its lanes over an explicit list of
# servers (one `--env URL` each) and a group's state lives in one server process, so it needs a
# name per pod. A StatefulSet behind a headless Service gives exactly that; a Deployment behind it
# gives only the set of pod IPs under one name (and a ClusterIP Service would let two of the
# trainer's connections land on the same pod). The pods are independent, so they start and stop
# in parallel (podManagementPolicy: Parallel) and keep no volumes.
#
#   kubectl apply -k docker/k8s            # or: kubectl apply -f docker/k8s/env-server.yaml
#   kubectl rollout status statefulset/env-server
#   kubectl port-forward pod/env-server-0 50051:50051
#
# Namespace-agnostic: apply with -n NAMESPACE; the trainer Job uses the short names, which resolve
# within the same namespace. Scaling: docker/SCALING.md.
apiVersion: v1
kind: Service
metadata:
  name: env-server
  labels:
    app.kubernetes.io/name: env-server
    app.kubernetes.io/part-of: uavdc
spec:
  clusterIP: None
  # Only ready pods get DNS records: a stopping or unhealthy server drops out.
  publishNotReadyAddresses: false
  selector:
    app.kubernetes.io/name: env-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: env-server
  labels:
    app.kubernetes.io/name: env-server
    app.kubernetes.io/part-of: uavdc
spec:
  serviceName: env-server
  replicas: 3
  podManagementPolicy: Parallel
  updateStrategy:
    type: RollingUpdate
  selector:
    matchLabels:
      app.kubernetes.io/name: env-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: env-server
        app.kubernetes.io/part-of: uavdc
      # Prometheus' kubernetes_sd pod discovery (the common relabelling of these annotations)
      # scrapes every pod's metrics port: plain HTTP, no token.
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # > UAVDC_GRACE_PERIOD: env-server drains open calls for 5 s after SIGTERM, then exits 0.
      terminationGracePeriodSeconds: 15
      enableServiceLinks: false
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # Prefer one env-server per node, so losing a node loses one server.
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: env-server
      containers:
        - name: env-server
          image: uavdc/env-server:latest
          # Local images (kind load / minikube image load); use Always with a registry and a
          # versioned tag.
          imagePullPolicy: IfNotPresent
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9090
              protocol: TCP
          env:
            - name: UAVDC_ADDR
              value: "0.0.0.0:50051"
            - name: UAVDC_METRICS_ADDR
              value: "0.0.0.0:9090"
            - name: UAVDC_LOG_FORMAT
              value: json
            - name: UAVDC_LOG
              value: info
            - name: UAVDC_GRACE_PERIOD
              value: "5"
          # Native gRPC probes (grpc.health.v1, Kubernetes >= 1.24); the image's Docker
          # HEALTHCHECK is not used by Kubernetes.
          readinessProbe:
            grpc:
              port: 50051
              service: uavdc.v1.Env
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50051
            initialDelaySeconds: 5
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          # The simulation is CPU-bound: one server uses up to ~1 core per concurrently stepping
          # group. Memory grows with live lanes (limits in `env-server --help`); see SCALING.md.
          resources:
            requests:
              cpu: 500m
              memory: 128Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
---
# Voluntary disruptions (node drains) take down at most one env-server at a time, at any scale.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: env-server
  labels:
    app.kubernetes.io/name: env-server
    app.kubernetes.io/part-of: uavdc
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: env-server
