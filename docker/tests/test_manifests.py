"""Static checks of the deployment files: the Kubernetes manifests against the Kubernetes JSON
schemas bundled in the `kubernetes-validate` package (no network), their cross-references, and
the compose file. No Docker or cluster needed.

Run: .venv/bin/python -m pytest -q docker/tests/test_manifests.py
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import kubernetes_validate
import pytest
import yaml

DOCKER = Path(__file__).resolve().parents[1]
K8S = DOCKER / "k8s"
MANIFESTS = sorted(p for p in K8S.glob("*.yaml") if p.name != "kustomization.yaml")
# Oldest Kubernetes with GA gRPC probes (1.27; beta from 1.24) and the newest the package ships.
K8S_VERSIONS = ["1.27.0", kubernetes_validate.latest_version()]


def load_all(path: Path) -> list[dict]:
    with path.open() as f:
        return [d for d in yaml.safe_load_all(f) if d]


def resources() -> dict[tuple[str, str], dict]:
    out = {}
    for path in MANIFESTS:
        for doc in load_all(path):
            out[(doc["kind"], doc["metadata"]["name"])] = doc
    return out


def dockerfile_user() -> str:
    text = (DOCKER / "env-server.Dockerfile").read_text()
    users = re.findall(r"^USER\s+(\S+)", text, re.M)
    assert users, "env-server.Dockerfile has no USER"
    return users[-1]


@pytest.mark.parametrize("version", K8S_VERSIONS)
@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: p.name)
def test_manifest_matches_kubernetes_schema(path: Path, version: str) -> None:
    docs = load_all(path)
    assert docs, f"{path} is empty"
    for doc in docs:
        # strict: unknown fields (typos) fail too.
        kubernetes_validate.validate(doc, version, strict=True)


def test_schema_validation_catches_mistakes() -> None:
    """The validator is not a no-op: a misspelt field and a wrong type both fail."""
    sts = resources()[("StatefulSet", "env-server")]
    typo = copy.deepcopy(sts)
    typo["spec"]["replica"] = typo["spec"].pop("replicas")
    wrong_type = copy.deepcopy(sts)
    wrong_type["spec"]["template"]["spec"]["containers"][0]["ports"][0]["containerPort"] = "grpc"
    for bad in (typo, wrong_type):
        with pytest.raises(kubernetes_validate.ValidationError):
            kubernetes_validate.validate(bad, K8S_VERSIONS[-1], strict=True)


def test_kustomization_lists_every_manifest() -> None:
    kust = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    assert kust["kind"] == "Kustomization"
    assert sorted(kust["resources"]) == sorted(p.name for p in MANIFESTS)


def test_env_server_service_is_headless_with_grpc_and_metrics_ports() -> None:
    """The headless Service names exactly two ports, `grpc` and `metrics`, each targeting the
    container port of the same name and number."""
    svc = resources()[("Service", "env-server")]
    assert svc["spec"]["clusterIP"] == "None"
    ports = {p["name"]: p for p in svc["spec"]["ports"]}
    assert sorted(ports) == ["grpc", "metrics"], svc["spec"]["ports"]
    sts = resources()[("StatefulSet", "env-server")]
    (c,) = sts["spec"]["template"]["spec"]["containers"]
    container = {p["name"]: p["containerPort"] for p in c["ports"]}
    for name, port in ports.items():
        assert port["targetPort"] == name, port
        assert port["port"] == container[name], (port, container)
        assert port["protocol"] == "TCP", port
    assert ports["grpc"]["port"] == 50051 and ports["grpc"]["appProtocol"] == "grpc"
    labels = sts["spec"]["template"]["metadata"]["labels"]
    assert svc["spec"]["selector"].items() <= labels.items()


def secret_mounts(pod: dict, container: dict) -> dict[str, tuple[dict, dict]]:
    """`volume name -> (secret volume source, mount)` for the Secret volumes a container mounts."""
    volumes = {v["name"]: v for v in pod.get("volumes", [])}
    out = {}
    for m in container.get("volumeMounts", []):
        v = volumes[m["name"]]
        if "secret" in v:
            out[m["name"]] = (v["secret"], m)
    return out


def test_env_server_reads_its_tokens_and_tls_from_secrets() -> None:
    """The tokens come from the Secret env-server-tokens (required, key `tokens`) mounted
    read-only where UAVDC_AUTH_TOKEN_FILE points; the TLS Secret env-server-tls is mounted
    read-only, optional, with TLS off until turned on (docker/README.md says how, with the same
    paths); both only readable by the pod's group; the probes stay token-free gRPC."""
    sts = resources()[("StatefulSet", "env-server")]
    pod = sts["spec"]["template"]["spec"]
    (c,) = pod["containers"]
    env = {e["name"]: e["value"] for e in c["env"]}
    mounts = secret_mounts(pod, c)
    assert sorted(mounts) == ["tls", "tokens"], mounts
    tokens, tokens_mount = mounts["tokens"]
    assert tokens["secretName"] == "env-server-tokens"
    assert not tokens.get("optional", False)
    assert env["UAVDC_AUTH_TOKEN_FILE"] == tokens_mount["mountPath"] + "/tokens"
    tls, tls_mount = mounts["tls"]
    assert tls["secretName"] == "env-server-tls" and tls["optional"] is True
    for source, mount in mounts.values():
        assert mount["readOnly"] is True, mount
        assert source["defaultMode"] == 0o440, source
    assert pod["securityContext"]["fsGroup"] == pod["securityContext"]["runAsGroup"]
    # TLS stays off in the base manifest (kubelet gRPC probes cannot speak TLS).
    assert not {"UAVDC_TLS_CERT", "UAVDC_TLS_KEY", "UAVDC_TLS_CLIENT_CA"} & env.keys()
    for probe in ("readinessProbe", "livenessProbe"):
        assert "grpc" in c[probe], probe
    readme = (DOCKER / "README.md").read_text()
    for path in ("tls.crt", "tls.key"):
        assert f"{tls_mount['mountPath']}/{path}" in readme, path
    assert "kubectl create secret generic env-server-tokens --from-file=tokens=" in readme
    assert "kubectl create secret tls env-server-tls" in readme


