"""End-to-end tests with real containers: builds the env-server image (docker/build.sh, which
makes the base image first when it is missing), starts the three env-servers of
docker/compose.yaml on their private network, and checks health, gRPC service from the host,
name resolution between containers, graceful stop and restart.

Run (as root, Docker engine running, docker-compose or the compose plugin installed):
    .venv/bin/python -m pytest -q docker/tests/test_containers.py

Environment:
    UAVDC_IMAGE            image tag to test (default uavdc/env-server:latest)
    UAVDC_IMAGE_PREBUILT=1 do not run docker/build.sh (the image must exist)
    UAVDC_ENV_DEMO         env-demo binary (default target/release/examples/env-demo)
    UAVDC_SRC              passed on to docker/build.sh: the source tree to build
Without a Docker engine the tests skip, except under CI=true, where they fail.

The trainer image (UAVDC_TRAINER_IMAGE, default uavdc/trainer:latest, built by `docker/build.sh
--trainer`) trains in a container on the compose network against two of the servers.

The trainer test runs the host's `trainer` binary (UAVDC_TRAINER, default target/release/trainer,
else target/debug/trainer) against the three containers: one is stopped mid-run, training goes on
on the other two, the final checkpoint evaluates, and the stopped server is restarted and serves.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import grpc
import pytest

DOCKER = Path(__file__).resolve().parents[1]
REPO = DOCKER.parent
IMAGE = os.environ.get("UAVDC_IMAGE", "uavdc/env-server:latest")
TRAINER_IMAGE = os.environ.get("UAVDC_TRAINER_IMAGE", "uavdc/trainer:latest")
SERVERS = ["env-server-1", "env-server-2", "env-server-3"]
GRACE_PERIOD_S = 5  # UAVDC_GRACE_PERIOD in compose.yaml
STOP_TIMEOUT_S = 10  # docker stop -t: SIGKILL after this


def run(*args: str, check: bool = True, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(args, check=check, timeout=timeout, text=True, capture_output=True, **kw)


def docker_available() -> str | None:
    """None when a Docker engine answers, else why not."""
    if shutil.which("docker") is None:
        return "no docker client on PATH"
    try:
        r = run("docker", "info", "--format", "{{.ServerVersion}}", check=False, timeout=30)
    except subprocess.TimeoutExpired:
        return "docker info timed out"
    return None if r.returncode == 0 else f"docker engine not reachable: {r.stderr.strip()}"


def compose_command() -> list[str]:
    if run("docker", "compose", "version", check=False).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    pytest.fail("neither `docker compose` nor docker-compose is installed")


def free_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def grpc_health(url: str, service: str = "", timeout: float = 3.0) -> str:
    """grpc.health.v1.Health/Check over grpcio with hand-encoded messages (no generated stubs):
    the status name, or the gRPC error code's name."""
    names = {0: "UNKNOWN", 1: "SERVING", 2: "NOT_SERVING", 3: "SERVICE_UNKNOWN"}
    svc = service.encode()
    request = (b"\x0a" + bytes([len(svc)]) + svc) if svc else b""
    target = url.removeprefix("http://")
    with grpc.insecure_channel(target) as channel:
        check = channel.unary_unary("/grpc.health.v1.Health/Check")
        try:
            reply = check(request, timeout=timeout)
        except grpc.RpcError as e:
            return e.code().name
    # HealthCheckResponse { ServingStatus status = 1; }: empty means 0 (UNKNOWN).
    status = reply[1] if len(reply) >= 2 and reply[0] == 0x08 else 0
    return names.get(status, str(status))


def env_demo() -> Path:
    path = Path(os.environ.get("UAVDC_ENV_DEMO", REPO / "target/release/examples/env-demo"))
    if not path.is_file():
        msg = f"{path} not built (cargo build --release -p uavdc-client --features embedded --example env-demo)"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    return path


def trainer_bin() -> Path:
    if os.environ.get("UAVDC_TRAINER"):
        candidates = [Path(os.environ["UAVDC_TRAINER"])]
    else:
        candidates = [REPO / "target/release/trainer", REPO / "target/debug/trainer"]
    for path in candidates:
        if path.is_file():
            return path
    msg = f"no trainer binary in {', '.join(map(str, candidates))} (cargo build -p uavdc-trainer)"
    if os.environ.get("CI") == "true":
        pytest.fail(msg)
    pytest.skip(msg)


