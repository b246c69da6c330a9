"""The committed stubs match proto/ (regenerated into a temp dir by scripts/gen_proto.sh)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

CLIENT_PY = Path(__file__).resolve().parent.parent
COMMITTED = CLIENT_PY / "uavdc" / "_proto" / "uavdc" / "v1"
FILES = ("env_pb2.py", "env_pb2.pyi", "env_pb2_grpc.py")

# Lines that only record the generator's version (differ between grpcio-tools releases).
_VERSION_LINES = [
    re.compile(r"^# Protobuf Python Version: .*$", re.M),
    re.compile(r"^GRPC_GENERATED_VERSION = .*$", re.M),
    re.compile(r"_runtime_version\.ValidateProtobufRuntimeVersion\([^)]*\)", re.S),
]


def _normalise(text: str) -> str:
    for pat in _VERSION_LINES:
        text = pat.sub("<version>", text)
    return text


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory) -> Path:
    pytest.importorskip("grpc_tools", reason="the drift test needs grpcio-tools (pip install 'uavdc[test]')")
    out = tmp_path_factory.mktemp("stubs")
    env = dict(os.environ, PYTHON=sys.executable)
    r = subprocess.run(
        ["bash", str(CLIENT_PY / "scripts" / "gen_proto.sh"), str(out)], env=env, capture_output=True, text=True
    )
    assert r.returncode == 0, f"gen_proto.sh failed:\n{r.stdout}\n{r.stderr}"
    return out / "uavdc" / "v1"


@pytest.mark.parametrize("name", FILES)
def test_committed_stubs_match_proto(regenerated, name):
    fresh = (regenerated / name).read_text()
    committed = (COMMITTED / name).read_text()
    assert _normalise(fresh) == _normalise(committed), (
        f"uavdc/_proto/uavdc/v1/{name} is out of date with proto/uavdc/v1/env.proto: run client-py/scripts/gen_proto.sh"
    )


def test_descriptor_is_the_proto(regenerated):
    """The descriptor embedded in the committed env_pb2 is exactly what protoc builds from proto/."""
    from grpc_tools import protoc

    out = regenerated.parent.parent / "env.desc"
    proto_root = CLIENT_PY.parent / "proto"
    rc = protoc.main(["protoc", f"-I{proto_root}", f"--descriptor_set_out={out}", "uavdc/v1/env.proto"])
    assert rc == 0
    from google.protobuf import descriptor_pb2

    fds = descriptor_pb2.FileDescriptorSet.FromString(out.read_bytes())
    from uavdc._proto.uavdc.v1 import env_pb2

    committed = descriptor_pb2.FileDescriptorProto.FromString(env_pb2.DESCRIPTOR.serialized_pb)
    fresh = fds.file[0]
    # The Python gencode drops json_name; compare everything else.
    for msg in fresh.message_type:
        _strip_json_names(msg)
    assert fresh == committed, "committed env_pb2 descriptor differs from proto/: run scripts/gen_proto.sh"


def _strip_json_names(msg) -> None:
    for f in msg.field:
        f.ClearField("json_name")
    for nested in msg.nested_type:
        _strip_json_names(nested)


def test_normalisation_still_sees_changes():
    """The drift check is not blind: a changed field name is a difference after normalising."""
    text = (COMMITTED / "env_pb2.pyi").read_text()
    assert "num_nodes" in text
    assert _normalise(text) != _normalise(text.replace("num_nodes", "num_nodez"))
