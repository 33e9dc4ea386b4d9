"""The KubeRay manifests in k8s/ and the Dockerfile, checked offline.

* Every RayCluster and RayJob is valid against KubeRay's CRD schema (``ray.io/v1``
  ``openAPIV3Schema`` as JSON Schema Draft 7, with the Kubernetes extensions translated and
  ``additionalProperties: false`` on every object that lists its properties, so an unknown field is an
  error, as ``kubectl apply --validate=strict`` makes it). The CRDs are KubeRay's, vendored in
  ``tests/data/kuberay-crds/`` (its README says the version, the licence and what was stripped), so the
  suite needs nothing beside the repository.
* The core objects (PersistentVolumeClaim, Deployment, Service, NetworkPolicy) are valid against the
  Kubernetes API schemas that ``kubernetes-validate`` ships, strictly. (That package can't check custom
  resources: it passes them silently, hence the CRD validation above.)
* The pieces fit: each RayJob's entrypoint is a real ``depoint`` command line that names real files of
  the repository, the jobs select the RayCluster, MLFLOW_TRACKING_URI names the MLflow Service that the
  server answers to, the volumes exist, and the Dockerfile's Ray and torch versions are pyproject's.
"""

from __future__ import annotations

import copy
import functools
import json
import re
import shlex
from pathlib import Path

import jsonschema
import kubernetes_validate
import pytest
import yaml

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
K8S = ROOT / "k8s"
CRDS = Path(__file__).resolve().parent / "data" / "kuberay-crds"
CRD_FILES = {"RayCluster": "ray.io_rayclusters.json", "RayJob": "ray.io_rayjobs.json"}
CORE_KINDS = {"PersistentVolumeClaim", "Deployment", "Service", "NetworkPolicy"}
K8S_VERSION = "1.33.0"  # the Kubernetes API the core objects are checked against


def _manifests() -> list[tuple[str, dict]]:
    out = []
    for path in sorted(K8S.glob("*.yaml")) + sorted(K8S.glob("*.yml")):
        for i, doc in enumerate(yaml.safe_load_all(path.read_text())):
            if doc is not None:
                out.append((f"{path.name}#{i}:{doc.get('kind')}/{doc.get('metadata', {}).get('name')}", doc))
    return out


MANIFESTS = _manifests()


def _of_kind(kind: str) -> list[dict]:
    return [doc for _, doc in MANIFESTS if doc["kind"] == kind]


def _strict(node):
    """openAPIV3Schema (Kubernetes structural schema) -> plain JSON Schema Draft 7, unknown fields errors."""
    if isinstance(node, list):
        return [_strict(x) for x in node]
    if not isinstance(node, dict):
        return node
    node = {k: _strict(v) for k, v in node.items()}
    if node.pop("x-kubernetes-int-or-string", False):
        node.pop("type", None)
        node["anyOf"] = [{"type": "integer"}, {"type": "string"}]
    if node.pop("nullable", False):
        if "type" in node:
            node["type"] = [node["type"], "null"]
        elif "anyOf" in node:
            node["anyOf"] = [*node["anyOf"], {"type": "null"}]
        if "enum" in node:
            node["enum"] = [*node["enum"], None]
    if ("properties" in node and "additionalProperties" not in node
            and not node.get("x-kubernetes-preserve-unknown-fields")):
        props = dict(node["properties"])
        if node.get("x-kubernetes-embedded-resource"):  # an embedded object may carry its own type metadata
            props = {"apiVersion": {"type": "string"}, "kind": {"type": "string"},
                     "metadata": {"type": "object"}, **props}
        node["properties"] = props
        node["additionalProperties"] = False
    return node


@functools.cache
def _crd_validator(kind: str) -> jsonschema.Draft7Validator:
    crd = json.loads((CRDS / CRD_FILES[kind]).read_text())
    assert crd["spec"]["group"] == "ray.io" and crd["spec"]["names"]["kind"] == kind
    (version,) = [v for v in crd["spec"]["versions"] if v["name"] == "v1"]
    schema = _strict(version["schema"]["openAPIV3Schema"])
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema)