def test_env_server_statefulset() -> None:
    sts = resources()[("StatefulSet", "env-server")]
    spec = sts["spec"]
    assert spec["replicas"] == 3
    assert spec["serviceName"] == "env-server"
    assert spec["selector"]["matchLabels"].items() <= spec["template"]["metadata"]["labels"].items()
    pod = spec["template"]["spec"]
    (c,) = pod["containers"]
    env = {e["name"]: e["value"] for e in c["env"]}
    assert env["UAVDC_ADDR"] == "0.0.0.0:50051"
    assert c["ports"][0] == {"name": "grpc", "containerPort": 50051, "protocol": "TCP"}
    for probe in ("readinessProbe", "livenessProbe"):
        assert c[probe]["grpc"]["port"] == 50051, probe
    for kind in ("requests", "limits"):
        assert {"cpu", "memory"} <= c["resources"][kind].keys(), kind
    # Non-root, with the image's own uid (Kubernetes needs a numeric one for runAsNonRoot).
    assert pod["securityContext"]["runAsNonRoot"] is True
    uid, gid = dockerfile_user().split(":")
    assert str(pod["securityContext"]["runAsUser"]) == uid
    assert str(pod["securityContext"]["runAsGroup"]) == gid
    assert c["securityContext"]["allowPrivilegeEscalation"] is False
    assert c["securityContext"]["readOnlyRootFilesystem"] is True
    # The kubelet must wait longer than the server drains.
    assert pod["terminationGracePeriodSeconds"] > int(env["UAVDC_GRACE_PERIOD"])


