# One of the paper's experiments as a Kubernetes Indexed Job: one pod per training run of the
# experiment (`trainer experiment e2 --preset paper --seeds 5 --list-jobs` lists them; E2's K
# sweep has 7 points, at 5 trainer seeds 35 runs: index 0-6 seed 0, 7-13 seed 1, ...),
# each running its run by the pod's completion index (`--job I`) against its own embedded
# env-server, all writing into one shared results volume. A run that is interrupted (a pod
# evicted or failed) resumes from its last checkpoint when the Job retries the index; once the last
# run finishes, its pod writes the experiment's tables and figures, and every finished run is
# shipped as /results/models/<name>/.
#
#   kubectl apply -f docker/k8s/experiment-job.yaml
#   kubectl get pods -l job-name=experiment-e2 -o wide
#   kubectl logs job/experiment-e2 --all-containers --prefix
#
# Another experiment: change the name, the experiment id and `completions` (its number of jobs);
# E3, E5, E6 and E8 reuse E2's runs from the same volume. The volume must be ReadWriteMany (NFS,
# CephFS, a cloud file store) when the pods land on several nodes.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: experiment-results
  labels:
    app.kubernetes.io/name: trainer
    app.kubernetes.io/part-of: uavdc
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 10Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: experiment-e2
  labels:
    app.kubernetes.io/name: trainer
    app.kubernetes.io/part-of: uavdc
spec:
  completionMode: Indexed
  completions: 35
  parallelism: 7
  # Failed pods are retried (each retry resumes its run) up to this many times in all, about 3
  # per index (backoffLimitPerIndex needs Kubernetes >= 1.28).
  backoffLimit: 105
  ttlSecondsAfterFinished: 604800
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
      containers:
        - name: trainer
          image: uavdc/trainer:latest
          imagePullPolicy: IfNotPresent
          env:
            - name: JOB_INDEX
              valueFrom:
                fieldRef:
                  fieldPath: metadata.annotations['batch.kubernetes.io/job-completion-index']
          args:
            - trainer
            - experiment
            - e2
            - --preset
            - paper
            - --seeds
            - "5"
            - --out
            - /results/e2-paper
            - --job
            - $(JOB_INDEX)
            - --models
            - /results/models
            - --threads
            - "2"
          volumeMounts:
            - name: results
              mountPath: /results
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              cpu: "2"
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: [ALL]
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: experiment-results