def _metadata_errors(doc: dict) -> list[str]:
    meta = doc.get("metadata")
    if not isinstance(meta, dict):
        return ["metadata: missing"]
    errors = []
    if not re.fullmatch(r"[a-z0-9]([-a-z0-9]*[a-z0-9])?", str(meta.get("name", ""))) or len(meta["name"]) > 63:
        errors.append(f"metadata.name {meta.get('name')!r}: not a DNS-1123 label")
    unknown = set(meta) - {"name", "namespace", "labels", "annotations"}
    if unknown:
        errors.append(f"metadata: unexpected fields {sorted(unknown)}")
    for key in ("labels", "annotations"):
        if key in meta and not all(isinstance(v, str) for v in meta[key].values()):
            errors.append(f"metadata.{key}: values must be strings")
    return errors


def validation_errors(doc: dict) -> list[str]:
    """Every problem found in one manifest; empty when it is valid."""
    errors = _metadata_errors(doc)
    kind = doc.get("kind")
    if kind in CRD_FILES:
        if doc.get("apiVersion") != "ray.io/v1":
            errors.append(f"apiVersion {doc.get('apiVersion')!r}: expected ray.io/v1")
        validator = _crd_validator(kind)
        errors += [f"{'.'.join(map(str, e.absolute_path)) or '<root>'}: {e.message}"
                   for e in sorted(validator.iter_errors(doc), key=lambda e: list(map(str, e.absolute_path)))]
    elif kind in CORE_KINDS:
        try:
            kubernetes_validate.validate(doc, K8S_VERSION, strict=True)
        except kubernetes_validate.ValidationError as exc:
            errors.append(f"{'.'.join(map(str, exc.path)) or '<root>'}: {exc.message}")
    else:
        errors.append(f"kind {kind!r}: not one this test knows (add its schema check)")
    return errors


# ---------------------------------------------------------------------------------------------------------
# schema validation


def test_the_folder_holds_the_manifests_the_project_needs():
    kinds = sorted(doc["kind"] for _, doc in MANIFESTS)
    assert kinds.count("RayCluster") == 1 and kinds.count("RayJob") == 2
    assert {"Deployment", "Service", "PersistentVolumeClaim"} <= set(kinds)
    assert all(doc["apiVersion"] == "ray.io/v1" for _, doc in MANIFESTS if doc["kind"].startswith("Ray"))


@pytest.mark.parametrize("doc", [d for _, d in MANIFESTS], ids=[name for name, _ in MANIFESTS])
def test_manifest_is_valid(doc):
    assert validation_errors(doc) == []


def _cluster() -> dict:
    (cluster,) = _of_kind("RayCluster")
    return cluster


def _mutated(doc: dict, path: list, key: str, value) -> dict:
    doc = copy.deepcopy(doc)
    node = doc
    for step in path:
        node = node[step]
    node[key] = value
    return doc


@pytest.mark.parametrize("path,key,value,expected", [
    (["spec"], "headGroupSpecs", {}, "Additional properties are not allowed ('headGroupSpecs'"),
    (["spec", "headGroupSpec"], "rayStartParam", {}, "'rayStartParam' was unexpected"),
    (["spec", "workerGroupSpecs", 0], "minReplica", 0, "'minReplica' was unexpected"),
    (["spec", "headGroupSpec", "template", "spec", "containers", 0], "imagee", "x", "'imagee' was unexpected"),
    (["spec", "workerGroupSpecs", 0, "template", "spec", "containers", 0, "resources", "limits"],
     "cpu", [4], "is not valid under any of the given schemas"),  # int-or-string
    (["spec", "workerGroupSpecs", 0], "maxReplicas", "8", "'8' is not of type 'integer'"),
    (["spec", "authOptions"], "mode", "password", "'password' is not one of ['disabled', 'token']"),
])
def test_a_bad_raycluster_fails_validation(path, key, value, expected):
    assert validation_errors(_cluster()) == []
    errors = validation_errors(_mutated(_cluster(), path, key, value))
    assert any(expected in e for e in errors), errors