def episode(url: str, episodes: int = 1, timeout: float = 120) -> str:
    """Runs env-demo's scripted greedy session against URL; its output (it exits 0 on success)."""
    r = run(str(env_demo()), "--addr", url, "--episodes", str(episodes), "--lanes", "2",
            check=False, timeout=timeout)
    assert r.returncode == 0, f"env-demo against {url} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    return r.stdout


def state(cid: str) -> dict:
    return json.loads(run("docker", "inspect", "--format", "{{json .State}}", cid).stdout)


def wait_healthy(cids: list[str], timeout: float = 60) -> float:
    """Seconds until every container reports healthy; fails on a stopped or unhealthy one."""
    t0 = time.monotonic()
    pending = set(cids)
    while pending:
        for cid in list(pending):
            s = state(cid)
            health = (s.get("Health") or {}).get("Status")
            assert s["Running"], f"{cid[:12]} is not running: {s}"
            assert health != "unhealthy", f"{cid[:12]} unhealthy: {s['Health']['Log'][-1:]}"
            if health == "healthy":
                pending.discard(cid)
        if pending:
            assert time.monotonic() - t0 < timeout, f"not healthy after {timeout} s: {pending}"
            time.sleep(0.5)
    return time.monotonic() - t0


def wait_serving(url: str, timeout: float = 30) -> None:
    t0 = time.monotonic()
    while (status := grpc_health(url, timeout=1.0)) != "SERVING":
        assert time.monotonic() - t0 < timeout, f"{url}: {status} after {timeout} s"
        time.sleep(0.2)


@dataclass
class Cluster:
    project: str
    base: list[str]
    ports: dict[str, int]
    cids: dict[str, str] = field(default_factory=dict)
    env: dict[str, str] = field(default_factory=dict)

    def compose(self, *args: str, timeout: float = 180, check: bool = True) -> subprocess.CompletedProcess:
        return run(*self.base, *args, timeout=timeout, check=check, env=self.env)

    def url(self, name: str) -> str:
        """From the host: the published 127.0.0.1 port."""
        return f"http://127.0.0.1:{self.ports[name]}"

    @staticmethod
    def internal_url(name: str) -> str:
        """From a container on the project network (what the trainer service uses)."""
        return f"http://{name}:50051"


def remove_stale_projects() -> None:
    """Removes what crashed earlier runs of this file left (projects uavdc-test-<dead pid>)."""
    r = run("docker", "ps", "-a", "--filter", "label=com.docker.compose.project",
            "--format", '{{.ID}} {{.Label "com.docker.compose.project"}}', check=False)
    for line in r.stdout.splitlines():
        cid, _, project = line.partition(" ")
        if not project.startswith("uavdc-test-"):
            continue
        pid = project.removeprefix("uavdc-test-")
        if pid.isdigit() and not Path(f"/proc/{pid}").exists():
            run("docker", "rm", "-f", "-v", cid, check=False)
            run("docker", "network", "rm", f"{project}_uavdc", check=False)


@pytest.fixture(scope="module")
def image() -> str:
    why = docker_available()
    if why:
        if os.environ.get("CI") == "true":
            pytest.fail(why)
        pytest.skip(why)
    if os.environ.get("UAVDC_IMAGE_PREBUILT") != "1":
        t0 = time.monotonic()
        r = run(str(DOCKER / "build.sh"), "--tag", IMAGE, "--trainer", check=False, timeout=1500)
        assert r.returncode == 0, f"docker/build.sh failed:\n{r.stdout}\n{r.stderr}"
        print(f"\nimage {IMAGE} built in {time.monotonic() - t0:.1f} s")
    assert run("docker", "image", "inspect", IMAGE, check=False).returncode == 0, f"no image {IMAGE}"
    return IMAGE


@pytest.fixture(scope="module")
def cluster(image: str):
    remove_stale_projects()
    project = f"uavdc-test-{os.getpid()}"
    ports = dict(zip(SERVERS, free_ports(len(SERVERS)), strict=True))
    env = dict(os.environ, UAVDC_IMAGE=image,
               **{f"UAVDC_PORT_{i}": str(p) for i, p in enumerate(ports.values(), 1)})
    c = Cluster(project, [*compose_command(), "-f", str(DOCKER / "compose.yaml"), "-p", project],
                ports, env=env)
    try:
        c.compose("up", "-d")
        for name in SERVERS:
            c.cids[name] = c.compose("ps", "-q", name).stdout.strip()
            assert c.cids[name], f"no container for {name}"
        took = wait_healthy(list(c.cids.values()))
        print(f"\ncluster healthy {took:.1f} s after `up -d`")
        yield c
    finally:
        r = c.compose("down", "-v", "--remove-orphans", "-t", str(STOP_TIMEOUT_S), check=False)
        if r.returncode != 0:
            print(r.stdout, r.stderr)


