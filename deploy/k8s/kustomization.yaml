# magtensor on Kubernetes: `kubectl apply -k deploy/k8s` (or `kustomize build deploy/k8s`).
# Set the image you pushed with `kustomize edit set image magtensor=REGISTRY/magtensor:TAG`.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
labels:
  - pairs:
      app.kubernetes.io/part-of: magtensor
images:
  - name: magtensor
    newName: localhost/magtensor
    newTag: 0.1.0