def test_a_bad_rayjob_or_core_object_fails_validation():
    job = _of_kind("RayJob")[0]
    assert validation_errors(_mutated(job, ["spec"], "entrypointNumCPUs", 2)) == [
        "spec: Additional properties are not allowed ('entrypointNumCPUs' was unexpected)"]
    assert validation_errors(_mutated(job, ["spec"], "clusterSelector", "depoint")) == [
        "spec.clusterSelector: 'depoint' is not of type 'object'"]
    cluster = copy.deepcopy(_cluster())
    del cluster["spec"]["headGroupSpec"]["template"]
    assert validation_errors(cluster) == ["spec.headGroupSpec: 'template' is a required property"]
    deployment = _of_kind("Deployment")[0]
    assert validation_errors(_mutated(deployment, ["spec", "template", "spec"], "container", [])) == [
        "spec.template.spec: Additional properties are not allowed ('container' was unexpected)"]
    service = _of_kind("Service")[0]
    assert validation_errors(_mutated(service, ["spec"], "ports", "5000")) == [
        "spec.ports: '5000' is not of type 'array', 'null'"]
    assert validation_errors({**deployment, "metadata": {"name": "Not_A_Name"}}) == [
        "metadata.name 'Not_A_Name': not a DNS-1123 label"]
    assert validation_errors({"apiVersion": "v1", "kind": "Pod", "metadata": {"name": "x"}}) == [
        "kind 'Pod': not one this test knows (add its schema check)"]


def test_the_schema_translation_keeps_the_kubernetes_extensions():
    schema = _strict({"type": "object", "properties": {
        "port": {"x-kubernetes-int-or-string": True},
        "note": {"type": "string", "nullable": True},
        "free": {"type": "object", "x-kubernetes-preserve-unknown-fields": True, "properties": {"a": {}}},
        "map": {"type": "object", "additionalProperties": {"type": "string"}}}})
    v = jsonschema.Draft7Validator(schema)
    assert not list(v.iter_errors({"port": 80, "note": None, "free": {"b": 1}, "map": {"k": "v"}}))
    assert not list(v.iter_errors({"port": "http"}))
    assert list(v.iter_errors({"port": 1.5})) and list(v.iter_errors({"other": 1}))


# ---------------------------------------------------------------------------------------------------------
# the pieces fit together


def _containers(pod_template: dict) -> list[dict]:
    return pod_template["spec"]["containers"]


def _cluster_pod_templates() -> list[dict]:
    spec = _cluster()["spec"]
    return [spec["headGroupSpec"]["template"], *(g["template"] for g in spec["workerGroupSpecs"])]


def test_raycluster_autoscales_a_cpu_group_and_has_an_optional_gpu_group():
    spec = _cluster()["spec"]
    assert spec["enableInTreeAutoscaling"] is True
    assert spec["authOptions"]["mode"] == "token"
    assert spec["headGroupSpec"]["rayStartParams"]["num-cpus"] == "0"
    groups = {g["groupName"]: g for g in spec["workerGroupSpecs"]}
    assert set(groups) == {"cpu", "gpu"}
    cpu, gpu = groups["cpu"], groups["gpu"]
    assert cpu["minReplicas"] == 0 < cpu["maxReplicas"] and cpu["minReplicas"] <= cpu["replicas"] <= cpu["maxReplicas"]
    assert gpu["replicas"] == 0 and gpu["minReplicas"] == 0 < gpu["maxReplicas"]
    (gpu_container,) = _containers(gpu["template"])
    assert int(gpu_container["resources"]["limits"]["nvidia.com/gpu"]) == 1
    assert "nvidia.com/gpu" not in str(_containers(cpu["template"]))


def _rayjob_argv(job: dict) -> list[str]:
    argv = shlex.split(job["spec"]["entrypoint"])
    assert argv[0] == "depoint", f"{job['metadata']['name']}: entrypoint must run the depoint CLI: {argv}"
    return argv[1:]