def test_env_server_metrics_are_scraped_where_they_are_served() -> None:
    """The pod's Prometheus annotations name the container port called `metrics`, which is where
    UAVDC_METRICS_ADDR makes the server listen, and the image exposes and sets the same port."""
    sts = resources()[("StatefulSet", "env-server")]
    template = sts["spec"]["template"]
    notes = template["metadata"]["annotations"]
    (c,) = template["spec"]["containers"]
    ports = {p["name"]: p for p in c["ports"]}
    metrics = ports["metrics"]
    assert metrics["protocol"] == "TCP"
    assert metrics["containerPort"] != ports["grpc"]["containerPort"]
    assert notes["prometheus.io/scrape"] == "true"
    # Annotation values are strings.
    assert notes["prometheus.io/port"] == str(metrics["containerPort"])
    assert notes["prometheus.io/path"] == "/metrics"
    env = {e["name"]: e["value"] for e in c["env"]}
    assert env["UAVDC_METRICS_ADDR"] == f"0.0.0.0:{metrics['containerPort']}"
    # The probes stay on gRPC, not on the metrics port.
    for probe in ("readinessProbe", "livenessProbe"):
        assert c[probe]["grpc"]["port"] == ports["grpc"]["containerPort"], probe
    text = (DOCKER / "env-server.Dockerfile").read_text()
    (expose,) = re.findall(r"^EXPOSE (.+)$", text, re.M)
    assert f"{metrics['containerPort']}/tcp" in expose.split()
    assert f"UAVDC_METRICS_ADDR=0.0.0.0:{metrics['containerPort']}" in text


def expand(value: str, env: list[dict], namespace: str) -> str:
    """`value` with Kubernetes' `$(VAR)` references to `env` expanded, as the kubelet does (a
    `fieldRef` to metadata.namespace reads `namespace`; entries see only the ones before them)."""
    seen: dict[str, str] = {}
    for e in env:
        if "valueFrom" in e:
            assert e["valueFrom"] == {"fieldRef": {"fieldPath": "metadata.namespace"}}, e
            seen[e["name"]] = namespace
        else:
            seen[e["name"]] = re.sub(r"\$\((\w+)\)", lambda m: seen.get(m[1], m[0]), e["value"])
    out = re.sub(r"\$\((\w+)\)", lambda m: seen.get(m[1], m[0]), value)
    assert "$(" not in out, f"{value!r} refers to a variable the container does not define"
    return out


def test_trainer_job_discovers_the_env_servers_through_the_headless_service() -> None:
    """The trainer's one `--env` is the dns: target of the StatefulSet's headless Service (every
    ready pod's address, followed as pods come and go); no pod is named in the Job."""
    res = resources()
    sts = res[("StatefulSet", "env-server")]
    svc = res[("Service", sts["spec"]["serviceName"])]
    assert svc["spec"]["clusterIP"] == "None" and svc["spec"]["publishNotReadyAddresses"] is False
    (grpc,) = [p for p in svc["spec"]["ports"] if p["name"] == "grpc"]
    name = svc["metadata"]["name"]
    job = res[("Job", "trainer")]
    pod = job["spec"]["template"]["spec"]
    (trainer,) = pod["containers"]
    args = trainer["args"]
    envs = [args[i + 1] for i, a in enumerate(args) if a == "--env"]
    assert args[:2] == ["trainer", "train"] and "--run-dir" in args
    (target,) = envs
    ns = "team-a"
    want = f"dns:///{name}.{ns}.svc:{grpc['port']}"
    assert expand(target, trainer["env"], ns) == want
    # The form the client parses (client-rs/src/discovery.rs): dns:///NAME:PORT.
    assert re.fullmatch(r"dns:///[a-z0-9]([a-z0-9.-]*[a-z0-9])?:[0-9]+", want)
    assert not re.search(rf"{sts['metadata']['name']}-[0-9]", yaml.safe_dump(job))
    # The wait loop asks the same name for as many addresses as the StatefulSet has replicas.
    (wait,) = pod["initContainers"]
    wait_env = {e["name"]: e for e in wait["env"]}
    assert expand("$(ENV_SERVICE)", wait["env"], ns) == f"{name}.{ns}.svc"
    assert int(wait_env["MIN_ENV_SERVERS"]["value"]) == sts["spec"]["replicas"]
    claim = pod["volumes"][0]["persistentVolumeClaim"]["claimName"]
    assert ("PersistentVolumeClaim", claim) in res
    assert pod["securityContext"]["runAsNonRoot"] is True
    # It sends a token of the servers' own Secret, mounted where UAVDC_TOKEN_FILE points, at the
    # same path as in the servers.
    server_pod = sts["spec"]["template"]["spec"]
    (server,) = server_pod["containers"]
    server_env = {e["name"]: e.get("value") for e in server["env"]}
    env = {e["name"]: e.get("value") for e in trainer["env"]}
    (tokens, mount) = secret_mounts(pod, trainer)["tokens"]
    assert tokens["secretName"] == secret_mounts(server_pod, server)["tokens"][0]["secretName"]
    assert mount["readOnly"] is True
    assert env["UAVDC_TOKEN_FILE"] == mount["mountPath"] + "/tokens"
    assert env["UAVDC_TOKEN_FILE"] == server_env["UAVDC_AUTH_TOKEN_FILE"]
    assert pod["securityContext"]["fsGroup"] == server_pod["securityContext"]["fsGroup"]


