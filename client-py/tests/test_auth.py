"""Token authentication from Python against a real env-server started with --auth-token-file:
no token and a wrong token raise UnauthenticatedError saying which; the right one works for the
client, the gym envs and the SB3 vector env; the health probe needs none."""

from __future__ import annotations

import grpc
import pytest
from conftest import tls_files

import uavdc


@pytest.fixture(scope="module")
def secured(env_server_binary, tmp_path_factory):
    tokens = tmp_path_factory.mktemp("auth") / "tokens"
    tokens.write_text("# tokens\nnotebook-token\ntrainer-token\n")
    srv = uavdc.LocalServer(env_server_binary, args=["--auth-token-file", str(tokens)]).start()
    yield srv.address, tokens
    srv.stop()
    srv.cleanup()


def test_missing_or_wrong_token_is_refused_and_says_which(secured):
    address, _ = secured
    with uavdc.Client(address) as c:
        with pytest.raises(uavdc.UnauthenticatedError, match="missing token") as e:
            c.create_group(num_lanes=1, num_nodes=4)
        assert e.value.code == grpc.StatusCode.UNAUTHENTICATED
    for use_session in (True, False):
        with uavdc.Client(address, token="notebook-tokeN", use_session=use_session) as c:
            with pytest.raises(uavdc.UnauthenticatedError, match="wrong token") as e:
                c.create_group(num_lanes=1, num_nodes=4)
            assert "notebook" not in str(e.value)


def test_the_right_token_works_everywhere(secured, tmp_path):
    address, _ = secured
    for use_session in (True, False):
        with uavdc.Client(address, token="trainer-token", use_session=use_session) as c:
            with c.create_group(num_lanes=2, num_nodes=4) as g:
                assert g.reset([1, 2]).shape == (2, 11)
    mine = tmp_path / "token"
    mine.write_text("# mine\nnotebook-token\n")
    with uavdc.Client(address, token_file=str(mine)) as c:
        c.create_group(num_lanes=1, num_nodes=4).close()
    env = uavdc.UavdcEnv(address, token="notebook-token", num_nodes=4, max_steps=5)
    try:
        obs, _ = env.reset(seed=1)
        env.step(env.action_space.sample())
    finally:
        env.close()
    vec = uavdc.UavdcVectorEnv(2, address, token="notebook-token", num_nodes=4, max_steps=5)
    vec.reset(seed=1)
    vec.close()


def test_health_needs_no_token(secured):
    from grpc_health.v1 import health_pb2, health_pb2_grpc

    address, _ = secured
    with grpc.insecure_channel(address) as ch:
        r = health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(service="uavdc.v1.Env"), timeout=10)
        assert r.status == health_pb2.HealthCheckResponse.SERVING


def test_bad_token_arguments(secured):
    address, _ = secured
    with pytest.raises(ValueError, match="not both"):
        uavdc.Client(address, token="a", token_file="b")
    with pytest.raises(ValueError, match="printable ASCII"):
        uavdc.Client(address, token="has space")


def test_tls_with_a_ca_made_here_and_a_token(env_server_binary, tmp_path):
    ca, chain, key = tls_files(tmp_path)
    tokens = tmp_path / "tokens"
    tokens.write_text("tls-token\n")
    srv = uavdc.LocalServer(
        env_server_binary,
        args=["--tls-cert", str(chain), "--tls-key", str(key), "--auth-token-file", str(tokens)],
    ).start()
    try:
        port = srv.address.rsplit(":", 1)[1]
        creds = grpc.ssl_channel_credentials(ca.cert_pem.bytes())
        with uavdc.Client(f"localhost:{port}", credentials=creds, token="tls-token") as c:
            with c.create_group(num_lanes=1, num_nodes=4) as g:
                assert g.reset([3]).shape == (1, 11)
        # A client that trusts another CA does not get through.
        other_ca, _, _ = tls_files(tmp_path / "other")
        other = grpc.ssl_channel_credentials(other_ca.cert_pem.bytes())
        with pytest.raises(uavdc.UnavailableError):
            uavdc.Client(f"localhost:{port}", credentials=other, token="tls-token", timeout=3)
    finally:
        srv.stop()
        srv.cleanup()