@pytest.mark.parametrize("job", _of_kind("RayJob"), ids=[j["metadata"]["name"] for j in _of_kind("RayJob")])
def test_rayjob_entrypoint_is_a_real_depoint_command_on_real_files(job, monkeypatch, capsys):
    from rllib_depoint.cli import build_parser

    argv = _rayjob_argv(job)
    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    assert argv[0] in commands, f"{argv[0]!r} is not a depoint command (have: {sorted(commands)})"
    # the entrypoint runs in the image's copy of the repository root (Dockerfile WORKDIR = containers'
    # workingDir, checked below), so its relative paths are the repository's
    monkeypatch.chdir(ROOT)
    try:
        args = parser.parse_args(argv)
    except SystemExit:
        pytest.fail(f"depoint rejects the entrypoint {argv}: {capsys.readouterr().err}")
    assert args.command == argv[0]
    files = [a for a in argv if re.search(r"\.(ya?ml|csv|npz|json)$", a)]
    assert files, "the entrypoint names no scenario, policy or sweep file"
    for f in files:
        assert not Path(f).is_absolute() and (ROOT / f).is_file(), f"{f}: not a file of the repository"
    # outputs go to the shared runs volume
    out = argv[argv.index("--out") + 1]
    assert Path(out).parts[0] == "runs", out


def test_rayjobs_run_on_the_cluster_and_track_into_the_mlflow_service():
    cluster = _cluster()
    (service,) = _of_kind("Service")
    (deployment,) = _of_kind("Deployment")
    (mlflow,) = _containers(deployment["spec"]["template"])
    port = service["spec"]["ports"][0]
    uri = f"http://{service['metadata']['name']}:{port['port']}"
    jobs = _of_kind("RayJob")
    assert {j["metadata"]["name"] for j in jobs} and all(
        j["spec"]["clusterSelector"] == {"ray.io/cluster": cluster["metadata"]["name"]} for j in jobs)
    assert all(j["spec"].get("shutdownAfterJobFinishes") is False and "rayClusterSpec" not in j["spec"] for j in jobs)
    for job in jobs:
        runtime_env = yaml.safe_load(job["spec"]["runtimeEnvYAML"])
        assert runtime_env["env_vars"]["MLFLOW_TRACKING_URI"] == uri
    for template in _cluster_pod_templates():
        for c in _containers(template):
            assert {"name": "MLFLOW_TRACKING_URI", "value": uri} in c["env"]

    # the Service reaches the server, which answers to that host name
    assert service["spec"]["selector"].items() <= deployment["spec"]["template"]["metadata"]["labels"].items()
    assert deployment["spec"]["selector"]["matchLabels"] == service["spec"]["selector"]
    assert port["targetPort"] in [p["name"] for p in mlflow["ports"]] + [p["containerPort"] for p in mlflow["ports"]]
    args = dict(a.removeprefix("--").split("=", 1) for a in mlflow["args"])
    assert mlflow["command"] == ["mlflow", "server"]
    assert args["host"] == "0.0.0.0" and int(args["port"]) == (
        next(p["containerPort"] for p in mlflow["ports"] if port["targetPort"] in (p["name"], p["containerPort"])))
    assert args["workers"] == "1"
    assert args["backend-store-uri"] == "sqlite:////mlflow/mlflow.db" and args["artifacts-destination"] == "/mlflow/artifacts"
    assert f"{service['metadata']['name']}:{port['port']}" in args["allowed-hosts"].split(",")
    assert {"name": "MLFLOW_SERVER_ENABLE_JOB_EXECUTION", "value": "false"} in mlflow["env"]
    assert deployment["spec"]["replicas"] == 1 and deployment["spec"]["strategy"]["type"] == "Recreate"
    (policy,) = _of_kind("NetworkPolicy")
    assert policy["spec"]["podSelector"]["matchLabels"] == service["spec"]["selector"]
    assert policy["spec"]["ingress"][0]["from"] == [
        {"podSelector": {"matchLabels": {"ray.io/cluster": cluster["metadata"]["name"]}}}]


def _volume_claims(template: dict) -> dict[str, str]:
    return {v["name"]: v["persistentVolumeClaim"]["claimName"]
            for v in template["spec"].get("volumes", []) if "persistentVolumeClaim" in v}