def test_trainer_job_wait_loop_waits_for_enough_addresses(tmp_path: Path) -> None:
    """The init container's script, run with stand-ins for `getent` (the name lists 1, then 2,
    then 3 addresses, each on several lines as `getent ahosts` prints them) and `sleep`: it asks
    the Service's name and returns once MIN_ENV_SERVERS distinct addresses are listed."""
    import os
    import subprocess

    job = resources()[("Job", "trainer")]
    (wait,) = job["spec"]["template"]["spec"]["initContainers"]
    assert wait["command"][:2] == ["/bin/sh", "-c"]
    script = wait["command"][2]
    ns = "team-a"
    env = {e["name"]: expand(f"$({e['name']})", wait["env"], ns) for e in wait["env"]}
    calls = tmp_path / "calls"
    (tmp_path / "getent").write_text(
        "#!/bin/sh\n"
        f'echo "$*" >> {calls}\n'
        f"n=$(wc -l < {calls})\n"
        'for i in $(seq 1 "$n"); do\n'
        '  for t in STREAM DGRAM RAW; do echo "10.0.0.$i    $t $2"; done\n'
        "done\n"
    )
    (tmp_path / "sleep").write_text("#!/bin/sh\nexit 0\n")
    for f in ("getent", "sleep"):
        (tmp_path / f).chmod(0o755)
    subprocess.run(
        ["/bin/sh", "-c", script],
        env={**env, "PATH": f"{tmp_path}:{os.environ['PATH']}"},
        check=True,
        timeout=60,
    )
    asked = calls.read_text().splitlines()
    assert asked == [f"ahosts {env['ENV_SERVICE']}"] * int(env["MIN_ENV_SERVERS"]), asked


def test_compose_file() -> None:
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    services = compose["services"]
    servers = sorted(s for s in services if s.startswith("env-server-"))
    assert servers == ["env-server-1", "env-server-2", "env-server-3"]
    host_ports = []
    for name in servers:
        s = services[name]
        assert "healthcheck" in s and s["healthcheck"]["test"][1] == "/usr/local/bin/health-probe"
        (port,) = s["ports"]
        host, _, container = port.rpartition(":")
        assert container == "50051" and host.startswith("127.0.0.1:"), port
        host_ports.append(host)
    assert len(set(host_ports)) == 3
    trainer = services["trainer"]
    assert trainer["profiles"] == ["trainer"]
    assert trainer["image"].endswith("uavdc/trainer:latest}")
    cmd = trainer["command"]
    envs = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--env"]
    assert envs == [f"http://{s}:50051" for s in servers]
    assert cmd[cmd.index("--run-dir") + 1] == "/runs/compose"
    assert trainer["volumes"]
    for s in servers:
        assert trainer["depends_on"][s]["condition"] == "service_healthy"


def test_dockerfile_runtime_contract() -> None:
    text = (DOCKER / "env-server.Dockerfile").read_text()
    assert re.search(r"^EXPOSE 50051", text, re.M)
    assert re.search(r'^ENTRYPOINT \["/usr/local/bin/env-server"\]', text, re.M)
    assert re.search(r"^STOPSIGNAL SIGTERM", text, re.M)
    assert re.search(r"^HEALTHCHECK .*\n\s+CMD \[\"/usr/local/bin/health-probe\"", text, re.M)
    assert "UAVDC_ADDR=0.0.0.0:50051" in text and "UAVDC_LOG_FORMAT=json" in text
    assert dockerfile_user().split(":")[0] != "0"