def test_image_config(image: str) -> None:
    info = json.loads(run("docker", "image", "inspect", image).stdout)[0]
    cfg = info["Config"]
    assert cfg["User"] == "10001:10001"
    assert "50051/tcp" in cfg["ExposedPorts"]
    assert "9090/tcp" in cfg["ExposedPorts"]  # Prometheus metrics
    assert cfg["Entrypoint"] == ["/usr/local/bin/env-server"]
    assert cfg["StopSignal"] == "SIGTERM"
    assert cfg["Healthcheck"]["Test"][:2] == ["CMD", "/usr/local/bin/health-probe"]
    env = dict(e.split("=", 1) for e in cfg["Env"])
    assert env["UAVDC_ADDR"] == "0.0.0.0:50051"
    assert env["UAVDC_METRICS_ADDR"] == "0.0.0.0:9090"
    assert env["UAVDC_LOG_FORMAT"] == "json"
    size_mb = info["Size"] / 1e6
    print(f"\nimage size {size_mb:.1f} MB")
    assert size_mb < 150, f"image is {size_mb:.1f} MB"


def test_container_runs_binaries(image: str) -> None:
    r = run("docker", "run", "--rm", image, "--version")
    assert r.stdout.startswith("env-server ")
    r = run("docker", "run", "--rm", "--entrypoint", "id", image)
    assert "uid=10001" in r.stdout
    # The probe against nothing: exit 1, promptly.
    r = run("docker", "run", "--rm", "--entrypoint", "/usr/local/bin/health-probe", image,
            "--timeout", "1", check=False, timeout=30)
    assert r.returncode == 1


def test_every_server_healthy_and_serving(cluster: Cluster) -> None:
    for name, cid in cluster.cids.items():
        assert state(cid)["Health"]["Status"] == "healthy", name
        url = cluster.url(name)
        assert grpc_health(url) == "SERVING", name
        assert grpc_health(url, "uavdc.v1.Env") == "SERVING", name
        assert grpc_health(url, "no.such.Service") == "NOT_FOUND", name


def test_logs_are_json(cluster: Cluster) -> None:
    cid = cluster.cids[SERVERS[0]]
    r = run("docker", "logs", cid)
    assert r.stdout.startswith("env-server listening on 0.0.0.0:50051")
    first = json.loads(r.stderr.splitlines()[0])
    assert first["fields"]["message"] == "listening"


def test_episode_on_every_server(cluster: Cluster) -> None:
    for name in SERVERS:
        out = episode(cluster.url(name))
        assert "return" in out, out


def test_servers_reach_each_other_by_name(cluster: Cluster) -> None:
    """The compose network resolves service names: what the trainer service's --env URLs need."""
    src = cluster.cids[SERVERS[0]]
    for name in SERVERS:
        r = run("docker", "exec", src, "/usr/local/bin/health-probe", "--service", "uavdc.v1.Env",
                cluster.internal_url(name), check=False)
        assert r.returncode == 0, f"{name}: {r.stdout}{r.stderr}"


