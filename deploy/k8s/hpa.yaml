# The work is CPU-bound (RELIABILITY.md: both cores busy at 4 clients): scale on CPU.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: magtensor
  labels:
    app.kubernetes.io/name: magtensor
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: magtensor
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
