#!/usr/bin/env bash
# Validate deploy/k8s: `kustomize build` (kustomize from npm), then kubernetes-validate (PyPI)
# against Kubernetes $K8S_VERSION in strict mode (unknown fields refused), then the rules a
# schema cannot say: probes on /healthz and /readyz, the grace period covering the shutdown
# delay plus the request timeout, non-root, read-only root, no privilege escalation, the
# service's h2c port, and the image tag following Cargo.toml. The validator is shown to be live
# on a manifest with a wrong type.
set -euo pipefail
cd "$(dirname "$0")/.."
K8S_VERSION="${K8S_VERSION:-1.37.0}"
tools="${MAGTENSOR_TOOLS:-/tmp/magtensor-tools}"
mkdir -p "$tools"
if [ ! -x "$tools/k8s-venv/bin/kubernetes-validate" ]; then
  python3 -m venv "$tools/k8s-venv"
  "$tools/k8s-venv/bin/pip" install -q kubernetes-validate==1.37.0 pyyaml==6.0.2
fi
if [ ! -x "$tools/kustomize/node_modules/.bin/kustomize" ]; then
  npm install --silent --no-audit --no-fund --prefix "$tools/kustomize" kustomize@4.5.4 >/dev/null
fi
built=$(mktemp --suffix=.yaml)
trap 'rm -f "$built" "$built.bad.yaml"' EXIT
"$tools/kustomize/node_modules/.bin/kustomize" build deploy/k8s >"$built"
"$tools/k8s-venv/bin/kubernetes-validate" --quiet --strict -k "$K8S_VERSION" "$built"
echo "kubernetes-validate $K8S_VERSION --strict: $(grep -c '^kind:' "$built") resources pass"

# Live: the same manifests with one wrong type must fail.
sed 's/^  replicas: 2$/  replicas: two/' "$built" >"$built.bad.yaml"
if "$tools/k8s-venv/bin/kubernetes-validate" --quiet --strict -k "$K8S_VERSION" "$built.bad.yaml" >/dev/null 2>&1; then
  echo "kubernetes-validate passed a Deployment with replicas: two" >&2
  exit 1
fi

VERSION=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n1)
"$tools/k8s-venv/bin/python" - "$built" "$VERSION" <<'PY'
import sys, yaml
docs = {d["kind"]: d for d in yaml.safe_load_all(open(sys.argv[1])) if d}
services = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d and d["kind"] == "Service"]
version = sys.argv[2]
errors = []
def need(ok, what):
    if not ok:
        errors.append(what)
for kind in ("Deployment", "Service", "HorizontalPodAutoscaler", "PodDisruptionBudget"):
    need(kind in docs, f"no {kind}")
pod = docs["Deployment"]["spec"]["template"]["spec"]
(c,) = pod["containers"]
env = {e["name"]: e.get("value") for e in c.get("env", [])}
need(c["image"] == f"localhost/magtensor:{version}", f"image {c['image']} is not localhost/magtensor:{version}")
need(c["livenessProbe"]["httpGet"]["path"] == "/healthz", "liveness probe is not /healthz")
need(c["readinessProbe"]["httpGet"]["path"] == "/readyz", "readiness probe is not /readyz")
delay = float(env.get("MAGTENSOR_SHUTDOWN_DELAY") or 0)
timeout = float(env.get("MAGTENSOR_REQUEST_TIMEOUT") or 30)
need(delay > 0, "no MAGTENSOR_SHUTDOWN_DELAY")
need(pod["terminationGracePeriodSeconds"] >= delay + timeout,
     f"grace period {pod['terminationGracePeriodSeconds']} s < shutdown delay {delay} + request timeout {timeout}")
sc = c["securityContext"]
need(sc.get("readOnlyRootFilesystem") is True, "root filesystem not read-only")
need(sc.get("allowPrivilegeEscalation") is False, "privilege escalation allowed")
need(pod["securityContext"].get("runAsNonRoot") is True and pod["securityContext"].get("runAsUser", 0) != 0, "may run as root")
need(c["resources"]["limits"].get("memory") and c["resources"]["requests"].get("cpu"), "no memory limit or cpu request")
for s in services:
    need(all(p.get("appProtocol") == "kubernetes.io/h2c" for p in s["spec"]["ports"]), f"service {s['metadata']['name']}: port not h2c")
hpa = docs["HorizontalPodAutoscaler"]["spec"]
need(hpa["scaleTargetRef"]["name"] == docs["Deployment"]["metadata"]["name"], "HPA targets another Deployment")
need(any(m["resource"]["name"] == "cpu" for m in hpa["metrics"]), "HPA not on CPU")
sel = docs["PodDisruptionBudget"]["spec"]["selector"]["matchLabels"].items()
need(sel <= docs["Deployment"]["spec"]["template"]["metadata"]["labels"].items(), "PDB selects no pod")
if errors:
    sys.exit("deploy/k8s: " + "; ".join(errors))
print("deploy/k8s: probes, grace period, security context, h2c ports, HPA and PDB as required")
PY