def test_compose_tool_accepts_file() -> None:
    """`config` parses and interpolates the file with the real compose tool (no engine needed)."""
    import os
    import shutil
    import subprocess

    if shutil.which("docker") and subprocess.run(
        ["docker", "compose", "version"], capture_output=True
    ).returncode == 0:
        tool = ["docker", "compose"]
    elif shutil.which("docker-compose"):
        tool = ["docker-compose"]
    elif os.environ.get("CI") == "true":
        pytest.fail("no compose tool (docker compose or docker-compose)")
    else:
        pytest.skip("no compose tool (docker compose or docker-compose)")
    import tempfile

    tokens = tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False)
    tokens.write("t\n")
    tokens.close()
    auth = ["-f", str(DOCKER / "compose.auth.yaml")]
    for extra, files in (([], []), (["--profile", "trainer"], []), (["--profile", "trainer"], auth)):
        r = subprocess.run(
            [*tool, "-f", str(DOCKER / "compose.yaml"), *files, "-p", "uavdc-config-check", *extra,
             "config", "--services"],
            capture_output=True, text=True, timeout=60, env=dict(os.environ, UAVDC_TOKENS=tokens.name),
        )
        assert r.returncode == 0, r.stderr
        # (docker-compose 1.x lists profiled services here too; v2 only with --profile.)
        want = {"env-server-1", "env-server-2", "env-server-3"} | ({"trainer"} if extra else set())
        assert want <= set(r.stdout.split()), r.stdout
    # The auth override: every server reads the secret, the trainer sends it, health stays open.
    r = subprocess.run(
        [*tool, "-f", str(DOCKER / "compose.yaml"), *auth, "-p", "uavdc-config-check",
         "--profile", "trainer", "config"],
        capture_output=True, text=True, timeout=60, env=dict(os.environ, UAVDC_TOKENS=tokens.name),
    )
    assert r.returncode == 0, r.stderr
    merged = yaml.safe_load(r.stdout)["services"]
    for name in ("env-server-1", "env-server-2", "env-server-3"):
        env = merged[name]["environment"]
        assert env["UAVDC_AUTH_TOKEN_FILE"] == "/run/secrets/uavdc_tokens", name
        assert env["UAVDC_ADDR"] == "0.0.0.0:50051", name  # the base environment is kept
        assert merged[name]["healthcheck"]["test"][1] == "/usr/local/bin/health-probe"
    assert merged["trainer"]["environment"]["UAVDC_TOKEN_FILE"] == "/run/secrets/uavdc_tokens"
    os.unlink(tokens.name)


def test_experiment_job_runs_one_training_run_per_completion_index() -> None:
    res = resources()
    job = res[("Job", "experiment-e2")]
    spec = job["spec"]
    assert spec["completionMode"] == "Indexed"
    # E2's K sweep at the paper preset: K = 10, 15, …, 40 at 5 trainer seeds (trainer experiment
    # e2 --preset paper --seeds 5 --list-jobs).
    assert spec["completions"] == 35
    assert 1 <= spec["parallelism"] <= spec["completions"]
    pod = spec["template"]["spec"]
    assert pod["restartPolicy"] == "Never"
    (c,) = pod["containers"]
    env = {e["name"]: e for e in c["env"]}
    index = env["JOB_INDEX"]["valueFrom"]["fieldRef"]["fieldPath"]
    assert index == "metadata.annotations['batch.kubernetes.io/job-completion-index']"
    args = c["args"]
    assert args[:3] == ["trainer", "experiment", "e2"]
    assert args[args.index("--job") + 1] == "$(JOB_INDEX)"
    assert args[args.index("--preset") + 1] == "paper"
    assert int(args[args.index("--seeds") + 1]) * 7 == spec["completions"]
    # Every index writes into the same shared results folder, and ships its model there.
    mount = c["volumeMounts"][0]["mountPath"]
    assert args[args.index("--out") + 1].startswith(mount + "/")
    assert args[args.index("--models") + 1].startswith(mount + "/")
    claim = pod["volumes"][0]["persistentVolumeClaim"]["claimName"]
    pvc = res[("PersistentVolumeClaim", claim)]
    assert pvc["spec"]["accessModes"] == ["ReadWriteMany"]
    assert pod["securityContext"]["runAsNonRoot"] is True