def test_volumes_name_claims_of_this_folder():
    claims = {c["metadata"]["name"]: c for c in _of_kind("PersistentVolumeClaim")}
    (deployment,) = _of_kind("Deployment")
    mlflow_claims = _volume_claims(deployment["spec"]["template"])
    assert set(mlflow_claims.values()) <= set(claims)
    (mount,) = _containers(deployment["spec"]["template"])[0]["volumeMounts"]
    assert mount["mountPath"] == "/mlflow" and mount["name"] in mlflow_claims
    for template in _cluster_pod_templates():
        vols = _volume_claims(template)
        assert set(vols.values()) <= set(claims)
        for c in _containers(template):
            runs = [m for m in c["volumeMounts"] if m["name"] in vols]
            assert [m["mountPath"] for m in runs] == [f"{c['workingDir']}/runs"]
            assert claims[vols[runs[0]["name"]]]["spec"]["accessModes"] == ["ReadWriteMany"]


# ---------------------------------------------------------------------------------------------------------
# the image


def _dockerfile_args() -> tuple[dict[str, list[str]], list[str]]:
    text = (ROOT / "Dockerfile").read_text()
    lines = re.sub(r"\\\n", " ", text).splitlines()
    args: dict[str, list[str]] = {}
    for line in lines:
        m = re.match(r"\s*ARG\s+(\w+)=(\S+)\s*$", line)
        if m:
            args.setdefault(m.group(1), []).append(m.group(2))
    return args, lines


def _pin(requirements: list[str], name: str) -> str:
    (req,) = [r for r in requirements if re.match(rf"{name}(\[[^\]]*\])?\s*==", r)]
    return req.split("==", 1)[1].strip()


def test_dockerfile_versions_are_pyprojects():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    constraints = [line.strip() for line in (ROOT / "constraints.txt").read_text().splitlines()
                   if line.strip() and not line.startswith("#")]
    ray_version, torch_version = _pin(project["dependencies"], "ray"), _pin(project["dependencies"], "torch")
    assert (_pin(constraints, "ray"), _pin(constraints, "torch")) == (ray_version, torch_version)
    assert (ray_version, torch_version) == ("2.61.0", "2.13.0")

    args, lines = _dockerfile_args()
    assert set(args["RAY_VERSION"]) == {ray_version}  # declared before FROM and again after it
    assert args["TORCH_VERSION"] == [torch_version]
    assert args["TORCH_INDEX_URL"][0].endswith("/cpu")  # the default image is the CPU build
    (base,) = [line for line in lines if line.startswith("FROM ")]
    assert base.split()[1] == "rayproject/ray:${RAY_VERSION}-${PYTHON_TAG}-${RAY_IMAGE_VARIANT}"
    py = re.fullmatch(r"py3(\d+)", args["PYTHON_TAG"][0])
    assert py and int(py.group(1)) >= int(re.search(r">=3\.(\d+)", project["requires-python"]).group(1))
    assert args["RAY_IMAGE_VARIANT"] == ["cpu"]
    install = [line for line in lines if line.lstrip().startswith("RUN pip install")]
    assert any('"torch==${TORCH_VERSION}"' in line and "${TORCH_INDEX_URL}" in line for line in install)
    assert any("-c constraints.txt" in line for line in install)

    # k8s/ runs this image at the same Ray version, in its WORKDIR
    (workdir,) = [line.split()[1] for line in lines if line.startswith("WORKDIR ")]
    assert _cluster()["spec"]["rayVersion"] == ray_version
    images = {c["image"] for t in _cluster_pod_templates() for c in _containers(t)}
    images |= {c["image"] for d in _of_kind("Deployment") for c in _containers(d["spec"]["template"])}
    assert images == {f"rllib-depoint:{project['version']}", f"rllib-depoint:{project['version']}-gpu"}
    assert {c["workingDir"] for t in _cluster_pod_templates() for c in _containers(t)} == {workdir}


def test_dockerignore_keeps_local_state_out_of_the_image():
    ignored = {line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()}
    assert {".git", ".venv", "runs", "*.db"} <= ignored
    for needed in ("rllib_depoint", "env", "policies", "pyproject.toml", "constraints.txt"):
        assert needed not in ignored and (ROOT / needed).exists()
