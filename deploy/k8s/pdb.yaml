# Voluntary disruptions (drains, upgrades) take at most one replica at a time.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: magtensor
  labels:
    app.kubernetes.io/name: magtensor
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: magtensor
