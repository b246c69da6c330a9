# uavdc env-servers on Kubernetes: a headless Service and a StatefulSet of 3 pods, each reachable
# under a stable DNS name env-server-<i>.env-server(.<namespace>.svc.cluster.local):50051.
#
# Why a headless Service: a group's state lives in one server process, so the trainer must talk
# to each pod on its own connection. It finds them with `--env dns:///env-server.<ns>.svc:50051`,
# which resolves the headless Service to every ready pod's address and re-resolves as pods come
# and go (a ClusterIP Service would let two of its connections land on the same pod). The
# StatefulSet also gives each pod a stable name (env-server-<i>) for port-forwarding and logs.
# The pods are independent, so they start and stop in parallel (podManagementPolicy: Parallel)
# and keep no volumes.
#
#   kubectl create secret generic env-server-tokens --from-file=tokens=tokens.txt
#   kubectl apply -k docker/k8s            # or: kubectl apply -f docker/k8s/env-server.yaml
#   kubectl rollout status statefulset/env-server
#   kubectl port-forward pod/env-server-0 50051:50051
#
# Every uavdc.v1.Env call needs `authorization: Bearer <token>` with a line of the Secret
# env-server-tokens (key `tokens`, one token a line): the pods do not start without it. Health
# stays open for the probes. The Secret env-server-tls (a kubernetes.io/tls Secret: tls.crt,
# tls.key) is mounted at /run/secrets/uavdc/tls when it exists; docker/README.md ("Kubernetes")
# says how to turn TLS on with it.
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
    # Prometheus text, plain HTTP without a token (a ServiceMonitor selects this port by name).
    - name: metrics
      port: 9090
      targetPort: metrics
      protocol: TCP
      appProtocol: http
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
        # The Secrets' files are group 10001 (mode 0440): readable by the server, not by others.
        fsGroup: 10001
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
            # The tokens, reread on SIGHUP (kubectl exec env-server-0 -- sh -c 'kill -HUP 1'
            # after the Secret changed and the kubelet updated the file).
            - name: UAVDC_AUTH_TOKEN_FILE
              value: /run/secrets/uavdc/tokens/tokens
          volumeMounts:
            - name: tokens
              mountPath: /run/secrets/uavdc/tokens
              readOnly: true
            - name: tls
              mountPath: /run/secrets/uavdc/tls
              readOnly: true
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
      volumes:
        - name: tokens
          secret:
            secretName: env-server-tokens
            defaultMode: 0440
        # Optional: the pods start without it, and serve plaintext until TLS is turned on.
        - name: tls
          secret:
            secretName: env-server-tls
            optional: true
            defaultMode: 0440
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
