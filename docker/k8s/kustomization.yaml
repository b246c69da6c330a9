# `kubectl apply -k docker/k8s` applies the env-servers, the trainer Job and the experiment's
# Indexed Job; pick a namespace
# with `kubectl apply -k docker/k8s -n NAMESPACE` or set `namespace:` here.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - env-server.yaml
  - experiment-job.yaml
  - trainer-job.yaml
images:
  - name: uavdc/env-server
    newTag: latest
  - name: uavdc/trainer
    newTag: latest
