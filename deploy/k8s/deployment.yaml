# One stateless replica per pod: REST (HTTP/1.1 and h2c) and gRPC on port 8080.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: magtensor
  labels:
    app.kubernetes.io/name: magtensor
spec:
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: magtensor
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: magtensor
    spec:
      # SIGTERM → /readyz 503 at once, requests still served for --shutdown-delay (10 s) while
      # endpoints and balancers drop the pod, then in-flight requests finish (each at most the
      # 30 s request timeout): 10 + 30 + 5 s of margin.
      terminationGracePeriodSeconds: 45
      automountServiceAccountToken: false
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: magtensor
          image: magtensor
          imagePullPolicy: IfNotPresent
          args: ["serve"]
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
          env:
            - name: MAGTENSOR_LISTEN
              value: "0.0.0.0:8080"
            - name: MAGTENSOR_LOG_FORMAT
              value: json
            - name: MAGTENSOR_SHUTDOWN_DELAY
              value: "10"
            - name: MAGTENSOR_REQUEST_TIMEOUT
              value: "30"
            # One job worker per core of the CPU limit, not per core of the node.
            - name: MAGTENSOR_WORKERS
              valueFrom:
                resourceFieldRef:
                  resource: limits.cpu
                  divisor: "1"
            # Jobs are admitted by the bytes they will hold, within three quarters of the
            # container's memory limit (--max-inflight-bytes, read from the cgroup):
            # RELIABILITY.md, "What a replica holds".
            - name: MAGTENSOR_MAX_JOBS
              value: "8"
            - name: MAGTENSOR_MAX_BODY_BYTES
              value: "16777216"
          # Sized from RELIABILITY.md ("What a replica holds"): 14 MB idle; 248–270 MB with 8
          # concurrent 15 MB jobs of every kind and no budget; under this limit 16 concurrent
          # 16 MB targets jobs peak at 149 MB (the budget refusing what would not fit).
          resources:
            requests:
              cpu: "1"
              memory: 128Mi
            limits:
              cpu: "2"
              memory: 512Mi
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 2
            timeoutSeconds: 2
            failureThreshold: 1
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            privileged: false
            capabilities:
              drop: ["ALL"]