def test_stop_one_then_restart(cluster: Cluster) -> None:
    victim, *others = SERVERS
    cid = cluster.cids[victim]

    # Stop while a session is open on it: SIGTERM, drain at most the grace period, exit 0.
    demo = subprocess.Popen([str(env_demo()), "--addr", cluster.url(victim), "--episodes", "1000",
                             "--lanes", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        assert demo.poll() is None, "env-demo ended before the stop"
        t0 = time.monotonic()
        run("docker", "stop", "-t", str(STOP_TIMEOUT_S), cid, timeout=STOP_TIMEOUT_S + 30)
        took = time.monotonic() - t0
    finally:
        demo.kill()
        demo.wait()
    s = state(cid)
    print(f"\ndocker stop with an open session took {took:.2f} s")
    assert not s["Running"]
    assert s["ExitCode"] == 0 and not s["OOMKilled"], s
    assert took < GRACE_PERIOD_S + 2, f"stop took {took:.1f} s (grace period {GRACE_PERIOD_S} s)"
    logs = run("docker", "logs", cid).stderr
    assert '"signal received"' in logs and '"server stopped"' in logs, logs[-2000:]
    assert grpc_health(cluster.url(victim), timeout=1.0) == "UNAVAILABLE"

    # The others keep serving.
    for name in others:
        assert grpc_health(cluster.url(name)) == "SERVING", name
        episode(cluster.url(name))

    # Back: same container, same port; healthy and serving again.
    run("docker", "start", cid)
    wait_serving(cluster.url(victim))
    took = wait_healthy([cid])
    print(f"restarted server healthy after {took:.1f} s")
    episode(cluster.url(victim))
    assert state(cid)["Health"]["Status"] == "healthy"


def test_idle_stop_is_prompt(cluster: Cluster) -> None:
    cid = cluster.cids[SERVERS[-1]]
    t0 = time.monotonic()
    run("docker", "stop", "-t", str(STOP_TIMEOUT_S), cid, timeout=STOP_TIMEOUT_S + 30)
    took = time.monotonic() - t0
    assert state(cid)["ExitCode"] == 0
    assert took < 3, f"idle stop took {took:.1f} s"
    run("docker", "start", cid)
    wait_healthy([cid])
    assert grpc_health(cluster.url(SERVERS[-1])) == "SERVING"


def test_stop_with_open_session_stream(cluster: Cluster) -> None:
    """An open Session stream (bidirectional, no message sent yet) does not hold the stop up: the
    server tells it UNAVAILABLE, exits 0 well within the grace period, and comes back."""
    import threading

    name = SERVERS[1]
    cid = cluster.cids[name]
    release = threading.Event()

    def requests():
        release.wait(30)
        return
        yield b""  # a generator that sends nothing until released

    ended: list[str] = []
    with grpc.insecure_channel(cluster.url(name).removeprefix("http://")) as channel:
        call = channel.stream_stream("/uavdc.v1.Env/Session")(requests(), timeout=60)

        def consume() -> None:
            try:
                for _ in call:
                    pass
                ended.append("OK")
            except grpc.RpcError as e:
                ended.append(e.code().name)

        reader = threading.Thread(target=consume, daemon=True)
        reader.start()
        time.sleep(1.0)
        assert not ended, f"stream ended before the stop: {ended}"
        t0 = time.monotonic()
        run("docker", "stop", "-t", str(STOP_TIMEOUT_S), cid, timeout=STOP_TIMEOUT_S + 30)
        took = time.monotonic() - t0
        release.set()
        reader.join(10)
    assert ended == ["UNAVAILABLE"], ended
    assert state(cid)["ExitCode"] == 0
    assert took < GRACE_PERIOD_S + 2, f"stop took {took:.1f} s"
    run("docker", "start", cid)
    wait_healthy([cid])
    episode(cluster.url(name))


TINY_TRAINING = """
episodes = 30
lanes = 3
threads = 1
checkpoint_every = 10
[scenario]
area_side = 400.0
num_nodes = 4
max_steps = 25
[td3]
hidden = 32
batch_size = 32
learning_starts = 40
replay_capacity = 5000
"""


def test_training_across_three_servers_survives_a_stopped_one(cluster: Cluster, tmp_path: Path) -> None:
    trainer = trainer_bin()
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_TRAINING)
    run_dir = tmp_path / "run"
    urls = [cluster.url(name) for name in SERVERS]
    cmd = [str(trainer), "train", "--config", str(config), "--run-dir", str(run_dir), "--no-progress"]
    for url in urls:
        cmd += ["--env", url]
    log = tmp_path / "trainer.log"
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        try:
            # Stop one server once a few episodes are done: its lanes move to the other two.
            metrics = run_dir / "metrics.jsonl"
            deadline = time.monotonic() + 120
            while not (metrics.exists() and len(metrics.read_text().splitlines()) >= 3):
                assert proc.poll() is None, log.read_text()[-3000:]
                assert time.monotonic() < deadline, "training made no progress"
                time.sleep(0.05)
            victim = SERVERS[1]
            run("docker", "stop", "-t", str(STOP_TIMEOUT_S), cluster.cids[victim], timeout=STOP_TIMEOUT_S + 30)
            assert proc.wait(timeout=300) == 0, log.read_text()[-3000:]
        finally:
            if proc.poll() is None:
                proc.kill()
    text = log.read_text()
    assert "environment server failed" in text, text[-3000:]
    assert "lanes placed" in text
    assert len((run_dir / "metrics.jsonl").read_text().splitlines()) >= 30

    # The final checkpoint evaluates on a surviving server.
    r = run(str(trainer), "eval", "--checkpoint", str(run_dir), "--env", urls[0], "--episodes", "5",
            timeout=300)
    assert "over 5 episodes" in r.stdout, r.stdout + r.stderr
    assert (run_dir / "eval.json").exists()

    # The stopped server comes back and serves again.
    cid = cluster.cids[victim]
    run("docker", "start", cid)
    wait_serving(cluster.url(victim))
    wait_healthy([cid])
    episode(cluster.url(victim))


@pytest.fixture(scope="module")
def trainer_image(image: str) -> str:
    r = run("docker", "image", "inspect", TRAINER_IMAGE, check=False)
    assert r.returncode == 0, f"no image {TRAINER_IMAGE}: docker/build.sh --trainer builds it"
    return TRAINER_IMAGE


def test_trainer_image_trains_in_a_container_against_the_servers(cluster: Cluster, trainer_image: str) -> None:
    cfg = json.loads(run("docker", "image", "inspect", trainer_image).stdout)[0]["Config"]
    assert cfg["User"] == "10001:10001"
    assert not cfg.get("Entrypoint"), "the command is the whole command line (compose, k8s args)"
    # On the compose network, by service name, as the compose trainer service and k8s do it.
    r = run("docker", "run", "--rm", "--network", f"{cluster.project}_uavdc", trainer_image,
            "trainer", "--log", "warn", "train", "--config", "/opt/uavdc/configs/quickstart.toml",
            "--episodes", "3", "--run-dir", "/runs/t", "--no-progress",
            "--env", cluster.internal_url(SERVERS[0]), "--env", cluster.internal_url(SERVERS[2]),
            check=False, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "trained 3 episodes" in r.stdout, r.stdout
    # With no --env, the container starts its own env-server; an experiment lists its jobs, as
    # docker/k8s/experiment-job.yaml's pods run them by index.
    r = run("docker", "run", "--rm", trainer_image, "trainer", "experiment", "e2", "--preset", "paper",
            "--seeds", "5", "--list-jobs", "--out", "/results/e2-paper", check=False, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "35 jobs" in r.stdout and "k40-s4" in r.stdout, r.stdout
    r = run("docker", "run", "--rm", trainer_image, "trainer", "--log", "warn", "eval", "--policy", "greedy",
            "--episodes", "2", "--out", "/runs/greedy.json", check=False, timeout=120)
    assert r.returncode == 0 and "completion rate" in r.stdout, r.stdout + r.stderr


def test_tokens_from_a_mounted_secret_file(image: str, trainer_image: str, tmp_path: Path) -> None:
    """An env-server reading its tokens from a file mounted like a compose secret: healthy without
    a token, UNAUTHENTICATED without one, serving with one; the trainer image sends it."""
    import uavdc

    tokens = tmp_path / "tokens.txt"
    tokens.write_text("secret-token-1\n")
    tokens.chmod(0o644)
    (port,) = free_ports(1)
    name = f"uavdc-test-auth-{os.getpid()}"
    r = run("docker", "run", "-d", "--name", name, "-p", f"127.0.0.1:{port}:50051",
            "-v", f"{tokens}:/run/secrets/uavdc_tokens:ro",
            "-e", "UAVDC_AUTH_TOKEN_FILE=/run/secrets/uavdc_tokens", image)
    cid = r.stdout.strip()
    try:
        wait_healthy([cid])
        addr = f"127.0.0.1:{port}"
        with uavdc.Client(addr) as c:
            with pytest.raises(uavdc.UnauthenticatedError, match="missing token"):
                c.create_group(num_lanes=1, num_nodes=4)
        with uavdc.Client(addr, token_file=str(tokens)) as c:
            with c.create_group(num_lanes=1, num_nodes=4) as g:
                assert g.reset([1]).shape == (1, 11)
        ip = run("docker", "inspect", "-f", "{{.NetworkSettings.IPAddress}}", cid).stdout.strip()
        r = run("docker", "run", "--rm", "-v", f"{tokens}:/run/secrets/uavdc_tokens:ro",
                "-e", "UAVDC_TOKEN_FILE=/run/secrets/uavdc_tokens", trainer_image,
                "trainer", "--log", "warn", "eval", "--policy", "greedy", "--episodes", "2",
                "--env", f"http://{ip}:50051", "--out", "/runs/g.json", check=False, timeout=120)
        assert r.returncode == 0 and "completion rate" in r.stdout, r.stdout + r.stderr
    finally:
        run("docker", "rm", "-f", cid, check=False)
