# `kubectl apply -k docker/k8s` applies both the env-servers and the trainer Job; pick a namespace
# with `kubectl apply -k docker/k8s -n NAMESPACE` or set `namespace:` here.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - env-server.yaml
  - trainer-job.yaml
images:
  - name: uavdc/env-server
    newTag: latest
  - name: uavdc/trainer
    newTag: latest
