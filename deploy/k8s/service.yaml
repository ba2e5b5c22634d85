# The ClusterIP service balances connections, which suits REST (short requests) but pins each
# long-lived gRPC (HTTP/2) connection to one pod: see the README's "Scaling" for the L7 options.
apiVersion: v1
kind: Service
metadata:
  name: magtensor
  labels:
    app.kubernetes.io/name: magtensor
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: magtensor
  ports:
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
      # HTTP/2 without TLS (prior knowledge): meshes and gateways then speak h2c to the pods.
      appProtocol: kubernetes.io/h2c
---
# Headless: one DNS record per ready pod, for gRPC clients that balance themselves
# (e.g. target "dns:///magtensor-headless.NAMESPACE.svc:8080" with the round_robin policy).
apiVersion: v1
kind: Service
metadata:
  name: magtensor-headless
  labels:
    app.kubernetes.io/name: magtensor
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: magtensor
  ports:
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
      appProtocol: kubernetes.io/h2c
